"""SuperTuxKart SPM meshes (the binary mesh format of SuperTuxKart 1.x) as OBJ + MTL.
Python stdlib only; static geometry only.

Layout (little-endian), as read by stk-code's src/graphics/sp_mesh_loader.cpp
(SPMeshLoader) and written by stk-blender's io_scene_spm/export_spm.py:

    "SP"
    u8  (version << 3) | type    version 1; type 0 SPMS (space partitioned, never used,
                                 unsupported), 1 SPMA (armature), anything else SPMN (static)
    u8  flags                    bit 0 normals, bit 1 vertex colours, bit 2 tangents
    f32 bbox[6]                  min xyz, max xyz (unused here)
    u16 n_materials              n_materials × { u8 len  tex1[len]  u8 len  tex2[len] }
                                 (a material has UV set 1 iff tex1 is non-empty and UV set 2
                                 iff tex2 is non-empty: there is no separate UV flag)
    u16 n_sectors                always 1
    n_sectors × {
      u16 n_buffers
      n_buffers × {
        u32 n_vertices  u32 n_indices  u16 material_id
        n_vertices × {
          f32 position[3]
          [normals]   u32 normal, 10_10_10_2 signed normalised (x bits 0-9, y 10-19, z 20-29)
          [colours]   u8 tag: 128 = white, else u8 r, g, b follow
          [tex1]      f16 u, v  [tex2] f16 u2, v2  [tangents] u32 packed tangent
          [SPMA]      i16 joint[4]  f16 weight[4]
        }
        n_indices × (u8 if n_vertices <= 255, u16 if <= 65535, else u32)
      }
    }
    [SPMA] u8 n_armatures  u16 bind_frame  n_armatures × armature (read only to check it)

SPM uses Irrlicht's left-handed frame (+Y up; the exporter writes Blender's (x, z, y))
with clockwise front faces and V measured from the top of the texture. The OBJ gets
(x, y, -z), reversed triangle winding and vt = (u, 1 - v): the right-handed, +Y-up,
counter-clockwise frame Blender's own OBJ export gives. For SPMA files the stored
positions are already posed at the exporter's static frame; they are written unchanged.
"""

import math
import os
import struct
import sys

SPM_VERSION = 1

_F3 = struct.Struct("<3f")
_U32 = struct.Struct("<I")
_U16 = struct.Struct("<H")
_HALF2 = struct.Struct("<2e")
_BUFFER_HEAD = struct.Struct("<IIH")


class _Reader:
    """Bounds-checked little-endian reader over a bytes object."""

    def __init__(self, data, name):
        self.data = data
        self.pos = 0
        self.name = name

    def remaining(self):
        return len(self.data) - self.pos

    def need(self, n, what):
        if n < 0 or self.pos + n > len(self.data):
            raise ValueError(
                f"{self.name}: truncated SPM file: {what} needs {n} bytes at offset "
                f"{self.pos}, only {self.remaining()} left")

    def take(self, n, what):
        self.need(n, what)
        start = self.pos
        self.pos += n
        return self.data[start:self.pos]

    def unpack(self, st, what):
        self.need(st.size, what)
        out = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return out

    def u8(self, what):
        self.need(1, what)
        v = self.data[self.pos]
        self.pos += 1
        return v

    def u16(self, what):
        return self.unpack(_U16, what)[0]

    def string(self, what):
        n = self.u8(what + " length")
        raw = self.take(n, what)
        return raw.decode("utf-8", errors="replace")


def _unpack_normal(packed):
    """10_10_10_2 signed normalised vector (as mini_glm's extractNormalizedSignedFloats)."""
    out = []
    for shift in (0, 10, 20):
        part = (packed >> shift) & 1023
        out.append((part - 1024) / 512.0 if part & 512 else part / 511.0)
    x, y, z = out
    n = math.sqrt(x * x + y * y + z * z)
    if n > 0.0:
        x, y, z = x / n, y / n, z / n
    return x, y, z


def _finite(v):
    return v if math.isfinite(v) else 0.0


def _texture_base(name):
    """The stored texture name as a plain base name, safe on one MTL line."""
    name = name.replace("\\", "/").rsplit("/", 1)[-1]
    return "".join(ch for ch in name if ch >= " " and ch != "\x7f").strip()


