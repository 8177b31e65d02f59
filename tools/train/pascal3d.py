"""Pascal3D+ → annotations.jsonl (the gen-queries contract), for users who have
the data set (it cannot be downloaded here).

Reads ``Annotations/<cls>_<pascal|imagenet>/<id>.mat`` (``record.objects[i]``:
``class``, ``bbox``, ``cad_index``, ``viewpoint.{azimuth, elevation, theta,
distance, focal, px, py, viewport}``), ``Images/<cls>_<set>/<filename>`` and
``CAD/<cls>/<nn>.off``. Camera (toolkit ``project_3d.m``, angles in degrees):
C = d·(cos e·sin a, −cos e·cos a, sin e), R = Rx(−(π/2−e))·Rz(−a),
x = [M·f 0 0; 0 M·f 0; 0 0 −1]·[R | −R·C]·X, perspective divide, rotate by θ in
2D, flip y, add (px, py). In OpenCV axes that is R_cv = diag(1,−1,−1)·Rz(θ)·R,
t_cv = −R_cv·C, K = [[M·f, 0, px], [0, M·f, py], [0, 0, 1]].

Pascal pixel coordinates (bbox, px, py) are MATLAB's (pixel k's centre at k,
1-based); ours have pixel i's centre at i + 0.5, so we subtract 0.5. Each object
is cropped to the square of side max(w, h) centred on its bbox (optionally with
random jitter copies for training), resized to S×S; R, t are those of the model
normalised as in src/mesh (centred on its box, longest side 1), K that of the
crop. Objects with distance == 0 (coarse annotations) are skipped and counted.
"""

import argparse
import json
import os

import numpy as np
from PIL import Image
from scipy import ndimage

from . import CATEGORIES
from .geometry import box_corners, rot_x, rot_z

D_FLIP = np.diag([1.0, -1.0, -1.0])


class PascalError(Exception):
    pass


def pascal_camera(azimuth, elevation, theta, distance):
    """(R_pascal, C, R_cv, t_cv) of a Pascal3D+ viewpoint (degrees)."""
    a, e, th = np.radians([azimuth, elevation, theta])
    C = distance * np.array([np.cos(e) * np.sin(a), -np.cos(e) * np.cos(a), np.sin(e)])
    R = rot_x(-(np.pi / 2 - e)) @ rot_z(-a)
    R_cv = D_FLIP @ rot_z(th) @ R
    return R, C, R_cv, -R_cv @ C


def project_toolkit(points, vp):
    """project_3d.m verbatim (Pascal image coordinates): used to check R_cv/K."""
    R, C, _, _ = pascal_camera(vp["azimuth"], vp["elevation"], vp["theta"], vp["distance"])
    M, f = vp.get("viewport", 3000.0), vp.get("focal", 1.0)
    P = np.diag([M * f, M * f, -1.0]) @ np.hstack([R, (-R @ C)[:, None]])
    X = np.hstack([np.asarray(points, float), np.ones((len(points), 1))])
    x = X @ P.T
    x = x[:, :2] / x[:, 2:3]
    th = np.radians(vp["theta"])
    R2 = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    x = x @ R2.T
    x[:, 1] = -x[:, 1]
    return x + np.array([vp["px"], vp["py"]])


def pascal_K(vp):
    M, f = vp.get("viewport", 3000.0), vp.get("focal", 1.0)
    return np.array([[M * f, 0, vp["px"]], [0, M * f, vp["py"]], [0, 0, 1.0]])


def read_off(path):
    """Vertices [N, 3] of an OFF file (header may share its line with the counts)."""
    try:
        with open(path) as f:
            toks = f.read().split()
    except OSError as e:
        raise PascalError(f"cannot read CAD model {path}: {e}") from e
    if not toks or not toks[0].startswith("OFF"):
        raise PascalError(f"{path}: not an OFF file")
    rest = toks[1:] if toks[0] == "OFF" else [toks[0][3:]] + toks[1:]
    try:
        nv = int(rest[0])
        v = np.array(rest[3 : 3 + 3 * nv], float).reshape(nv, 3)
    except (ValueError, IndexError) as e:
        raise PascalError(f"{path}: bad OFF header or vertex list: {e}") from e
    if nv == 0:
        raise PascalError(f"{path}: no vertices")
    return v


