#!/usr/bin/env python3
"""Builds the real-model collection of the real test protocol (issue 15) from Debian
packages: every model converted to the ShapeNet v2 layout and frame, split **by model**
into train / val / test, with its source, licence and frame recorded.

    bash tools/real-packages.sh DIR            # apt-get download + dpkg -x, no install
    python3 tools/real_collection.py DIR OUT   # DIR/pkgs/<package>/usr/... → OUT

writes OUT/<split>/<synset>/<id>/models/model_normalized.obj (+ .mtl and the textures
it names), OUT/manifest.json (one entry per model: id, category, split, package and
version, licence, source file, frame, vertex and face counts, geometry hash; and the
models left out with why) and OUT/<split>/models.txt (`category/id` per line, the form
`tools/blender_crops.py --models-from` reads). Needs `assimp` (Debian `assimp-utils`);
Python stdlib only. Deterministic: the same packages give the same files.

Sources (each list written out below, by file name; everything else in a package is
scenery, parts, props, helicopters, flat placeholder meshes (crrcsim's cape_cod,
davis, small), a logo (gl-117's `gl-117.3ds`) or trucks (its "pickups") and is left out):

| package | format | categories |
|---|---|---|
| sweethome3d (its jar's own default catalogue) | OBJ | chair, sofa, diningtable, tvmonitor |
| minetest-mod-homedecor | OBJ | chair, sofa, diningtable, bottle, tvmonitor |
| torcs-data | AC3D `.acc` | car |
| crrcsim-data | AC3D `.ac` | aeroplane |
| gl-117-data | 3DS | aeroplane, boat |
| sumo-tools | OBJ | car, train (a tram) |
| trigger-rally-data | OBJ in `data.zip`, body and wheels put together (`meshconv/assemble.py`) | car |
| redeclipse-data | OBJ, textures named by `obj.cfg` (`meshconv/assemble.py`) | chair, diningtable, tvmonitor |
| 0ad-data | PMD actors in `public.zip`, with their props (`meshconv/pmd.py`) | boat, diningtable |

Only the packages listed here are read (any other name is refused); the furniture
package reserved for an independent evaluation (README, "Real test protocol") is not
among them, and the download script does not fetch it.

Frames. Each source has its own up and front axes (as assimp reads the file); every
vertex and normal is turned so that up is +Y and the front faces −Z (ShapeNet), so
that azimuth 0 looks at the object's front as for our generated models. The axes of
each source were found by rendering every converted model at azimuth 20° (and 0°, 90°,
180° where unclear; `viewdex render --mode rgb`) and looking; per-model exceptions are listed in
`OVERRIDES`. "Front" follows Pascal3D+: a car's or aeroplane's nose, the side of a chair
or sofa one sits down from, a screen's display side; tables and bottles have no
canonical front (their symmetry is found by rendering, `viewdex eval`).

Split. Within each split group and category the models are ordered by SHA-1 of
`package/id`; the first round(0.4 n) (at least 1) are test, the next round(0.2 n) (when
n >= 4) val, the rest train. The five first packages (protocol v1, 2026-12-17) form one
group, so their 85 models keep the split every figure before 2026-12-18 was measured on;
every package added since is its own group (split per source and category), so adding a
package never moves a model of another. Models whose normalised vertex set equals an
earlier model's (liveries, the same mesh in two packages; rounded to 1e-4) are dropped as
duplicates, so no exact shape is in two splits (a re-meshed copy would not be caught).
"""

import argparse
import gzip
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
import xml.etree.ElementTree as ET

from meshconv import assemble, pmd

SYNSETS = {
    "aeroplane": "02691156",
    "boat": "04530566",
    "bottle": "02876657",
    "car": "02958343",
    "chair": "03001627",
    "sofa": "04256520",
    "diningtable": "04379243",
    "tvmonitor": "03211117",
    "train": "04468005",
}

SH3D_RES = "com/eteks/sweethome3d/io/resources/"

HOMEDECOR = "usr/share/games/minetest/mods/homedecor/"


def _0ad_name(actor):
    """`structures/celts/rowboat.xml` → `celts_rowboat` (the id's tail)."""
    a = actor[:-4]
    a = a[len("structures/"):] if a.startswith("structures/") else a
    return a.replace("/", "_")


