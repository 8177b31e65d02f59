"""Detector-like test crops of 3D models rendered by Blender (Cycles), not by viewdex.

An independent renderer for viewdex's test sets (issue 15): the crops look like
photos of objects cut out by a detector, drawn by a path tracer with the models'
own materials and textures, over real photographs, and they carry exactly the
annotations `viewdex gen-queries` writes (docs/queries.md, "Output and the JSONL
contract"), so `viewdex eval --queries OUT/annotations.jsonl` reads them as they
are. See docs/blender-crops.md for the distribution, the checks and the speed.

Run (Blender 3.4, headless, Cycles on the CPU):

    blender -b --python-exit-code 1 -P tools/blender_crops.py -- COLLECTION OUT \\
        --count N --seed S [--size 128] [--backgrounds DIR] [--categories a,b] \\
        [--models-from FILE] [--samples 32] [--threads 2]

COLLECTION is a ShapeNet v2 tree: COLLECTION/<synset>/<model_id>/models/
model_normalized.obj (+ .mtl, textures); synsets are named as viewdex names
them (the 12 Pascal3D+ categories built in, others from COLLECTION/taxonomy.json,
unknown ones keep their id). --models-from FILE lists `category/model_id`, one a
line (# comments), and restricts the draw to those models.

Writes OUT/images/NNNNNN.png (RGB8, S x S), OUT/depth/NNNNNN.png (16-bit grey,
z = value / 10000, planar camera depth of the unoccluded object, 0 = background),
OUT/annotations.jsonl (gen-queries' fields in its order, plus the extras
`renderer`, `small`, `render_size`, `blurred`, `blur_sigma`, `jpeg_quality`,
`noise_sigma`, `margin`, `background`, `lights`, `samples`, `mask_in_box`,
`mask_box_tight`) and
OUT/meta.json (command line, seed, settings, Blender version, counts, skipped
models, check counts, seconds, samples/s).

The object frame is viewdex's (src/mesh): ShapeNet's +Y up / front -Z turned into
+Z up / front -Y (x' = -x, y' = z, z' = y), centred on the box of the vertices
that non-degenerate triangles use (tobj's fan triangulation; zero-area triangles
dropped as src/mesh/validate.rs does), longest side scaled to 1, in f32 as viewdex
computes it. Blender imports the OBJ with identity axes and gets that transform
as its object matrix. The camera is camera::pascal's: R = D Rz(theta)
Rx(e - pi/2) Rz(-a), t = (0, 0, d), OpenCV axes; K's principal point is realised
with Blender's lens shift (pixel centres at i + 0.5, as viewdex).

Checks, every sample: the object's mask (Blender's depth > 0, rendered at 3 x S,
pixel centres) must lie inside the annotated box and reach within 1 crop pixel
of it on the sides inside the crop (meta.json `checks`); every model: Blender's
imported vertices must span the normalised box (`checks.import_box_mismatch`).

Deterministic per (seed, index): each sample draws from its own streams
(random.Random seeded with "seed/index/stream"); a bad model (parse or import
failure, no triangles) is a property of the file, so the first good model of a
sample's draw sequence is the same on any run. Resumable: rerunning into OUT
keeps the finished samples (a torn last JSONL line is dropped, samples whose files
are missing are redone), makes the rest and rewrites annotations.jsonl sorted by
index; a changed setting other than --count / --threads is refused (exit 2).
Samples are rendered grouped by model: each model is imported once per run.

Needs: Blender 3.4 (Debian `blender`, Cycles CPU; this build has no
OpenImageDenoise, so denoising is used only when `_cycles.with_openimagedenoise`
is true) and numpy for Blender's Python (Debian: `apt-get install python3-numpy`;
Blender uses the system Python 3.11 and /usr/lib/python3/dist-packages is added to
sys.path). Everything else is the standard library: PNGs are written with zlib,
JPEG round trips go through Blender's image writer.

Backgrounds: --backgrounds DIR takes every .jpg/.jpeg/.png below DIR. The photos
used for issue 15 are the photographic wallpapers of Debian's
plasma-workspace-wallpapers, .../usr/share/wallpapers/NAME/contents/images/1920x1080.jpg
for NAME in BytheWater, ColdRipple, DarkestHour, EveningGlow, FallenLeaf, Grey,
OneStandsOut, Path, summer_1am (Autumn and PastelHills are paintings, Kite has a
drawn kite: left out); put links to them in one folder (the other sizes in those
folders are the same pictures).

Exit status: 0 done, 1 some sample failed (meta.json `failed`), 2 bad arguments,
unreadable collection or an OUT made with other settings.
"""

import argparse
import glob
import json
import math
import os
import random
import shutil
import struct
import sys
import tempfile
import time
import zlib

if "/usr/lib/python3/dist-packages" not in sys.path:
    sys.path.append("/usr/lib/python3/dist-packages")

import numpy as np  # noqa: E402

import bpy  # noqa: E402
from mathutils import Matrix, Vector  # noqa: E402

RENDERER = "blender-cycles"
DEPTH_SCALE = 10000.0
DEPTH_KEY = "viewdex-depth-scale"
# The depth is rendered at FINE x the crop size (odd: the crop's pixel centres
# are pixel centres of the fine grid) and subsampled.
FINE = 3
# Seconds spent per stage in this run (meta.json `report.timing`).
TIMING = {"import": 0.0, "rgb_render": 0.0, "depth_render": 0.0, "post_and_write": 0.0}

# src/dataset/taxonomy.rs PASCAL3D (watercraft 04530566 and vessel 02858304 are boat).
PASCAL3D = {
    "02691156": "aeroplane",
    "02834778": "bicycle",
    "02858304": "boat",
    "04530566": "boat",
    "02876657": "bottle",
    "02924116": "bus",
    "02958343": "car",
    "03001627": "chair",
    "04379243": "diningtable",
    "03790512": "motorbike",
    "04256520": "sofa",
    "04468005": "train",
    "03211117": "tvmonitor",
}

