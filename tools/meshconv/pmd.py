"""0 A.D. models as OBJ: its PMD meshes (`PSMD`, versions 1–4) and its actors (XML that
puts a mesh, its textures and its props together), read straight out of the game's
`public.zip`. Python stdlib only.

PMD layout (little-endian; Wildfire Games' format documentation):

    "PSMD" u32 version u32 data_size
    u32 n_vertices  [u32 n_uv_sets, version >= 4; else 1]
    n_vertices × { f32 pos[3]  f32 normal[3]  f32 uv[2 × n_uv_sets]  u8 bones[4]  f32 weights[4] }
    u32 n_faces     n_faces × u16 index[3]
    u32 n_bones     n_bones × { f32 translation[3]  f32 rotation (x, y, z, w) }
    [version >= 2]  u32 n_props  n_props × { u32 len  char name[len]  f32 t[3]  f32 q[4]  u8 bone }

Positions are stored in the rest pose (world space, version >= 3), so a static model needs
no skinning. An actor's props hang at the mesh's prop points, each transform being
translation · rotation (the bone is ignored: static rest pose). Only the first variant of
each actor group is taken (its `file=` variant merged in), as the game shows by default;
skins are written as PNG with the owner's colour mixed in (`dds.py`); rigged props (crew, horses: `skeletal/` meshes) and effects are left out.
"""

import json
import math
import os
import struct
import xml.etree.ElementTree as ET
import zlib

from . import dds

# Props that are not part of the object's shape: projectiles, effects, garrison flags.
SKIP_PROP = ("projectile", "particle", "fire", "smoke", "dust", "splash", "wake", "garrison",
             "selection", "decal", "water", "flag")
MAX_DEPTH = 4
# Players 1-8 of `simulation/data/settings/player_defaults.json` (0 A.D. A26), used when the
# archive lacks that file.
PLAYER_COLOURS = [(21, 55, 149), (150, 20, 20), (86, 180, 31), (231, 200, 5), (50, 170, 170),
                  (160, 80, 200), (220, 115, 16), (64, 64, 64)]


class PmdError(ValueError):
    pass


def read_pmd(data, name="PMD"):
    """→ (positions, normals, uvs, faces, props {name: (t, q)})."""
    if len(data) < 12 or data[:4] != b"PSMD":
        raise PmdError(f"{name}: not a PMD file (no PSMD magic)")
    version, size = struct.unpack_from("<II", data, 4)
    if not 1 <= version <= 4:
        raise PmdError(f"{name}: PMD version {version} not supported (1-4)")
    if size != len(data) - 12:
        raise PmdError(f"{name}: data size {size} does not match the file ({len(data) - 12})")
    off = 12

    def take(fmt):
        nonlocal off
        n = struct.calcsize(fmt)
        if off + n > len(data):
            raise PmdError(f"{name}: truncated at byte {off}")
        v = struct.unpack_from(fmt, data, off)
        off += n
        return v

    (nv,) = take("<I")
    n_uv = take("<I")[0] if version >= 4 else 1
    vsize = 4 * (6 + 2 * n_uv) + 4 + 16
    if n_uv > 16 or nv * vsize > len(data) - off:
        raise PmdError(f"{name}: {nv} vertices of {n_uv} UV sets do not fit in the file")
    pos, nrm, uvs = [], [], []
    vfmt = f"<6f{2 * n_uv}f4B4f"
    for _ in range(nv):
        v = take(vfmt)
        pos.append(v[0:3])
        nrm.append(v[3:6])
        uvs.append(v[6:8] if n_uv else (0.0, 0.0))
    (nf,) = take("<I")
    if nf * 6 > len(data) - off:
        raise PmdError(f"{name}: {nf} faces do not fit in the file")
    faces = []
    for _ in range(nf):
        f = take("<3H")
        if max(f) >= nv:
            raise PmdError(f"{name}: face index {max(f)} out of {nv} vertices")
        faces.append(f)
    (nb,) = take("<I")
    if nb * 28 > len(data) - off:
        raise PmdError(f"{name}: {nb} bones do not fit in the file")
    off += nb * 28
    props = {}
    if version >= 2:
        (npp,) = take("<I")
        for _ in range(npp):
            (ln,) = take("<I")
            if ln > len(data) - off:
                raise PmdError(f"{name}: prop point name of {ln} bytes does not fit")
            pname = data[off:off + ln].decode("ascii", "replace").rstrip("\0")
            off += ln
            v = take("<7fB")
            props[pname] = (v[0:3], v[3:7])
    if not all(math.isfinite(c) for p in pos for c in p):
        raise PmdError(f"{name}: non-finite vertex")
    return pos, nrm, uvs, faces, props