# package → (licence, {"up": axis, "front": axis}, [(category, name, path in package)])
# Axes are those of the file as assimp reads it.
SOURCES = {
    "sweethome3d": {
        "licence": "GPL-2+ (Sweet Home 3D default catalogue, eTeks)",
        "frame": {"up": "+y", "front": "+z"},
        "jar": "usr/share/sweethome3d/sweethome3d.jar",
        "models": [
            ("chair", "chair", SH3D_RES + "chair.obj"),
            ("chair", "chair2", SH3D_RES + "chair2.obj"),
            ("chair", "armchair", SH3D_RES + "armchair.obj"),
            ("chair", "armchair2", SH3D_RES + "armchair2.obj"),
            ("chair", "stool", SH3D_RES + "stool.obj"),
            ("sofa", "sofa", SH3D_RES + "sofa.obj"),
            ("sofa", "sofa2", SH3D_RES + "sofa2.obj"),
            ("sofa", "cornerSofa", SH3D_RES + "cornerSofa.obj"),
            ("diningtable", "table", SH3D_RES + "table.obj"),
            ("diningtable", "roundTable", SH3D_RES + "roundTable.obj"),
            ("diningtable", "squareTable", SH3D_RES + "squareTable.obj"),
            ("diningtable", "coffeeTable", SH3D_RES + "coffeeTable.obj"),
            ("diningtable", "desk", SH3D_RES + "desk.obj"),
            ("tvmonitor", "flatTV", SH3D_RES + "flatTV.obj"),
        ],
    },
    "minetest-mod-homedecor": {
        "licence": "CC-BY-SA-4.0 (models, Vanessa Ezekowitz); plasmascreen: WTFPL (qwrwed)",
        "frame": {"up": "+y", "front": "-z"},
        "models": [
            ("chair", "kitchen_chair", HOMEDECOR + "homedecor_seating/models/homedecor_kitchen_chair.obj"),
            ("chair", "office_chair_basic", HOMEDECOR + "homedecor_seating/models/homedecor_office_chair_basic.obj"),
            ("chair", "office_chair_upscale", HOMEDECOR + "homedecor_seating/models/homedecor_office_chair_upscale.obj"),
            ("chair", "deckchair", HOMEDECOR + "homedecor_seating/models/homedecor_deckchair.obj"),
            ("chair", "lrfurn_armchair", HOMEDECOR + "homedecor_seating/models/lrfurn_armchair.obj"),
            ("chair", "forniture_armchair", HOMEDECOR + "homedecor_seating/models/forniture_armchair.obj"),
            ("sofa", "lrfurn_sofa_long", HOMEDECOR + "homedecor_seating/models/lrfurn_sofa_long.obj"),
            ("sofa", "lrfurn_sofa_short", HOMEDECOR + "homedecor_seating/models/lrfurn_sofa_short.obj"),
            ("diningtable", "table_small_square", HOMEDECOR + "homedecor_tables/models/homedecor_table_small_square.obj"),
            ("diningtable", "table_large_square", HOMEDECOR + "homedecor_tables/models/homedecor_table_large_square.obj"),
            ("diningtable", "table_small_round", HOMEDECOR + "homedecor_tables/models/homedecor_table_small_round.obj"),
            ("diningtable", "desk", HOMEDECOR + "homedecor_office/models/homedecor_desk.obj"),
            ("bottle", "bottle", HOMEDECOR + "homedecor_gastronomy/models/homedecor_bottle.obj"),
            ("bottle", "vessels_bottle", HOMEDECOR + "homedecor_3d_extras/models/homedecor_3d_vessels_bottle.obj"),
            ("bottle", "vessels_bottle_steel", HOMEDECOR + "homedecor_3d_extras/models/homedecor_3d_vessels_bottle_steel.obj"),
            ("tvmonitor", "plasmascreen_tv", HOMEDECOR + "plasmascreen/models/plasmascreen_tv.obj"),
        ],
    },
    "torcs-data": {
        "licence": "GPL-2+ (TORCS cars)",
        "frame": {"up": "+y", "front": "+x"},
        "models": [
            ("car", n, f"usr/share/games/torcs/cars/{n}/{n}.acc")
            for n in [
                "155-DTM", "acura-nsx-sz", "baja-bug", "buggy", "car1-ow1", "car1-stock1",
                "car1-stock2", "car1-trb1", "car1-trb3", "car2-trb1", "car3-trb1", "car4-trb1",
                "car5-trb1", "car6-trb1", "car7-trb1", "car8-trb1", "p406",
            ]
        ],
    },
    "crrcsim-data": {
        "licence": "GPL-2 (CRRCSim models)",
        "frame": {"up": "+y", "front": "+z"},
        "models": [
            ("aeroplane", n, f"usr/share/games/crrcsim/objects/{n}.ac")
            for n in [
                "Angel_S30E", "Crossfire", "Erwin", "PilatusB4", "PilatusB4_26", "Skorpion",
                "allegro", "apogee", "biplane2", "flexifly_xlm", "gap65", "gap65_raven", "k2",
                "mav", "melyan_01", "outrage", "quickie01", "sovereign", "sport", "supra", "wasabi_wr", "wasabi_yr", "zagi", "zagi-xs",
                "zipper",
            ]
        ],
    },
    "gl-117-data": {
        "licence": "GPL-2 (GL-117 models, Thomas A. Drexl)",
        "frame": {"up": "+y", "front": "-x"},
        "models": [("aeroplane", n, f"usr/share/games/gl-117/models/{n}.3ds") for n in [
            "gl-14", "gl-14b", "gl-14c", "gl-14d", "gl-15", "gl-16", "gl-21",
            "gl-21b", "gl-29", "gl-50", "transp1", "transp2", "transp4",
        ]]
        + [("boat", n, f"usr/share/games/gl-117/models/{n}.3ds") for n in ["ship1", "ship2"]],
    },
    "sumo-tools": {
        "licence": "EPL-2.0 or GPL-2+ (SUMO, DLR and contributors)",
        "frame": {"up": "+y", "front": "+z"},
        "models": [("car", n, f"usr/share/sumo/data/3D/{n}.obj") for n in [
            "car-normal-citrus", "car-minibus-citrus", "car-microcargo-citrus"]]
        + [("train", "tram", "usr/share/sumo/data/3D/tram.obj")],
    },
    "trigger-rally-data": {
        "licence": "GPL-2+ (Trigger Rally data.zip, Jasmine Langridge et al.)",
        "frame": {"up": "+z", "front": "+y"},
        "kind": "trigger",
        "archive": "usr/share/games/trigger-rally/data.zip",
        # One class per body: the kitcar and super500 classes are the same bodies in
        # other liveries on other wheels.
        "models": [("car", n, f"vehicles/{n}/{n}.vehicle") for n in [
            "cordo_wrc", "evo_wrc", "fox_wrc"]],
    },
    "redeclipse-data": {
        "licence": "CC0-1.0 (Red Eclipse map models by Nieb)",
        "frame": {"up": "+y", "front": "+x"},
        "kind": "redeclipse",
        "models": [(c, n, f"usr/share/games/redeclipse/data/nieb/{n}/model.obj") for c, n in [
            ("chair", "chair_office"), ("tvmonitor", "computer_monitor"), ("diningtable", "desk")]],
    },
    "0ad-data": {
        "licence": "CC-BY-SA-3.0 (0 A.D. art, Wildfire Games)",
        "frame": {"up": "+y", "front": "-z"},
        "kind": "0ad",
        "archive": "usr/share/games/0ad/mods/public/public.zip",
        # Every ship actor whose hull is not another's (the civilisations share some);
        # the dock wreck and the fire ships' flames left out.
        "models": [("boat", _0ad_name(a), a) for a in [
            "campaigns/structures/hellenes/trireme.xml", "special/old/celt_merchant_ship.xml",
            "special/old/hellenes_trireme.xml", "structures/elven_bireme.xml"]
            + [f"structures/{a}.xml" for a in [
                "athenians/fishing_boat", "athenians/pentekonter", "athenians/trireme",
                "carthaginians/bireme", "carthaginians/merchant_ship", "carthaginians/quinquereme",
                "carthaginians/trireme", "celts/fishing_boat", "celts/merchant_ship",
                "celts/rowboat", "celts/warship", "han/bireme", "han/fishing_ship",
                "han/merchant_ship", "han/towership", "han/trireme", "hellenes/merchant",
                "hellenes/pentekonter", "hellenes/trireme", "iberians/fishing_ship",
                "iberians/merchant", "kushites/bireme", "kushites/fishing_boat",
                "kushites/trireme", "kushites/warship_light", "macedonians/trireme",
                "mauryas/bireme", "mauryas/fishing_ship", "mauryas/merchant_ship",
                "mauryas/trireme", "persians/bireme", "persians/fishship", "persians/merchant",
                "persians/trireme", "ptolemies/bireme", "ptolemies/quinquereme",
                "ptolemies/trireme", "romans/bireme", "romans/merchantman",
                "romans/quinquereme", "romans/trireme", "spartans/trireme", "viking/longship"]]]
        + [("diningtable", n, f"props/special/eyecandy/{n}.xml") for n in [
            "table1_long", "table1_short", "table_rectangle", "table_square"]],
    },
}

