"""OBJ models that their game assembles or paints at load time, written out whole:

- **Trigger Rally** vehicles (`data.zip`: `vehicles/NAME/NAME.vehicle`, XML): the body OBJ
  scaled and placed by its `<part pos= scale=>`, and the wheel OBJ (`wheelmodel`,
  at `wheelscale` × the wheel's `radius`) at each `<wheel pos=>`, left wheels mirrored. Vehicle frame: +Z up, +Y ahead.
- **Red Eclipse** map models (`obj.cfg` beside `model.obj`): `objskin GROUP DIFFUSE …`
  names each OBJ group's texture (`*` = every group); the OBJ's own `.mtl` is absent, so
  an MTL is written from those lines.

Python stdlib only.
"""

import os
import re
import xml.etree.ElementTree as ET


def _floats(s, n, what):
    try:
        v = [float(t) for t in s.replace(",", " ").split()]
    except ValueError:
        raise ValueError(f"{what}: not numbers: {s!r}") from None
    if len(v) != n:
        raise ValueError(f"{what}: {len(v)} numbers, expected {n}")
    return v


def _obj_geometry(text):
    """(v, vt, faces as [(material, [(vi, ti)])]) of an OBJ text, indices 0-based."""
    v, vt, faces, mat = [], [], [], None
    for line in text.splitlines():
        p = line.split()
        if not p:
            continue
        if p[0] == "v":
            v.append([float(t) for t in p[1:4]])
        elif p[0] == "vt":
            vt.append([float(t) for t in p[1:3]])
        elif p[0] == "usemtl" and len(p) > 1:
            mat = p[1]
        elif p[0] == "f":
            corners = []
            for c in p[1:]:
                idx = c.split("/")
                vi = int(idx[0])
                vi = vi - 1 if vi > 0 else len(v) + vi
                ti = None
                if len(idx) > 1 and idx[1]:
                    ti = int(idx[1])
                    ti = ti - 1 if ti > 0 else len(vt) + ti
                corners.append((vi, ti))
            faces.append((mat, corners))
    return v, vt, faces


def trigger_vehicle_to_obj(zf, vehicle_path, out_obj):
    """Trigger Rally vehicle in `zf` (a zipfile.ZipFile of data.zip) → OBJ + MTL and the
    textures its MTLs name, beside `out_obj`. Returns {"vertices", "faces", "textures"}."""
    folder = os.path.dirname(vehicle_path)
    root = ET.fromstring(zf.read(vehicle_path))
    gen = root.find("genparams")
    part = root.find("part")
    if gen is None or part is None or not part.get("model"):
        raise ValueError(f"{vehicle_path}: no genparams or body part")
    names = set(zf.namelist())
    out_dir = os.path.dirname(out_obj) or "."
    stem = os.path.splitext(os.path.basename(out_obj))[0]
    lines, mtl, textures = [f"mtllib {stem}.mtl\n"], [], []
    nv = nt = nf = 0

    def add(model, scale, offset, mirror_x=False):
        nonlocal nv, nt, nf
        path = f"{folder}/{model}"
        if path not in names:
            raise ValueError(f"{vehicle_path}: {model} not in the archive")
        text = zf.read(path).decode("latin-1")
        m = re.search(r"^mtllib\s+(\S+)", text, re.M)
        if m and f"{folder}/{m.group(1)}" in names:
            for ml in zf.read(f"{folder}/{m.group(1)}").decode("latin-1").splitlines(True):
                p = ml.split()
                if p and p[0] == "map_Kd" and len(p) > 1:
                    tex = f"{folder}/{p[-1]}"
                    if tex not in names:
                        continue
                    if p[-1] not in textures:
                        with open(os.path.join(out_dir, p[-1]), "wb") as f:
                            f.write(zf.read(tex))
                        textures.append(p[-1])
                if p and p[0] == "newmtl":
                    ml = f"newmtl {os.path.splitext(model)[0]}_{p[1]}\n"
                mtl.append(ml)
        v, vt, faces = _obj_geometry(text)
        sx = -1.0 if mirror_x else 1.0
        for x, y, z in v:
            lines.append(f"v {sx * x * scale + offset[0]:.6g} {y * scale + offset[1]:.6g} "
                         f"{z * scale + offset[2]:.6g}\n")
        for u, w in vt:
            lines.append(f"vt {u:.6g} {w:.6g}\n")
        for mat, corners in faces:
            if mat:
                lines.append(f"usemtl {os.path.splitext(model)[0]}_{mat}\n")
            if mirror_x:
                corners = corners[::-1]  # a mirror flips the winding back
            cs = [f"{vi + 1 + nv}" + (f"/{ti + 1 + nt}" if ti is not None else "") for vi, ti in corners]
            lines.append("f " + " ".join(cs) + "\n")
        nv += len(v)
        nt += len(vt)
        nf += len(faces)

    body_pos = _floats(part.get("pos", "0 0 0"), 3, f"{vehicle_path} part pos")
    add(part.get("model"), float(part.get("scale", "1")), body_pos)
    wheel = gen.get("wheelmodel")
    if wheel:
        wscale = float(gen.get("wheelscale", "1"))
        for w in part.findall("wheel"):
            pos = _floats(w.get("pos", "0 0 0"), 3, f"{vehicle_path} wheel pos")
            # The game draws a wheel at wheelscale × its radius (the model is ~1 unit).
            add(wheel, wscale * float(w.get("radius", "1")), pos, mirror_x=pos[0] < 0)
    with open(out_obj, "w") as f:
        f.writelines(lines)
    with open(os.path.join(out_dir, stem + ".mtl"), "w") as f:
        f.writelines(mtl)
    return {"vertices": nv, "faces": nf, "textures": textures}