def quat_matrix(q):
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]


def compose(a, b):
    """(R, t) ∘ (R', t'): apply b, then a."""
    ra, ta = a
    rb, tb = b
    r = [[sum(ra[i][k] * rb[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    t = [sum(ra[i][k] * tb[k] for k in range(3)) + ta[i] for i in range(3)]
    return r, t


IDENTITY = ([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], [0.0, 0.0, 0.0])


class Zip:
    """Name lookup in public.zip that tolerates the `.cached.*` names of a packaged mod."""

    def __init__(self, zf):
        self.zf = zf
        self.names = set(zf.namelist())

    def read(self, *candidates):
        for c in candidates:
            if c in self.names:
                return self.zf.read(c)
        return None


def actor_parts(z, actor_path, depth=0):
    """Meshes of an actor and its props: [(mesh path, texture path or None, material
    file or None, (R, t))] in the actor's frame, each mesh at the prop point it hangs from."""
    if depth > MAX_DEPTH:
        return []
    raw = z.read("art/actors/" + actor_path)
    if raw is None:
        raise PmdError(f"actor {actor_path} not in the archive")
    root = ET.fromstring(raw)
    mesh, tex, props = None, None, []
    material = (root.findtext("material") or "").strip() or None
    for group in root.findall("group"):
        variant = group.find("variant")
        if variant is None:
            continue
        layers = [variant]
        if variant.get("file"):
            vraw = z.read("art/variants/" + variant.get("file"))
            if vraw is not None:
                layers.append(ET.fromstring(vraw))
        for v in layers:
            m = v.find("mesh")
            if m is not None and m.text and mesh is None:
                mesh = m.text.strip()
            if material is None and (v.findtext("material") or "").strip():
                material = v.findtext("material").strip()
            for t in v.iter("texture"):
                if t.get("name") == "baseTex" and tex is None:
                    tex = t.get("file")
            for p in v.iter("prop"):
                props.append((p.get("actor") or "", p.get("attachpoint") or "root"))
    if mesh is None or mesh.startswith("skeletal/"):
        return []  # no mesh, or a rigged figure (a crew member, a horse): not the object
    parts = [(mesh, tex, material, IDENTITY)]
    data = z.read("art/meshes/" + mesh + ".cached.pmd", "art/meshes/" + mesh[:-4] + ".pmd")
    if data is None:
        raise PmdError(f"mesh {mesh} of actor {actor_path} not in the archive")
    points = read_pmd(data, mesh)[4]
    for actor, point in props:
        if not actor or any(s in actor.lower() for s in SKIP_PROP):
            continue
        if point == "root":
            at = IDENTITY
        elif point in points:
            t, q = points[point]
            at = (quat_matrix(q), list(t))
        else:
            continue  # a prop point this mesh lacks: the game does not show it either
        for m, tx, mat, rt in actor_parts(z, actor, depth + 1):
            parts.append((m, tx, mat, compose(at, rt)))
    return parts


def texture_bytes(z, tex):
    """A skin's DDS as packaged (`NAME.png.cached.dds`, `NAME.dds.cached.dds`, `NAME.dds`)."""
    if not tex:
        return None
    base = "art/textures/skins/" + tex
    stem = os.path.splitext(base)[0]
    return z.read(base + ".cached.dds", stem + ".dds.cached.dds", stem + ".png.cached.dds",
                  stem + ".dds")


def player_colour(z, actor_path):
    """The colour of one of the game's eight players (`player_defaults.json`, a built-in copy
    if the archive lacks it), picked by the actor's path: the same model always gets the
    same owner, and a collection of ships gets all eight."""
    palette = PLAYER_COLOURS
    raw = z.read("simulation/data/settings/player_defaults.json")
    if raw is not None:
        try:
            players = json.loads(raw.decode("utf-8"))["PlayerData"][1:9]
            palette = [(p["Color"]["r"], p["Color"]["g"], p["Color"]["b"]) for p in players]
        except (ValueError, KeyError, TypeError):
            pass
    return palette[zlib.crc32(actor_path.encode()) % len(palette)]


def actor_to_obj(zf, actor_path, out_obj, player=None):
    """Writes the actor (mesh and props) as OBJ + MTL, its base textures beside it as PNG
    (`dds.py`): a `player_*` material's texture mixed over the `player` colour where its
    alpha is below 1, as the game draws it (default: `player_colour`).
    Returns {"vertices", "faces", "textures", "parts" (meshes put together)}."""
    z = Zip(zf)
    if player is None:
        player = player_colour(z, actor_path)
    parts = actor_parts(z, actor_path)
    if not parts:
        raise PmdError(f"actor {actor_path} has no mesh")
    out_dir = os.path.dirname(out_obj) or "."
    stem = os.path.splitext(os.path.basename(out_obj))[0]
    lines = [f"mtllib {stem}.mtl\n"]
    mtl, textures, base = [], [], 0
    nfaces = 0
    for k, (mesh, tex, material, (r, t)) in enumerate(parts):
        data = z.read("art/meshes/" + mesh + ".cached.pmd", "art/meshes/" + mesh[:-4] + ".pmd")
        pos, nrm, uvs, faces, _ = read_pmd(data, mesh)
        mat = f"part{k}"
        mtl.append(f"newmtl {mat}\nKd 0.8 0.8 0.8\n")
        raw = texture_bytes(z, tex)
        if raw is not None:
            mixed = (material or "").startswith("player")
            name = os.path.basename(os.path.splitext(tex)[0]) + ("_player" if mixed else "") + ".png"
            if name not in textures:
                png = dds.dds_to_png(raw, player if mixed else None, name=tex)
                with open(os.path.join(out_dir, name), "wb") as f:
                    f.write(png)
                textures.append(name)
            mtl.append(f"map_Kd {name}\n")
        for p in pos:
            q = [sum(r[i][j] * p[j] for j in range(3)) + t[i] for i in range(3)]
            lines.append(f"v {q[0]:.6g} {q[1]:.6g} {q[2]:.6g}\n")
        for u, v in uvs:
            lines.append(f"vt {u:.6g} {1.0 - v:.6g}\n")  # DDS rows run top-down
        for n in nrm:
            q = [sum(r[i][j] * n[j] for j in range(3)) for i in range(3)]
            lines.append(f"vn {q[0]:.6g} {q[1]:.6g} {q[2]:.6g}\n")
        lines.append(f"usemtl {mat}\n")
        for f in faces:
            # PMD triangles run clockwise seen from outside (the normals say so): OBJ
            # wants them counter-clockwise, or shading renderers light the inside.
            a, c, b = (base + i + 1 for i in f)
            lines.append(f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}\n")
        base += len(pos)
        nfaces += len(faces)
    with open(out_obj, "w") as f:
        f.writelines(lines)
    with open(os.path.join(out_dir, stem + ".mtl"), "w") as f:
        f.writelines(mtl)
    return {"vertices": base, "faces": nfaces, "textures": textures, "parts": len(parts)}


if __name__ == "__main__":  # from tools/: python3 -m meshconv.pmd PUBLIC.zip ACTOR.xml OUT.obj
    import sys
    import zipfile

    with zipfile.ZipFile(sys.argv[1]) as zf:
        print(actor_to_obj(zf, sys.argv[2], sys.argv[3]))