# Packages of protocol v1 (2026-12-17): split together, as every earlier figure was.
V1_PACKAGES = ("sweethome3d", "minetest-mod-homedecor", "torcs-data", "crrcsim-data", "gl-117-data")

# (package, name) → frame, where a model differs from its package's (found by
# rendering, as above): homedecor's upholstered seating is modelled Z-up; Red Eclipse's
# office chair faces the other way from its monitor and desk.
_HD = "minetest-mod-homedecor"
OVERRIDES = {
    (_HD, "kitchen_chair"): {"up": "+z", "front": "+x"},
    (_HD, "lrfurn_armchair"): {"up": "+z", "front": "-y"},
    (_HD, "forniture_armchair"): {"up": "+z", "front": "-y"},
    (_HD, "lrfurn_sofa_long"): {"up": "+z", "front": "+y"},
    (_HD, "lrfurn_sofa_short"): {"up": "+z", "front": "+y"},
    ("redeclipse-data", "chair_office"): {"up": "+y", "front": "-x"},
}

TEXTURE_KEYS = ("map_Kd", "map_Ka", "map_Ks", "map_d", "map_bump", "bump", "map_Bump")


def axis(s):
    s = s.strip().lower()
    sign = -1.0 if s.startswith("-") else 1.0
    i = "xyz".index(s.lstrip("+-"))
    v = [0.0, 0.0, 0.0]
    v[i] = sign
    return v


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def frame_matrix(frame):
    """Rows of the rotation taking the source frame to ShapeNet's (+Y up, front −Z):
    R·up = +Y, R·front = −Z, so the rows are (up × −front, up, −front)."""
    up, front = axis(frame["up"]), axis(frame["front"])
    if abs(sum(u * f for u, f in zip(up, front))) > 0.5:
        raise ValueError(f"up {frame['up']} and front {frame['front']} are not perpendicular")
    back = [-f for f in front]
    return [cross(up, back), up, back]