def _field(s, name, default=None):
    v = getattr(s, name, default)
    if isinstance(v, np.ndarray) and v.size == 0:
        return default
    return v


def _objects(record):
    objs = _field(record, "objects")
    if objs is None:
        return []
    return list(np.atleast_1d(objs).ravel())


def crop(img, x0, y0, L, S):
    """S×S crop of the square [x0, x0+L)×[y0, y0+L) (continuous coords), bilinear,
    pre-blurred against aliasing when shrinking; outside the image is 0."""
    a = np.asarray(img, np.float32)
    k = L / S
    if k > 1.5:
        a = ndimage.gaussian_filter(a, (0.4 * k, 0.4 * k, 0))
    g = (np.arange(S) + 0.5) * k - 0.5
    yy, xx = np.meshgrid(y0 + g, x0 + g, indexing="ij")
    out = np.stack(
        [ndimage.map_coordinates(a[..., c], [yy, xx], order=1, mode="constant") for c in range(3)],
        -1,
    )
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def convert_object(obj_vp, bbox, verts, image, S, rng=None, jitter=0.0):
    """One object → (crop uint8 [S,S,3], record fields). bbox in Pascal coords."""
    vp = obj_vp
    _, _, R, t = pascal_camera(vp["azimuth"], vp["elevation"], vp["theta"], vp["distance"])
    lo, hi = verts.min(0), verts.max(0)
    ext = hi - lo
    scale = ext.max()
    centre = (hi + lo) / 2
    corners_world = box_corners(ext) + centre
    full = project_toolkit(corners_world, vp) - 0.5
    x1, y1, x2, y2 = (float(v) for v in bbox)
    bx0, by0, bx1, by1 = x1 - 1.0, y1 - 1.0, x2, y2
    L = max(bx1 - bx0, by1 - by0)
    cx, cy = (bx0 + bx1) / 2, (by0 + by1) / 2
    if jitter > 0 and rng is not None:
        cx += rng.uniform(-jitter, jitter) * L
        cy += rng.uniform(-jitter, jitter) * L
        L *= 1.0 + rng.uniform(-jitter, jitter)
    x0, y0 = cx - L / 2, cy - L / 2
    A = np.array([[S / L, 0, -x0 * S / L], [0, S / L, -y0 * S / L], [0, 0, 1.0]])
    Kfull = pascal_K(vp) - np.array([[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0]])
    K = A @ Kfull
    t_norm = (R @ centre + t) / scale
    corners = (full - [x0, y0]) * (S / L)
    box = [(bx0 - x0) * S / L, (by0 - y0) * S / L, (bx1 - x0) * S / L, (by1 - y0) * S / L]
    rec = {
        "R": R.tolist(),
        "t": t_norm.tolist(),
        "K": K.tolist(),
        "image_size": S,
        "box": box,
        "corners_2d": corners.tolist(),
        "dims": (ext / scale).tolist(),
        "viewpoint": {k: float(vp[k]) for k in ("azimuth", "elevation", "theta", "distance")},
    }
    return crop(image, x0, y0, L, S), rec