def redeclipse_to_obj(model_obj, out_obj):
    """Red Eclipse `model.obj` + its `obj.cfg` skins → OBJ + MTL beside `out_obj`, the
    diffuse textures copied. Returns {"vertices", "faces", "textures"}."""
    src_dir = os.path.dirname(model_obj)
    skins = {}
    cfg = os.path.join(src_dir, "obj.cfg")
    if os.path.isfile(cfg):
        for line in open(cfg, encoding="latin-1"):
            p = line.split()
            if len(p) >= 3 and p[0] == "objskin":
                skins[p[1]] = p[2]
    out_dir = os.path.dirname(out_obj) or "."
    stem = os.path.splitext(os.path.basename(out_obj))[0]
    lines, nv, nf, group = [f"mtllib {stem}.mtl\n"], 0, 0, None
    used = []
    for line in open(model_obj, encoding="latin-1"):
        p = line.split()
        if not p or p[0] in ("mtllib", "usemtl"):
            continue
        if p[0] == "g" and len(p) > 1:
            group = p[1]
            skin = skins.get(group, skins.get("*"))
            mat = f"skin_{group}" if skin else "plain"
            if (mat, skin) not in used:
                used.append((mat, skin))
            lines.append(line)
            lines.append(f"usemtl {mat}\n")
            continue
        nv += p[0] == "v"
        nf += p[0] == "f"
        lines.append(line)
    if group is None and "*" in skins:
        lines.insert(1, "usemtl skin_all\n")
        used.append(("skin_all", skins["*"]))
    mtl, textures = [], []
    for mat, skin in used:
        mtl.append(f"newmtl {mat}\nKd 0.8 0.8 0.8\n")
        if skin and os.path.isfile(os.path.join(src_dir, skin)):
            base = os.path.basename(skin)
            mtl.append(f"map_Kd {base}\n")
            if base not in textures:
                with open(os.path.join(src_dir, skin), "rb") as f, \
                        open(os.path.join(out_dir, base), "wb") as g:
                    g.write(f.read())
                textures.append(base)
    with open(out_obj, "w") as f:
        f.writelines(lines)
    with open(os.path.join(out_dir, stem + ".mtl"), "w") as f:
        f.writelines(mtl)
    return {"vertices": nv, "faces": nf, "textures": textures}