def package_version(pkg_dir):
    """Version of the extracted package, from its changelog's first line."""
    doc = os.path.join(pkg_dir, "usr", "share", "doc")
    for name in sorted(os.listdir(doc)) if os.path.isdir(doc) else []:
        cl = os.path.join(doc, name, "changelog.Debian.gz")
        if os.path.isfile(cl):
            with gzip.open(cl, "rt", errors="replace") as f:
                m = re.match(r"\S+ \(([^)]+)\)", f.readline())
                if m:
                    return m.group(1)
    return None


def native_obj(kind, base, rel, archive, tmp):
    """A model that assimp cannot read as it ships (a game's own assembly or format) →
    the path of an OBJ written under `tmp`, textures beside it (tools/meshconv)."""
    out = os.path.join(tmp, "native.obj")
    if kind == "0ad":
        pmd.actor_to_obj(archive, rel, out)
    elif kind == "trigger":
        assemble.trigger_vehicle_to_obj(archive, rel, out)
    elif kind == "redeclipse":
        assemble.redeclipse_to_obj(os.path.join(base, rel), out)
    else:
        raise ValueError(f"unknown source kind {kind}")
    return out


def convert(src, dst_dir, rot):
    """assimp → OBJ, every v/vn turned by `rot`, textures copied beside it by base name.
    Returns (vertices, faces, geometry hash, textures)."""
    with tempfile.TemporaryDirectory() as tmp:
        obj = os.path.join(tmp, "model_normalized.obj")
        r = subprocess.run(["assimp", "export", src, obj], capture_output=True, text=True)
        if r.returncode != 0 or not os.path.isfile(obj):
            raise RuntimeError(f"assimp export failed: {(r.stderr or r.stdout).strip()[-200:]}")
        verts = []
        lines = []
        n_faces = 0
        with open(obj, encoding="latin-1") as f:
            for line in f:
                if line.startswith("v ") or line.startswith("vn "):
                    p = line.split()
                    x = [float(t) for t in p[1:4]]
                    y = [sum(rot[i][j] * x[j] for j in range(3)) for i in range(3)]
                    if p[0] == "v":
                        if not all(math.isfinite(c) for c in y):
                            raise RuntimeError("non-finite vertex")
                        verts.append(y)
                    line = f"{p[0]} {y[0]:.6g} {y[1]:.6g} {y[2]:.6g}\n"
                elif line.startswith("f "):
                    n_faces += 1
                lines.append(line)
        if not verts or n_faces == 0:
            raise RuntimeError("no geometry")
        textures = []
        mtl_lines = []
        mtl = os.path.join(tmp, "model_normalized.mtl")
        if os.path.isfile(mtl):
            with open(mtl, encoding="latin-1") as f:
                for line in f:
                    p = line.split()
                    if p and p[0] in TEXTURE_KEYS and len(p) >= 2:
                        name = p[-1].replace("\\", "/")
                        path = os.path.join(os.path.dirname(src), name)
                        base = os.path.basename(name)
                        if os.path.isfile(path):
                            textures.append((path, base))
                            line = " ".join(p[:-1] + [base]) + "\n"
                        else:
                            continue  # a missing texture: drop the reference
                    mtl_lines.append(line)
        os.makedirs(dst_dir, exist_ok=True)
        with open(os.path.join(dst_dir, "model_normalized.obj"), "w", encoding="utf-8") as g:
            g.writelines(lines)
        if mtl_lines:
            with open(os.path.join(dst_dir, "model_normalized.mtl"), "w", encoding="utf-8") as g:
                g.writelines(mtl_lines)
        for path, base in sorted(set(textures)):
            shutil.copyfile(path, os.path.join(dst_dir, base))
    return len(verts), n_faces, geometry_hash(verts), sorted({b for _, b in textures})