def convert(
    root,
    out,
    size=64,
    classes=CATEGORIES,
    subsets=("pascal", "imagenet"),
    split="train",
    jitter_copies=0,
    jitter=0.1,
    seed=0,
    skip_occluded=False,
):
    """Converts a Pascal3D+ tree; returns counts."""
    from scipy.io import loadmat

    rng = np.random.default_rng(seed)
    os.makedirs(os.path.join(out, "images"), exist_ok=True)
    counts = {"objects": 0, "written": 0, "coarse_skipped": 0, "other_skipped": 0, "errors": 0}
    cad_cache = {}
    with open(os.path.join(out, "annotations.jsonl"), "w") as fo:
        for cls in classes:
            for sub in subsets:
                adir = os.path.join(root, "Annotations", f"{cls}_{sub}")
                if not os.path.isdir(adir):
                    continue
                for fn in sorted(os.listdir(adir)):
                    if not fn.endswith(".mat"):
                        continue
                    mpath = os.path.join(adir, fn)
                    try:
                        rec = loadmat(mpath, squeeze_me=True, struct_as_record=False)["record"]
                    except (OSError, KeyError, ValueError) as e:
                        print(f"warning: {mpath}: {e}")
                        counts["errors"] += 1
                        continue
                    image = None
                    for k, o in enumerate(_objects(rec)):
                        if _field(o, "class") != cls:
                            continue
                        counts["objects"] += 1
                        v = _field(o, "viewpoint")
                        if v is None:
                            counts["other_skipped"] += 1
                            continue
                        vp = {
                            n: float(_field(v, n, d))
                            for n, d in (
                                ("azimuth", 0.0),
                                ("elevation", 0.0),
                                ("theta", 0.0),
                                ("distance", 0.0),
                                ("focal", 1.0),
                                ("px", 0.0),
                                ("py", 0.0),
                                ("viewport", 3000.0),
                            )
                        }
                        if vp["distance"] == 0:
                            counts["coarse_skipped"] += 1
                            continue
                        if skip_occluded and (
                            _field(o, "occluded", 0) or _field(o, "truncated", 0)
                        ):
                            counts["other_skipped"] += 1
                            continue
                        try:
                            cad = int(_field(o, "cad_index"))
                            cpath = os.path.join(root, "CAD", cls, f"{cad:02d}.off")
                            if cpath not in cad_cache:
                                cad_cache[cpath] = read_off(cpath)
                            if image is None:
                                ipath = os.path.join(
                                    root, "Images", f"{cls}_{sub}", str(_field(rec, "filename"))
                                )
                                image = np.asarray(Image.open(ipath).convert("RGB"))
                            for j in range(1 + jitter_copies):
                                img, r = convert_object(
                                    vp,
                                    np.asarray(_field(o, "bbox"), float),
                                    cad_cache[cpath],
                                    image,
                                    size,
                                    rng,
                                    jitter if j > 0 else 0.0,
                                )
                                name = f"{cls}_{sub}_{os.path.splitext(fn)[0]}_{k}_{j}.png"
                                Image.fromarray(img).save(os.path.join(out, "images", name))
                                r.update(
                                    {
                                        "image": f"images/{name}",
                                        "category": cls,
                                        "model_id": f"{cls}_{cad:02d}",
                                        "model_path": cpath,
                                        "split": split,
                                        "source": mpath,
                                    }
                                )
                                fo.write(json.dumps(r) + "\n")
                                counts["written"] += 1
                        except (PascalError, OSError, TypeError, ValueError) as e:
                            print(f"warning: {mpath} object {k}: {e}")
                            counts["errors"] += 1
    return counts


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m tools.train pascal3d",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--root", required=True, help="PASCAL3D+_release1.1 folder")
    ap.add_argument("--out", required=True)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--split", default="train", help="split written into every record")
    ap.add_argument("--subsets", default="pascal,imagenet")
    ap.add_argument("--classes", default=",".join(CATEGORIES))
    ap.add_argument(
        "--jitter-copies",
        type=int,
        default=0,
        help="extra randomly jittered crops per object (training)",
    )
    ap.add_argument("--skip-occluded", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    counts = convert(
        a.root,
        a.out,
        a.size,
        a.classes.split(","),
        a.subsets.split(","),
        a.split,
        a.jitter_copies,
        seed=a.seed,
        skip_occluded=a.skip_occluded,
    )
    print(json.dumps(counts))
    return counts


if __name__ == "__main__":
    main()