def _skip_armatures(r):
    """Walk the SPMA animation block, checking every count against the bytes left."""
    n_arm = r.u8("armature count")
    r.u16("bind frame")
    for a in range(n_arm):
        what = f"armature {a}"
        r.u16(what + " used joint count")
        n_joints = r.u16(what + " joint count")
        for j in range(n_joints):
            r.string(f"{what} joint {j} name")
        # bind matrices (loc, rot, scale: 10 f32 each), then an i16 parent per joint
        r.take(n_joints * 40, what + " joint matrices")
        r.take(n_joints * 2, what + " parent table")
        n_frames = r.u16(what + " frame count")
        r.need(n_frames * (2 + n_joints * 40), what + " frames")
        r.pos += n_frames * (2 + n_joints * 40)


def _read_spm(path):
    with open(path, "rb") as f:
        data = f.read()
    r = _Reader(data, path)
    if r.take(2, "magic") != b"SP":
        raise ValueError(f"{path}: not an SPM file (magic is not 'SP')")
    byte = r.u8("version/type byte")
    version = byte >> 3
    if version != SPM_VERSION:
        raise ValueError(f"{path}: unsupported SPM version {version} (expected {SPM_VERSION})")
    kind = byte & 0x07
    if kind == 0:
        raise ValueError(f"{path}: space-partitioned SPM (SPMS) is not supported")
    skinned = kind == 1
    flags = r.u8("flags byte")
    has_normal = bool(flags & 1)
    has_color = bool(flags & 2)
    has_tangent = bool(flags & 4)
    r.take(24, "bounding box")

    n_mat = r.u16("material count")
    r.need(n_mat * 2, "material table")
    materials = []
    for m in range(n_mat):
        # UV sets follow the stored (raw) names being non-empty, whatever the cleanup leaves
        tex1 = r.string(f"material {m} texture 1")
        tex2 = r.string(f"material {m} texture 2")
        materials.append((_texture_base(tex1), tex1 != "", tex2 != ""))

    n_sectors = r.u16("sector count")
    buffers = []
    for s in range(n_sectors):
        n_buf = r.u16(f"sector {s} buffer count")
        r.need(n_buf * _BUFFER_HEAD.size, f"sector {s} buffer headers")
        for b in range(n_buf):
            what = f"buffer {len(buffers)}"
            n_vert, n_idx, mat_id = r.unpack(_BUFFER_HEAD, what + " header")
            if mat_id >= n_mat:
                raise ValueError(
                    f"{path}: {what} uses material {mat_id} but only {n_mat} are defined")
            uv1, uv2 = materials[mat_id][1], materials[mat_id][2]
            stride = 12 + 4 * has_normal + has_color + (
                (4 + 4 * uv2 + 4 * has_tangent) if uv1 else 0) + 16 * skinned
            idx_size = 1 if n_vert <= 255 else 2 if n_vert <= 65535 else 4
            # the smallest vertex (white colour tag) is `stride` bytes; check before reading
            r.need(n_vert * stride, f"{what} vertices ({n_vert})")
            if n_idx % 3:
                raise ValueError(f"{path}: {what} index count {n_idx} is not a multiple of 3")

            pos, nor, uvs = [], [], []
            d = r.data
            end = len(d)
            p = r.pos
            for _ in range(n_vert):
                v0 = p
                if v0 + stride > end:
                    raise ValueError(
                        f"{path}: truncated SPM file: {what} vertex data runs past the end")
                xyz = _F3.unpack_from(d, p)
                if not all(map(math.isfinite, xyz)):
                    raise ValueError(f"{path}: {what} has a non-finite vertex position")
                pos.append(xyz)
                p += 12
                if has_normal:
                    nor.append(_unpack_normal(_U32.unpack_from(d, p)[0]))
                    p += 4
                if has_color:
                    tag = d[p]
                    p += 1
                    if tag != 128:  # r, g, b follow (colours are not written to the OBJ)
                        p += 3
                        if v0 + stride + 3 > end:
                            raise ValueError(f"{path}: truncated SPM file: {what} "
                                             "vertex data runs past the end")
                if uv1:
                    uvs.append(_HALF2.unpack_from(d, p))
                    p += 4 + 4 * uv2 + 4 * has_tangent
                if skinned:
                    p += 16
            r.pos = p

            raw = r.take(n_idx * idx_size, f"{what} indices ({n_idx} x {idx_size} bytes)")
            if idx_size == 1:
                idx = list(raw)
            else:
                idx = list(struct.unpack(f"<{n_idx}{'H' if idx_size == 2 else 'I'}", raw))
            if idx and max(idx) >= n_vert:
                raise ValueError(
                    f"{path}: {what} index {max(idx)} out of range ({n_vert} vertices)")
            buffers.append((mat_id, pos, nor, uvs, idx))

    if skinned:
        _skip_armatures(r)
    return materials, buffers