def geometry_hash(verts):
    """SHA-1 of the sorted vertex set after normalisation (centred box, longest side 1),
    rounded to 1e-4: equal for the same mesh in another livery, file or scale."""
    lo = [min(v[i] for v in verts) for i in range(3)]
    hi = [max(v[i] for v in verts) for i in range(3)]
    c = [(a + b) / 2 for a, b in zip(lo, hi)]
    s = max(b - a for a, b in zip(lo, hi)) or 1.0
    pts = sorted({tuple(round((v[i] - c[i]) / s, 4) for i in range(3)) for v in verts})
    return hashlib.sha1(repr(pts).encode()).hexdigest()


def split_of(rank, n):
    n_test = max(1, round(0.4 * n))
    n_val = round(0.2 * n) if n >= 4 else 0
    if rank < n_test:
        return "test"
    if rank < n_test + n_val:
        return "val"
    return "train"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", help="folder holding pkgs/<package>/ (tools/real-packages.sh)")
    ap.add_argument("out")
    ap.add_argument("--packages", default=None, help="comma-separated subset")
    ap.add_argument("--protocol", choices=("1", "2"), default="2",
                    help="1: protocol v1's five packages; 2 (default): every package")
    a = ap.parse_args()
    if a.packages is None:
        a.packages = ",".join(V1_PACKAGES if a.protocol == "1" else SOURCES)
    unknown = [p for p in a.packages.split(",") if p not in SOURCES]
    if unknown:
        sys.exit(f"unknown package(s) {', '.join(unknown)}; known: {', '.join(SOURCES)}")
    if shutil.which("assimp") is None:
        sys.exit("assimp not found (Debian: apt-get install assimp-utils)")
    os.makedirs(a.out, exist_ok=True)
    # The manifest is written last: a run that stops part-way leaves none, so a
    # script that skips a finished collection (tools/real-test-set.sh) redoes it.
    manifest = os.path.join(a.out, "manifest.json")
    if os.path.exists(manifest):
        os.remove(manifest)
    entries, left_out, seen = [], [], {}
    with tempfile.TemporaryDirectory() as jar_tmp:
        for pkg in a.packages.split(","):
            spec = SOURCES[pkg]
            root = os.path.join(a.dir, "pkgs", pkg)
            if not os.path.isdir(root):
                print(f"{pkg}: not found under {a.dir}/pkgs (run tools/real-packages.sh)", file=sys.stderr)
                left_out.append({"package": pkg, "why": "package not extracted"})
                continue
            version = package_version(root)
            base = root
            if "jar" in spec:
                base = os.path.join(jar_tmp, pkg)
                with zipfile.ZipFile(os.path.join(root, spec["jar"])) as z:
                    z.extractall(base, [n for n in z.namelist() if n.startswith(SH3D_RES)])
            kind = spec.get("kind")
            archive = None
            if "archive" in spec:
                archive = zipfile.ZipFile(os.path.join(root, spec["archive"]))
                names = set(archive.namelist())
            for cat, name, rel in spec["models"]:
                frame = OVERRIDES.get((pkg, name), spec["frame"])
                src = os.path.join(base, rel)
                mid = f"{pkg.split('-')[0]}-{name}"
                entry = {"id": mid, "category": cat, "package": pkg, "version": version,
                         "licence": spec["licence"], "source": rel, "frame": frame,
                         "split_group": "v1" if pkg in V1_PACKAGES else pkg}
                if archive is not None:
                    entry["source"] = f"{spec['archive']}:{rel}"
                    rel_path = {"0ad": "art/actors/" + rel}.get(kind, rel)
                    present = rel_path in names
                else:
                    present = os.path.isfile(src)
                if not present:
                    left_out.append({**entry, "why": "file not in package"})
                    continue
                stage = os.path.join(a.out, ".staging", mid)
                shutil.rmtree(stage, ignore_errors=True)
                try:
                    with tempfile.TemporaryDirectory() as native_tmp:
                        if kind:
                            src = native_obj(kind, base, rel, archive, native_tmp)
                        nv, nf, geo, tex = convert(src, stage, frame_matrix(frame))
                except (RuntimeError, ValueError, OSError, KeyError, zipfile.BadZipFile,
                        ET.ParseError) as e:
                    left_out.append({**entry, "why": str(e)})
                    print(f"skipped {mid}: {e}", file=sys.stderr)
                    continue
                if geo in seen:
                    left_out.append({**entry, "why": f"same geometry as {seen[geo]}"})
                    shutil.rmtree(stage)
                    continue
                seen[geo] = mid
                entries.append({**entry, "vertices": nv, "faces": nf, "geometry_sha1": geo,
                                "textures": tex})
            if archive is not None:
                archive.close()
    by_cat = {}
    for e in entries:
        by_cat.setdefault(e["category"], []).append(e)
    by_group = {}
    for e in entries:
        by_group.setdefault((e["split_group"], e["category"]), []).append(e)
    for es in by_group.values():
        es.sort(key=lambda e: hashlib.sha1(f"{e['package']}/{e['id']}".encode()).hexdigest())
        for rank, e in enumerate(es):
            e["split"] = split_of(rank, len(es))
    for split in ("train", "val", "test"):
        shutil.rmtree(os.path.join(a.out, split), ignore_errors=True)
    lists = {"train": [], "val": [], "test": []}
    for e in sorted(entries, key=lambda e: (e["category"], e["id"])):
        dst = os.path.join(a.out, e["split"], SYNSETS[e["category"]], e["id"], "models")
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        shutil.move(os.path.join(a.out, ".staging", e["id"]), dst)
        lists[e["split"]].append(f"{e['category']}/{e['id']}")
    shutil.rmtree(os.path.join(a.out, ".staging"), ignore_errors=True)
    for split, ids in lists.items():
        os.makedirs(os.path.join(a.out, split), exist_ok=True)
        with open(os.path.join(a.out, split, "models.txt"), "w") as f:
            f.write("".join(i + "\n" for i in ids))
    counts = {c: {s: sum(1 for e in es if e["split"] == s) for s in ("train", "val", "test")}
              for c, es in sorted(by_cat.items())}
    if not entries:
        sys.exit(f"no model converted ({len(left_out)} left out); nothing written to {a.out}")
    with open(manifest + ".tmp", "w") as f:
        json.dump({"counts": counts, "models": sorted(entries, key=lambda e: e["id"]),
                   "left_out": left_out}, f, indent=1)
    os.replace(manifest + ".tmp", manifest)
    for c, n in counts.items():
        print(f"{c:10} train {n['train']:3}  val {n['val']:3}  test {n['test']:3}")
    print(f"{len(entries)} models, {len(left_out)} left out → {a.out}/manifest.json")


if __name__ == "__main__":
    main()