# The distribution (docs/blender-crops.md); recorded in meta.json.
DIST = {
    "azimuth_deg": [0.0, 360.0],
    "elevation_mean_deg": 10.0,
    "elevation_sd_deg": 12.0,
    "elevation_range_deg": [-20.0, 60.0],
    "theta_sd_deg": 5.0,
    "distance": [2.0, 5.5],
    "margin": [0.0, 0.15],
    "centre_jitter": 0.05,
    "small_prob": 0.25,
    "small_px": [24, 48],
    "blur_prob": 0.2,
    "blur_sigma_px": [0.4, 1.2],
    "jpeg_prob": 0.3,
    "jpeg_quality": [40, 90],
    "noise_sigma": [0.002, 0.02],
    "lights": [1, 3],
    "roughness": [0.15, 0.75],
    "specular": [0.2, 0.8],
    "world_strength": [0.05, 0.5],
    "background_side": [0.25, 1.0],
}


def log(msg):
    sys.stderr.write("blender_crops: %s\n" % msg)
    sys.stderr.flush()


class Quiet:
    """Sends C-level stdout (Cycles' and the importer's chatter) to /dev/null."""

    def __enter__(self):
        self.saved = None
        if os.environ.get("BLENDER_CROPS_VERBOSE"):
            return
        sys.stdout.flush()
        self.saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)

    def __exit__(self, *exc):
        if self.saved is None:
            return False
        sys.stdout.flush()
        os.dup2(self.saved, 1)
        os.close(self.saved)
        return False