def _fmt(v):
    s = "%.6g" % v
    return "0" if s == "-0" else s


def to_obj(src: str, out_obj: str) -> dict:
    """Convert SPM `src` into OBJ `out_obj` plus a `.mtl` beside it.

    Returns {"vertices": n, "faces": n, "textures": [texture file names]}; raises
    ValueError for a truncated or invalid file."""
    materials, buffers = _read_spm(src)
    if not buffers or not any(b[4] for b in buffers):
        raise ValueError(f"{src}: SPM file has no triangles")

    used = sorted({b[0] for b in buffers})
    mat_names = {}
    for m in used:
        tex = materials[m][0]
        stem = os.path.splitext(tex)[0] if tex else "untextured"
        safe = "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in stem)
        mat_names[m] = f"mat{m}_{safe}"

    mtl_path = os.path.splitext(out_obj)[0] + ".mtl"
    textures = []
    mtl = ["# SuperTuxKart SPM materials"]
    for m in used:
        mtl.append(f"newmtl {mat_names[m]}")
        mtl.append("Kd 0.8 0.8 0.8")
        tex = materials[m][0]
        if tex:
            mtl.append(f"map_Kd {tex}")
            if tex not in textures:
                textures.append(tex)
        mtl.append("")

    out = [f"# converted from {os.path.basename(src)} (SuperTuxKart SPM)",
           f"mtllib {os.path.basename(mtl_path)}"]
    faces_out = []
    nv = nt = nn = 0
    n_faces = 0
    for bi, (mat_id, pos, nor, uvs, idx) in enumerate(buffers):
        out.extend(f"v {_fmt(x)} {_fmt(y)} {_fmt(-z)}" for x, y, z in pos)
        if uvs:
            out.extend(f"vt {_fmt(_finite(u))} {_fmt(1.0 - _finite(v))}" for u, v in uvs)
        if nor:
            out.extend(f"vn {_fmt(x)} {_fmt(y)} {_fmt(-z)}" for x, y, z in nor)
        faces_out.append(f"g buffer{bi}")
        faces_out.append(f"usemtl {mat_names[mat_id]}")
        if uvs and nor:
            ref = lambda i: f"{nv + i + 1}/{nt + i + 1}/{nn + i + 1}"
        elif uvs:
            ref = lambda i: f"{nv + i + 1}/{nt + i + 1}"
        elif nor:
            ref = lambda i: f"{nv + i + 1}//{nn + i + 1}"
        else:
            ref = lambda i: f"{nv + i + 1}"
        for k in range(0, len(idx), 3):
            a, b, c = idx[k], idx[k + 1], idx[k + 2]
            if a == b or b == c or a == c:
                continue  # degenerate triangle
            # clockwise (left-handed) -> counter-clockwise (right-handed)
            faces_out.append(f"f {ref(c)} {ref(b)} {ref(a)}")
            n_faces += 1
        nv += len(pos)
        nt += len(uvs)
        nn += len(nor)
    if n_faces == 0:
        raise ValueError(f"{src}: SPM file has only degenerate triangles")

    with open(mtl_path, "w", encoding="utf-8") as f:
        f.write("\n".join(mtl) + "\n")
    with open(out_obj, "w", encoding="utf-8") as f:
        f.write("\n".join(out))
        f.write("\n")
        f.write("\n".join(faces_out))
        f.write("\n")
    return {"vertices": nv, "faces": n_faces, "textures": textures}


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: spm.py SRC.spm OUT.obj")
    print(to_obj(sys.argv[1], sys.argv[2]))