# ---------------------------------------------------------------- arguments


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="blender -b --python-exit-code 1 -P tools/blender_crops.py --",
        description="Blender (Cycles) crops in the gen-queries JSONL contract.",
    )
    p.add_argument("collection", help="ShapeNet v2 tree")
    p.add_argument("out", help="output folder")
    p.add_argument("--count", type=int, required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--backgrounds", default=None, help="folder of JPEG/PNG photos (recursive)")
    p.add_argument("--categories", default=None, help="comma-separated names or synsets")
    p.add_argument("--models-from", default=None, help="file of category/model_id lines")
    p.add_argument("--samples", type=int, default=32, help="Cycles samples per pixel")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--split", default="test")
    a = p.parse_args(argv)
    if a.count < 0 or not (8 <= a.size <= 1024) or a.samples < 1 or a.threads < 1:
        p.error("--count >= 0, --size in 8..1024, --samples >= 1, --threads >= 1")
    return a


# ---------------------------------------------------------------- discovery


def taxonomy(root):
    names = dict(PASCAL3D)
    t = os.path.join(root, "taxonomy.json")
    if os.path.isfile(t):
        try:
            with open(t) as f:
                for e in json.load(f):
                    syn = e.get("synsetId")
                    name = str(e.get("name", "")).split(",")[0].strip()
                    if syn and name and syn not in names:
                        names[syn] = name
        except (OSError, ValueError) as e:
            log("ignoring %s: %s" % (t, e))
    return names


def discover(root, categories, models_from):
    """{category: [(model_id, path)]} sorted, as viewdex names them."""
    names = taxonomy(root)
    want = None
    if categories:
        want = [c.strip().lower() for c in categories.split(",") if c.strip()]
    listed = None
    if models_from:
        listed = set()
        with open(models_from) as f:
            for line in f:
                line = line.split("#")[0].strip()
                if line:
                    cat, _, mid = line.partition("/")
                    listed.add((cat.strip(), mid.strip()))
    out = {}
    for syn in sorted(os.listdir(root)):
        d = os.path.join(root, syn)
        if not (len(syn) == 8 and syn.isdigit() and os.path.isdir(d)):
            continue
        cat = names.get(syn, syn)
        if want is not None and cat.lower() not in want and syn not in want:
            continue
        for mid in sorted(os.listdir(d)):
            path = os.path.join(d, mid, "models", "model_normalized.obj")
            if not os.path.isfile(path):
                continue
            if listed is not None and (cat, mid) not in listed:
                continue
            out.setdefault(cat, []).append((mid, path))
    for cat in out:
        out[cat].sort()
    return dict(sorted(out.items()))


# ---------------------------------------------------------------- viewdex's object frame


class BadModel(Exception):
    def __init__(self, kind, message):
        super().__init__(message)
        self.kind = kind


def obj_triangles(path):
    """Positions (f32, n x 3) and triangles (m x 3) as tobj reads them
    (triangulate: fan; points and lines ignored; negative indices relative)."""
    with open(path, "rb") as f:
        data = f.read()
    if not data:
        raise BadModel("zero_byte_file", "empty file (0 bytes)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    verts = []
    tris = []
    for line in text.splitlines():
        if not line or line[0] not in "vf":
            continue
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            try:
                verts.append((float(parts[1]), float(parts[2]), float(parts[3])))
            except (IndexError, ValueError):
                raise BadModel("parse_error", "bad vertex line %r" % line[:60])
        elif parts[0] == "f":
            idx = []
            nv = len(verts)
            for tok in parts[1:]:
                s = tok.split("/")[0]
                try:
                    i = int(s)
                except ValueError:
                    raise BadModel("parse_error", "bad face line %r" % line[:60])
                i = i - 1 if i > 0 else nv + i
                if not (0 <= i < nv):
                    raise BadModel("index_out_of_range", "vertex index %s with %d vertices" % (s, nv))
                idx.append(i)
            for k in range(1, len(idx) - 1):
                tris.append((idx[0], idx[k], idx[k + 1]))
    if not tris:
        raise BadModel("no_triangles", "no triangles")
    pos = np.asarray(verts, dtype=np.float32)
    return pos, np.asarray(tris, dtype=np.int64)


def normalised_frame(path):
    """What viewdex's loader makes of the file: (matrix 4x4 raw -> object,
    normalised used vertices f32 (k x 3), dims f32 (3,))."""
    pos, tris = obj_triangles(path)
    used = pos[np.unique(tris)]
    if not np.all(np.isfinite(used)):
        raise BadModel("non_finite_vertices", "vertices with NaN or infinite coordinates")
    # validate.rs: drop triangles with |cross| <= 1e-14 * |box diagonal|^2 (f64 of f32).
    p64 = pos.astype(np.float64)
    lo, hi = used.min(0), used.max(0)
    diag2 = float(np.sum((hi.astype(np.float64) - lo.astype(np.float64)) ** 2))
    if diag2 == 0.0:
        raise BadModel("degenerate_geometry", "all vertices at one point (zero-size box)")
    a, b, c = p64[tris[:, 0]], p64[tris[:, 1]], p64[tris[:, 2]]
    cr = np.cross(b - a, c - a)
    area2 = np.sqrt(np.sum(cr * cr, axis=1))
    same = (tris[:, 0] == tris[:, 1]) | (tris[:, 1] == tris[:, 2]) | (tris[:, 0] == tris[:, 2])
    keep = (area2 > 1e-14 * diag2) & ~same
    if not keep.any():
        raise BadModel("degenerate_geometry", "all %d triangles have zero area" % len(tris))
    used = pos[np.unique(tris[keep])]
    # axes.rs SHAPENET -> canonical rows: x' = -x, y' = z, z' = y (exact in f32).
    canon = np.stack([-used[:, 0], used[:, 2], used[:, 1]], axis=1).astype(np.float32)
    mn, mx = canon.min(0), canon.max(0)
    half = np.float32(0.5)
    centre = (half * (mx + mn)).astype(np.float32)
    size = (mx - mn).astype(np.float32)
    longest = np.float32(size.max())
    scale = np.float32(1.0) / longest if longest > 0 else np.float32(1.0)
    norm = ((canon - centre) * scale).astype(np.float32)
    dims = (norm.max(0) - norm.min(0)).astype(np.float32)
    s = float(scale)
    cx, cy, cz = (float(v) for v in centre)
    # raw (x, y, z) -> s * ((-x, z, y) - centre)
    m = Matrix(
        (
            (-s, 0.0, 0.0, -s * cx),
            (0.0, 0.0, s, -s * cy),
            (0.0, s, 0.0, -s * cz),
            (0.0, 0.0, 0.0, 1.0),
        )
    )
    return m, norm, dims


# ---------------------------------------------------------------- camera::pascal


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def rot_x(t):
    s, c = math.sin(t), math.cos(t)
    return [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]


def rot_z(t):
    s, c = math.sin(t), math.cos(t)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def opencv_rotation(az_deg, el_deg, th_deg):
    """camera::pascal::opencv_rotation: D Rz(theta) Rx(-(pi/2 - e)) Rz(-a), D = diag(1,-1,-1)."""
    a, e, t = math.radians(az_deg), math.radians(el_deg), math.radians(th_deg)
    r = matmul(rot_z(t), matmul(rot_x(-(math.pi / 2 - e)), rot_z(-a)))
    return [r[0], [-v for v in r[1]], [-v for v in r[2]]]


def box_corner(dims, i):
    """pose::box_corner: x sign from bit 1, y from bit 2, z from bit 4."""
    def s(bit):
        return 0.5 if i & bit else -0.5
    return [s(1) * dims[0], s(2) * dims[1], s(4) * dims[2]]


# ---------------------------------------------------------------- per-sample draws


def stream(seed, index, name):
    return random.Random("%d/%d/%s" % (seed, index, name))


def draw_viewpoint(rng):
    az = rng.uniform(0.0, 360.0)
    el = DIST["elevation_mean_deg"]
    lo, hi = DIST["elevation_range_deg"]
    for _ in range(64):
        el = DIST["elevation_mean_deg"] + DIST["elevation_sd_deg"] * rng.gauss(0.0, 1.0)
        if lo <= el <= hi:
            break
    el = min(max(el, lo), hi)
    th = min(max(DIST["theta_sd_deg"] * rng.gauss(0.0, 1.0), -179.0), 179.0)
    d = rng.uniform(*DIST["distance"])
    if az >= 360.0:
        az = 0.0
    return az, el, th, d


def plan(seed, index, cats, bad):
    """(category, model_id, path, pose rng) of sample `index`: category
    round-robin, model uniform (redrawn while it is a known bad model)."""
    names = list(cats)
    cat = names[index % len(names)]
    members = cats[cat]
    rng = stream(seed, index, "pose")
    for _ in range(256):
        mid, path = members[rng.randrange(len(members))]
        if path not in bad:
            return cat, mid, path, rng
    return cat, None, None, rng


def frame_sample(norm, size, rng):
    """Viewpoint, R, t, K and the tight box (crop pixels) of one sample."""
    az, el, th, d = draw_viewpoint(rng)
    r = opencv_rotation(az, el, th)
    rm = np.asarray(r, dtype=np.float64)
    p = norm.astype(np.float64) @ rm.T + np.array([0.0, 0.0, d])
    if p[:, 2].min() <= 1e-6:
        raise RuntimeError("camera inside the model")
    x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    bx0, bx1, by0, by1 = x.min(), x.max(), y.min(), y.max()
    w, h = max(bx1 - bx0, 1e-9), max(by1 - by0, 1e-9)
    m = rng.uniform(*DIST["margin"])
    side = max(w, h) * (1.0 + 2.0 * m)
    j = DIST["centre_jitter"]
    ccx = 0.5 * (bx0 + bx1) + rng.uniform(-j, j) * side
    ccy = 0.5 * (by0 + by1) + rng.uniform(-j, j) * side
    f = size / side
    cx = 0.5 * size - f * ccx
    cy = 0.5 * size - f * ccy
    k = [[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]]
    box = [f * bx0 + cx, f * by0 + cy, f * bx1 + cx, f * by1 + cy]
    return {"viewpoint": (az, el, th, d), "R": r, "t": [0.0, 0.0, d], "K": k, "box": box, "margin": m}


# ---------------------------------------------------------------- images (numpy)


def srgb_to_linear(x):
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def resize_bilinear(img, n):
    """Square HxWxC float image to n x n, pixel centres aligned (i + 0.5)."""
    h, w = img.shape[:2]
    ys = np.clip((np.arange(n) + 0.5) * h / n - 0.5, 0, h - 1)
    xs = np.clip((np.arange(n) + 0.5) * w / n - 0.5, 0, w - 1)
    y0 = np.floor(ys).astype(int)
    x0 = np.floor(xs).astype(int)
    y1 = np.minimum(y0 + 1, h - 1)
    x1 = np.minimum(x0 + 1, w - 1)
    fy = (ys - y0)[:, None, None]
    fx = (xs - x0)[None, :, None]
    top = img[y0][:, x0] * (1 - fx) + img[y0][:, x1] * fx
    bot = img[y1][:, x0] * (1 - fx) + img[y1][:, x1] * fx
    return top * (1 - fy) + bot * fy


def resize_area(img, n):
    """Down (box filter by an integer factor, then bilinear) or up (bilinear)."""
    k = int(img.shape[0] // n)
    if k >= 2:
        h = (img.shape[0] // k) * k
        w = (img.shape[1] // k) * k
        img = img[:h, :w].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))
    return resize_bilinear(img, n)


def gaussian_blur(img, sigma):
    r = max(1, int(math.ceil(3 * sigma)))
    x = np.arange(-r, r + 1)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    k /= k.sum()
    pad = np.pad(img, ((r, r), (r, r), (0, 0)), mode="reflect")
    tmp = sum(k[i] * pad[:, i:i + img.shape[1]] for i in range(2 * r + 1))
    return sum(k[i] * tmp[i:i + img.shape[0]] for i in range(2 * r + 1))


def png_bytes(arr, text=None):
    """PNG of an HxWx3 uint8 (RGB8) or HxW uint16 (16-bit grey) array."""
    h, w = arr.shape[:2]
    if arr.dtype == np.uint8:
        color, depth, raw = 2, 8, arr.reshape(h, w * 3)
    else:
        color, depth, raw = 0, 16, arr.astype(">u2").view(np.uint8).reshape(h, w * 2)
    rows = np.concatenate([np.zeros((h, 1), np.uint8), raw], axis=1).tobytes()

    def chunk(kind, body):
        c = struct.pack(">I", len(body)) + kind + body
        return c + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    out = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, color, 0, 0, 0))
    if text:
        for k, v in text.items():
            out += chunk(b"tEXt", k.encode("latin-1") + b"\0" + v.encode("latin-1"))
    return out + chunk(b"IDAT", zlib.compress(rows, 9)) + chunk(b"IEND", b"")


def write_atomic(path, data):
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


# ---------------------------------------------------------------- Blender scene


class Scene:
    def __init__(self, args, tmpdir):
        self.tmpdir = tmpdir
        with Quiet():
            bpy.ops.wm.read_factory_settings(use_empty=True)
        sc = bpy.context.scene
        self.sc = sc
        sc.render.engine = "CYCLES"
        cy = sc.cycles
        cy.device = "CPU"
        cy.use_adaptive_sampling = False
        try:
            import _cycles
            self.denoise = bool(getattr(_cycles, "with_openimagedenoise", False))
        except ImportError:
            self.denoise = False
        cy.use_denoising = self.denoise
        if self.denoise:
            cy.denoiser = "OPENIMAGEDENOISE"
        cy.max_bounces = 6
        cy.diffuse_bounces = 2
        cy.glossy_bounces = 2
        cy.transmission_bounces = 4
        cy.transparent_max_bounces = 8
        cy.caustics_reflective = False
        cy.caustics_refractive = False
        sc.render.film_transparent = True
        sc.render.threads_mode = "FIXED"
        sc.render.threads = args.threads
        sc.render.resolution_percentage = 100
        sc.render.pixel_aspect_x = sc.render.pixel_aspect_y = 1.0
        sc.render.use_persistent_data = True
        sc.view_settings.view_transform = "Standard"
        sc.view_settings.look = "None"
        sc.view_settings.exposure = 0.0
        sc.view_settings.gamma = 1.0
        sc.display_settings.display_device = "sRGB"
        self.samples = args.samples
        # Camera: square sensor 36 mm, horizontal fit.
        cd = bpy.data.cameras.new("crop")
        cd.sensor_fit = "HORIZONTAL"
        cd.sensor_width = 36.0
        cd.clip_start = 0.05
        cd.clip_end = 100.0
        self.cam = bpy.data.objects.new("crop", cd)
        sc.collection.objects.link(self.cam)
        sc.camera = self.cam
        # World: ambient colour and strength per sample.
        w = bpy.data.worlds.new("ambient")
        w.use_nodes = True
        sc.world = w
        self.world_bg = w.node_tree.nodes["Background"]
        # Depth material (opaque: the depth is the silhouette, as viewdex's).
        m = bpy.data.materials.new("viewdex_depth")
        m.use_fake_user = True
        self.depth_mat = m
        sc.view_layers[0].use_pass_z = True
        # Compositor: Render Layers -> Composite (the depth pass as the image for
        # the depth render), written as a float EXR and read back.
        sc.use_nodes = True
        sc.render.use_compositing = True
        nt = sc.node_tree
        for n in list(nt.nodes):
            nt.nodes.remove(n)
        self.rl = nt.nodes.new("CompositorNodeRLayers")
        self.comp = nt.nodes.new("CompositorNodeComposite")
        self.nt = nt
        self.objects = []
        # The lights are made once and only changed (or hidden) per sample:
        # Cycles orders lights by their address, so lights made anew render
        # with another noise pattern and a resumed set would not be identical.
        self.lights = []
        for i in range(DIST["lights"][1]):
            o = bpy.data.objects.new("l%d" % i, bpy.data.lights.new("l%d" % i, "SUN"))
            sc.collection.objects.link(o)
            self.lights.append(o)

    # -- model
    def load_model(self, path, matrix, dims):
        self.clear_model()
        before = set(bpy.data.objects)
        try:
            with Quiet():
                res = bpy.ops.wm.obj_import(filepath=path, forward_axis="Y", up_axis="Z")
        except Exception as e:  # noqa: BLE001 (any importer failure: a bad model)
            raise BadModel("import_failed", str(e).strip().splitlines()[-1] if str(e).strip() else "import failed")
        if "FINISHED" not in res:
            raise BadModel("import_failed", "obj_import returned %s" % sorted(res))
        new = sorted((o for o in bpy.data.objects if o not in before), key=lambda o: o.name)
        for k, o in enumerate(new):
            o.name = "model_%04d" % k
        meshes = [o for o in new if o.type == "MESH" and len(o.data.polygons) > 0]
        self.objects = new
        if not meshes:
            raise BadModel("import_failed", "Blender imported no faces")
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for o in new:
            o.matrix_world = matrix @ o.matrix_world
        bpy.context.view_layer.update()
        for o in meshes:
            n = len(o.data.vertices)
            co = np.empty(n * 3, np.float32)
            o.data.vertices.foreach_get("co", co)
            co = co.reshape(n, 3).astype(np.float64)
            mw = np.array(o.matrix_world, dtype=np.float64)
            wco = co @ mw[:3, :3].T + mw[:3, 3]
            lo = np.minimum(lo, wco.min(0))
            hi = np.maximum(hi, wco.max(0))
        half = np.asarray(dims, np.float64) / 2
        err = max(np.abs(lo + half).max(), np.abs(hi - half).max())
        self.materials = []
        for o in meshes:
            for slot in o.material_slots:
                if slot.material is not None and slot.material not in self.materials:
                    self.materials.append(slot.material)
        return float(err)

    def clear_model(self):
        for o in self.objects:
            bpy.data.objects.remove(o, do_unlink=True)
        self.objects = []
        self.materials = []
        bpy.data.orphans_purge(do_local_ids=True, do_linked_ids=True, do_recursive=True)

    # -- per sample
    def set_camera(self, r, t, k, size):
        f, cx, cy = k[0][0], k[0][2], k[1][2]
        cd = self.cam.data
        cd.lens = f * cd.sensor_width / size
        cd.shift_x = (0.5 * size - cx) / size
        cd.shift_y = (cy - 0.5 * size) / size
        rm = Matrix(r)
        flip = Matrix(((1, 0, 0), (0, -1, 0), (0, 0, -1)))
        rot = rm.transposed() @ flip  # Blender camera axes (x, y up, -z forward) in the object frame
        loc = -(rm.transposed() @ Vector(t))
        mw = rot.to_4x4()
        mw.translation = loc
        self.cam.matrix_world = mw

    def set_look(self, rng, cam_dir):
        described = []
        n = rng.randint(*DIST["lights"])
        for i, o in enumerate(self.lights):
            o.hide_render = i >= n
            if i >= n:
                continue
            while True:
                v = Vector((rng.gauss(0, 1), rng.gauss(0, 1), rng.gauss(0, 1)))
                if v.length > 1e-6:
                    break
            v.normalize()
            if v.dot(cam_dir) < 0:
                v = -v
            kind = "SUN" if rng.random() < 0.5 else "AREA"
            o.data.type = kind
            ld = o.data  # the light's RNA type follows its type
            tint = rng.uniform(-0.15, 0.15)
            ld.color = (1.0 + tint, 1.0, 1.0 - tint)
            share = rng.uniform(0.6, 1.4) / math.sqrt(n)
            if kind == "SUN":
                ld.energy = 3.0 * share
                ld.angle = math.radians(rng.uniform(1.0, 15.0))
                loc = v * 5.0
            else:
                dist = rng.uniform(2.5, 5.0)
                ld.shape = "SQUARE"
                ld.size = rng.uniform(0.5, 2.0)
                ld.energy = 3.0 * share * 4.0 * dist * dist  # ~ the sun's irradiance at the object
                loc = v * dist
            o.location = loc
            o.rotation_euler = (-v).to_track_quat("-Z", "Y").to_euler()
            described.append({"type": kind.lower(), "dir": [round(c, 4) for c in v], "energy": round(ld.energy, 3)})
        g = rng.uniform(0.6, 1.0)
        tint = rng.uniform(-0.1, 0.1)
        self.world_bg.inputs["Color"].default_value = (g * (1 + tint), g, g * (1 - tint), 1.0)
        self.world_bg.inputs["Strength"].default_value = rng.uniform(*DIST["world_strength"])
        for m in self.materials:
            if not m.use_nodes:
                continue
            for node in m.node_tree.nodes:
                if node.type == "BSDF_PRINCIPLED":
                    node.inputs["Roughness"].default_value = rng.uniform(*DIST["roughness"])
                    node.inputs["Specular"].default_value = rng.uniform(*DIST["specular"])
        return described

    def render(self, res, depth, seed):
        sc = self.sc
        sc.render.resolution_x = sc.render.resolution_y = res
        sc.cycles.seed = seed
        links = self.nt.links
        links.clear()
        if depth:
            sc.view_layers[0].material_override = self.depth_mat
            sc.cycles.samples = 1
            sc.cycles.use_denoising = False
            sc.cycles.pixel_filter_type = "BOX"
            sc.cycles.filter_width = 0.01  # the one sample at the pixel centre
            links.new(self.rl.outputs["Depth"], self.comp.inputs["Image"])
        else:
            sc.view_layers[0].material_override = None
            sc.cycles.samples = self.samples
            sc.cycles.use_denoising = self.denoise
            sc.cycles.pixel_filter_type = "BLACKMAN_HARRIS"
            sc.cycles.filter_width = 1.5
            links.new(self.rl.outputs["Image"], self.comp.inputs["Image"])
        path = os.path.join(self.tmpdir, "render.exr")
        sc.render.filepath = path
        st = sc.render.image_settings
        st.file_format = "OPEN_EXR"
        st.color_mode = "RGBA"
        st.color_depth = "32"
        st.exr_codec = "ZIP"
        with Quiet():
            bpy.ops.render.render(write_still=True)
        img = bpy.data.images.load(path)
        try:
            w, h = img.size
            if (w, h) != (res, res):
                raise RuntimeError("render is %dx%d, expected %d" % (w, h, res))
            px = np.empty(w * h * 4, np.float32)
            img.pixels.foreach_get(px)
        finally:
            bpy.data.images.remove(img)
            os.remove(path)
        px = px.reshape(h, w, 4)[::-1]  # Blender's rows are bottom-up
        return px[..., 0].copy() if depth else px.copy()

    def jpeg_round_trip(self, srgb, quality, tmpdir):
        """srgb: HxWx3 float in [0, 1] (encoded); through Blender's JPEG writer."""
        h, w = srgb.shape[:2]
        img = bpy.data.images.new("jpeg_rt", w, h, alpha=False, float_buffer=False)
        img.colorspace_settings.name = "sRGB"
        px = np.ones((h, w, 4), np.float32)
        px[..., :3] = np.round(srgb * 255.0) / 255.0
        img.pixels.foreach_set(px[::-1].ravel())
        path = os.path.join(tmpdir, "rt.jpg")
        s = self.sc.render.image_settings
        s.file_format = "JPEG"
        s.color_mode = "RGB"
        s.quality = quality
        img.save_render(path, scene=self.sc)
        bpy.data.images.remove(img)
        back = bpy.data.images.load(path)
        back.colorspace_settings.name = "sRGB"
        out = np.empty(w * h * 4, np.float32)
        back.pixels.foreach_get(out)
        bpy.data.images.remove(back)
        os.remove(path)
        return out.reshape(h, w, 4)[::-1, :, :3].copy()


def load_photos(folder):
    """Every JPEG/PNG below folder as (name, HxWx3 uint8 sRGB)."""
    files = sorted(
        f
        for f in glob.glob(os.path.join(folder, "**", "*"), recursive=True)
        if f.lower().endswith((".jpg", ".jpeg", ".png")) and os.path.isfile(f)
    )
    photos = []
    for f in files:
        try:
            im = bpy.data.images.load(f)
            w, h = im.size
            px = np.empty(w * h * 4, np.float32)
            im.pixels.foreach_get(px)
            bpy.data.images.remove(im)
        except Exception as e:  # noqa: BLE001
            log("background %s unreadable (%s), skipped" % (f, e))
            continue
        if w < 16 or h < 16:
            continue
        arr = np.round(px.reshape(h, w, 4)[::-1, :, :3] * 255).astype(np.uint8)
        photos.append((os.path.relpath(f, folder), arr))
    return photos


def background(photos, rng, n):
    """n x n linear RGB: a random square of a photo (25-100 % of its short side,
    random mirror), or flat grey without photos."""
    if not photos:
        g = rng.uniform(0.3, 0.7)
        return np.full((n, n, 3), srgb_to_linear(g)), "grey %.3f" % g
    name, arr = photos[rng.randrange(len(photos))]
    h, w = arr.shape[:2]
    side = max(8, int(round(rng.uniform(*DIST["background_side"]) * min(h, w))))
    x0 = rng.randint(0, w - side)
    y0 = rng.randint(0, h - side)
    crop = arr[y0:y0 + side, x0:x0 + side]
    mirror = rng.random() < 0.5
    if mirror:
        crop = crop[:, ::-1]
    # Filtered in sRGB (cheap: the photo is mostly far larger than the crop), then linearised.
    bg = srgb_to_linear(np.clip(resize_area(crop.astype(np.float32) / 255.0, n), 0.0, 1.0))
    return bg, "%s [%d,%d,%d]%s" % (name, x0, y0, side, " mirrored" if mirror else "")


# ---------------------------------------------------------------- checks


def mask_box_check(mask, box, size, fine):
    """`mask` is the object's coverage at `fine` x the crop resolution (pixel
    centres). Every covered centre must lie inside the annotated box, and the
    mask must reach within 1 crop pixel of it on the sides inside the crop:
    (contained, tight)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return False, False
    mx0, mx1 = (xs.min() + 0.5) / fine, (xs.max() + 0.5) / fine
    my0, my1 = (ys.min() + 0.5) / fine, (ys.max() + 0.5) / fine
    x0, y0, x1, y1 = box
    eps = 1e-6
    contained = mx0 >= x0 - eps and my0 >= y0 - eps and mx1 <= x1 + eps and my1 <= y1 + eps
    tight = True
    if x0 >= 0:
        tight &= mx0 - x0 <= 1.0
    if y0 >= 0:
        tight &= my0 - y0 <= 1.0
    if x1 <= size:
        tight &= x1 - mx1 <= 1.0
    if y1 <= size:
        tight &= y1 - my1 <= 1.0
    return bool(contained), bool(tight)


# ---------------------------------------------------------------- one sample


def make_sample(sc, args, index, cat, mid, path, dims, norm, pose_rng, photos, tmpdir):
    size = args.size
    fr = frame_sample(norm, size, pose_rng)
    look = stream(args.seed, index, "look")
    post = stream(args.seed, index, "post")
    base_seed = stream(args.seed, index, "cycles").randrange(1 << 30)
    az, el, th, d = fr["viewpoint"]
    # Camera centre direction in the object frame (lights come from its hemisphere).
    c = -(np.asarray(fr["R"]).T @ np.asarray(fr["t"]))
    cam_dir = Vector(tuple(c / np.linalg.norm(c)))
    lights = sc.set_look(look, cam_dir)
    bg_rng = random.Random(look.random())

    small = post.random() < DIST["small_prob"]
    res = post.randint(*DIST["small_px"]) if small else size
    if res >= size:
        small, res = False, size
    blurred = post.random() < DIST["blur_prob"]
    sigma = post.uniform(*DIST["blur_sigma_px"]) if blurred else 0.0
    use_jpeg = post.random() < DIST["jpeg_prob"]
    quality = post.randint(*DIST["jpeg_quality"]) if use_jpeg else None
    noise = post.uniform(*DIST["noise_sigma"])
    noise_rng = np.random.default_rng(post.randrange(1 << 63))

    sc.set_camera(fr["R"], fr["t"], fr["K"], size)
    t0 = time.time()
    rgba = sc.render(res, False, base_seed)
    t1 = time.time()
    # Depth at 3 x S: its pixels (3i + 1, 3j + 1) have their centres exactly at
    # the crop's pixel centres, and the finer mask makes the box check sharper.
    fine = sc.render(FINE * size, True, base_seed)
    depth = fine[FINE // 2::FINE, FINE // 2::FINE]
    t2 = time.time()
    TIMING["rgb_render"] += t1 - t0
    TIMING["depth_render"] += t2 - t1

    # Composite over the photo (premultiplied linear RGB), at the render size.
    bg, bg_name = background(photos, bg_rng, res)
    alpha = np.clip(rgba[..., 3:4], 0.0, 1.0)
    lin = rgba[..., :3] + (1.0 - alpha) * bg
    if small:
        lin = resize_bilinear(lin, size)
    if blurred:
        lin = gaussian_blur(lin, sigma)
    srgb = linear_to_srgb(lin)
    srgb = srgb + noise * noise_rng.standard_normal(srgb.shape)
    srgb = np.clip(srgb, 0.0, 1.0)
    if use_jpeg:
        srgb = sc.jpeg_round_trip(srgb, quality, tmpdir)
    rgb8 = np.round(np.clip(srgb, 0, 1) * 255.0).astype(np.uint8)

    obj = depth < 50.0
    z = np.where(obj, depth, 0.0)
    dz = np.where(obj, np.maximum(np.round(z * DEPTH_SCALE), 1), 0)
    if dz.max() > 65535:
        raise RuntimeError("depth beyond the 16-bit PNG range")
    d16 = dz.astype(np.uint16)
    contained, tight = mask_box_check(fine < 50.0, fr["box"], size, FINE)

    stem = "%06d" % index
    write_atomic(os.path.join(args.out, "images", stem + ".png"), png_bytes(rgb8))
    write_atomic(
        os.path.join(args.out, "depth", stem + ".png"),
        png_bytes(d16, {DEPTH_KEY: "%g" % DEPTH_SCALE}),
    )
    k = fr["K"]
    r = fr["R"]
    corners = []
    for i in range(8):
        x = box_corner([float(v) for v in dims], i)
        p = [sum(r[a][b] * x[b] for b in range(3)) + fr["t"][a] for a in range(3)]
        corners.append([k[0][0] * p[0] / p[2] + k[0][2], k[1][1] * p[1] / p[2] + k[1][2]])
    ann = {
        "image": "images/%s.png" % stem,
        "depth": "depth/%s.png" % stem,
        "depth_scale": DEPTH_SCALE,
        "category": cat,
        "model_id": mid,
        "model_path": path,
        "viewpoint": {"azimuth": az, "elevation": el, "theta": th, "distance": d},
        "R": r,
        "t": fr["t"],
        "K": k,
        "image_size": size,
        "box": fr["box"],
        "corners_2d": corners,
        "dims": [float(v) for v in dims],
        "split": args.split,
        "index": index,
        "occlusion": 0.0,
        "renderer": RENDERER,
        "small": small,
        "render_size": res,
        "blurred": blurred,
        "blur_sigma": sigma,
        "jpeg_quality": quality,
        "noise_sigma": noise,
        "margin": fr["margin"],
        "background": bg_name,
        "lights": lights,
        "samples": args.samples,
        "mask_in_box": contained,
        "mask_box_tight": tight,
    }
    TIMING["post_and_write"] += time.time() - t2
    return ann, contained, tight


# ---------------------------------------------------------------- the run


def settings_of(args, cats, photos):
    return {
        "collection": args.collection,
        "seed": args.seed,
        "size": args.size,
        "samples": args.samples,
        "split": args.split,
        "categories": list(cats),
        "models": {c: [m for m, _ in v] for c, v in cats.items()},
        "backgrounds": [n for n, _ in photos],
        "distribution": DIST,
        "renderer": RENDERER,
    }


def read_done(out, count):
    """Finished samples of an earlier run: {index: line} whose files exist."""
    done = {}
    p = os.path.join(out, "annotations.jsonl")
    if not os.path.isfile(p):
        return done, 0
    dropped = 0
    with open(p, "rb") as f:
        text = f.read().decode("utf-8", "replace")
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            a = json.loads(line)
            i = int(a["index"])
        except (ValueError, KeyError, TypeError):
            dropped += 1
            continue
        if i < count and os.path.isfile(os.path.join(out, a["image"])) and os.path.isfile(os.path.join(out, a["depth"])):
            done[i] = line
    return done, dropped


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    args = parse_args(argv)
    tmpdir = tempfile.mkdtemp(prefix="blender_crops_")
    try:
        return run(args, argv, tmpdir)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def run(args, argv, tmpdir):
    t0 = time.time()
    if not os.path.isdir(args.collection):
        log("%s: not a folder" % args.collection)
        return 2
    cats = discover(args.collection, args.categories, args.models_from)
    if not cats:
        log("%s: no models (after --categories / --models-from)" % args.collection)
        return 2
    for d in ("images", "depth"):
        os.makedirs(os.path.join(args.out, d), exist_ok=True)
    sc = Scene(args, tmpdir)
    photos = load_photos(args.backgrounds) if args.backgrounds else []
    if args.backgrounds and not photos:
        log("%s: no readable JPEG/PNG photos" % args.backgrounds)
        return 2
    settings = settings_of(args, cats, photos)
    meta_path = os.path.join(args.out, "meta.json")
    old_checks = {}
    if os.path.isfile(meta_path):
        try:
            with open(meta_path) as f:
                old = json.load(f)
        except ValueError:
            old = {}
        if old.get("settings") and old["settings"] != settings:
            diff = sorted(k for k in set(settings) | set(old["settings"]) if settings.get(k) != old["settings"].get(k))
            log("%s was made with different settings (%s); use another OUT" % (args.out, ", ".join(diff)))
            return 2
        old_checks = old.get("checks", {})

    if not old_checks:
        # Settings first, so that a killed run's OUT still refuses other settings.
        write_atomic(meta_path, (json.dumps({"settings": settings, "complete": False}, indent=2) + "\n").encode())

    done, dropped = read_done(args.out, args.count)
    resumed = len(done)
    if dropped:
        log("dropped %d unreadable annotation line(s)" % dropped)
    todo = [i for i in range(args.count) if i not in done]
    jsonl = os.path.join(args.out, "annotations.jsonl")
    # Start the append file from the kept lines (drops a torn last line).
    write_atomic(jsonl, "".join(done[i] + "\n" for i in sorted(done)).encode())

    bad = {}  # model path -> {id, category, path, kind, message} (ids may repeat across synsets)
    frames = {}  # model path -> (matrix, norm, dims)
    checks = {"import_box_mismatch": dict(old_checks.get("import_box_mismatch", {}))}
    failed = []
    made = 0
    t_render = time.time()
    last_log = 0.0
    appended = open(jsonl, "a")
    queue = list(todo)
    while queue:
        groups = {}
        for i in queue:
            cat, mid, path, rng = plan(args.seed, i, cats, bad)
            if mid is None:
                failed.append({"index": i, "reason": "no good model in category %s" % cat})
                continue
            groups.setdefault((mid, path), []).append((i, cat, rng))
        queue = []
        for (mid, path), items in sorted(groups.items(), key=lambda g: g[1][0][0]):
            try:
                if path not in frames:
                    frames[path] = normalised_frame(path)
                matrix, norm, dims = frames[path]
                ti = time.time()
                err = sc.load_model(path, matrix, dims)
                TIMING["import"] += time.time() - ti
                if err > 1e-4:
                    checks["import_box_mismatch"][mid] = err
                    log("model %s: Blender's vertices span the normalised box to %.2e only" % (mid, err))
            except BadModel as e:
                cat = items[0][1]
                bad[path] = {"id": mid, "category": cat, "path": path, "kind": e.kind, "message": str(e)}
                log("skipped model %s (%s): %s" % (mid, e.kind, e))
                queue.extend(i for i, _, _ in items)
                continue
            for i, cat, rng in sorted(items, key=lambda x: x[0]):
                try:
                    ann, contained, tight = make_sample(sc, args, i, cat, mid, path, dims, norm, rng, photos, tmpdir)
                except Exception as e:  # noqa: BLE001 (recorded, the run goes on)
                    failed.append({"index": i, "model_id": mid, "reason": "%s: %s" % (type(e).__name__, e)})
                    log("sample %d failed: %s" % (i, e))
                    continue
                if not (contained and tight):
                    log("sample %d: mask box %s the annotated box" % (i, "outside" if not contained else "not tight to"))
                line = json.dumps(ann, separators=(",", ":"))
                done[i] = line
                appended.write(line + "\n")
                appended.flush()
                made += 1
                now = time.time()
                if now - last_log > 5.0 or made == len(todo):
                    rate = made / max(now - t_render, 1e-9)
                    left = len(todo) - made
                    log("%d/%d samples (%d resumed), %.2f samples/s, ETA %ds" % (len(done), args.count, resumed, rate, int(left / max(rate, 1e-9))))
                    last_log = now
    appended.close()
    sc.clear_model()
    elapsed = time.time() - t_render
    write_atomic(jsonl, "".join(done[i] + "\n" for i in sorted(done)).encode())

    # Counts of everything now in OUT (resumed samples included).
    per_cat = {}
    totals = {"small": 0, "blurred": 0, "jpeg": 0}
    checks["mask_box_checked"] = len(done)
    checks["mask_box_contain_failures"] = 0
    checks["mask_box_tight_failures"] = 0
    for i in sorted(done):
        a = json.loads(done[i])
        per_cat[a["category"]] = per_cat.get(a["category"], 0) + 1
        totals["small"] += bool(a.get("small"))
        totals["blurred"] += bool(a.get("blurred"))
        totals["jpeg"] += a.get("jpeg_quality") is not None
        checks["mask_box_contain_failures"] += not a.get("mask_in_box", False)
        checks["mask_box_tight_failures"] += not a.get("mask_box_tight", False)
    meta = {
        "command_line": ["blender", "-b", "--python-exit-code", "1", "-P", os.path.relpath(__file__)] + ["--"] + argv,
        "seed": args.seed,
        "count": args.count,
        "threads": args.threads,
        "settings": settings,
        "blender_version": bpy.app.version_string,
        "cycles": {"device": "CPU", "samples": args.samples, "denoising": sc.denoise, "depth_pass": "1 sample at each pixel centre (box filter 0.01 px), rendered at %d x S and subsampled" % FINE},
        "models_per_category": {c: len(v) for c, v in cats.items()},
        "skipped_models": sorted(bad.values(), key=lambda b: (b["category"], b["id"], b["path"])),
        "report": {
            "samples": len(done),
            "generated": made,
            "resumed": resumed,
            "failed": failed,
            "per_category": per_cat,
            "flags": totals,
            "seconds": round(elapsed, 2),
            "total_seconds": round(time.time() - t0, 2),
            "samples_per_s": round(made / elapsed, 4) if made else None,
            "timing": {k: round(v, 2) for k, v in TIMING.items()},
        },
        "checks": checks,
        "complete": len(done) == args.count,
    }
    write_atomic(meta_path, (json.dumps(meta, indent=2) + "\n").encode())
    log("done: %d samples in OUT, %d made in %.1f s, %d failed, mask-box failures %d contain / %d tight"
        % (len(done), made, elapsed, len(failed), checks["mask_box_contain_failures"], checks["mask_box_tight_failures"]))
    return 1 if failed else 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    if code:
        sys.exit(code)
