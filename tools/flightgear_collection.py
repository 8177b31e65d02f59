#!/usr/bin/env python3
"""Builds real-model collections in the ShapeNet v2 layout from the Debian
FlightGear packages (`flightgear-data-ai`: ~114 AI aircraft; `flightgear-data-models`:
trains and a bus in Models/Transport), all AC3D. The ships of Models/Maritime are left
out: they are scenery models whose long axis and bow point different ways from file to
file (checked by rendering), so their azimuth labels would be wrong.

    apt-get download flightgear-data-ai flightgear-data-models
    for f in flightgear-data-*.deb; do dpkg -x "$f" fg; done
    python3 tools/flightgear_collection.py fg/usr/share/games/flightgear OUT [--test-every 4]

writes OUT/train/<synset>/<id>/models/model_normalized.obj (+ .mtl) and OUT/test/…
(every `--test-every`-th model of each category, in sorted order, is held out),
plus OUT/manifest.json (source file, category, split of every model, and the models
that assimp could not convert). Needs `assimp` (Debian `assimp-utils`); Python stdlib only.

Frames: FlightGear models have the nose along +X with Y up once assimp has read the
AC3D file; ShapeNet's frame (what viewdex reads these files as) is Y up with the front
towards −Z, a quarter turn away. Every vertex and normal is turned a quarter turn about +Y so
that azimuth 0 looks at the nose, as for the generated aeroplanes (checked by rendering
both at azimuths 0 and 90). Texture references are dropped: FlightGear textures are
mostly SGI `.rgb`, which viewdex does not read, and gen-queries paints its own colours.
"""

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile

SYNSETS = {"aeroplane": "02691156", "bus": "02924116", "train": "04468005"}


def sources(root):
    """(category, name, path) of every model to convert, sorted."""
    out = []
    air = os.path.join(root, "AI", "Aircraft")
    for name in sorted(os.listdir(air)) if os.path.isdir(air) else []:
        models = os.path.join(air, name, "Models")
        if not os.path.isdir(models):
            continue
        acs = [os.path.join(models, f) for f in os.listdir(models) if f.endswith(".ac")]
        if acs:
            # Several files are liveries or levels of detail: keep the largest.
            out.append(("aeroplane", name, max(acs, key=os.path.getsize)))
    transport = os.path.join(root, "Models", "Transport")
    for f in sorted(os.listdir(transport)) if os.path.isdir(transport) else []:
        if f.endswith(".ac"):
            cat = "bus" if "bus" in f.lower() else "train"
            out.append((cat, f[:-3], os.path.join(transport, f)))
    return sorted(out)


def turn(line):
    """Quarter turn about +Y of a `v`/`vn` line: (x, y, z) → (−z, y, x)."""
    parts = line.split()
    x, y, z = (float(v) for v in parts[1:4])
    return f"{parts[0]} {-z:.6g} {y:.6g} {x:.6g}\n"


def convert(src, dst_dir):
    os.makedirs(dst_dir, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        obj = os.path.join(tmp, "model_normalized.obj")
        r = subprocess.run(["assimp", "export", src, obj], capture_output=True, text=True)
        if r.returncode != 0 or not os.path.isfile(obj):
            raise RuntimeError(f"{src}: assimp export failed: {(r.stderr or r.stdout).strip()[-300:]}")
        with open(obj, encoding="latin-1") as f, open(
            os.path.join(dst_dir, "model_normalized.obj"), "w", encoding="utf-8"
        ) as g:
            for line in f:
                if line.startswith("v ") or line.startswith("vn "):
                    line = turn(line)
                g.write(line)
        mtl = os.path.join(tmp, "model_normalized.mtl")
        if os.path.isfile(mtl):
            with open(mtl, encoding="latin-1") as f, open(
                os.path.join(dst_dir, "model_normalized.mtl"), "w", encoding="utf-8"
            ) as g:
                for line in f:
                    if not line.lstrip().lower().startswith(("map_", "bump", "disp", "refl")):
                        g.write(line)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("root", help="…/usr/share/games/flightgear of the unpacked packages")
    p.add_argument("out")
    p.add_argument("--test-every", type=int, default=4, help="hold out every N-th model")
    a = p.parse_args(argv)
    if a.test_every < 1:
        sys.exit(f"--test-every {a.test_every}: must be at least 1")
    todo = sources(a.root)
    if not todo:
        sys.exit(f"{a.root}: no AI/Aircraft/*/Models/*.ac or Models/Transport/*.ac files found")
    manifest, failed, count = [], [], {}
    for cat, name, src in todo:
        k = count.get(cat, 0)
        count[cat] = k + 1
        split = "test" if k % a.test_every == a.test_every - 1 else "train"
        mid = hashlib.sha1(f"{cat}/{name}".encode()).hexdigest()[:16]
        dst = os.path.join(a.out, split, SYNSETS[cat], mid, "models")
        try:
            convert(src, dst)
        except Exception as e:  # noqa: BLE001 - reported, never fatal
            failed.append({"source": src, "error": str(e)})
            print(f"skipped {src}: {e}", file=sys.stderr)
            continue
        manifest.append(
            {"id": mid, "name": name, "category": cat, "split": split, "source": src}
        )
    with open(os.path.join(a.out, "manifest.json"), "w") as f:
        json.dump({"models": manifest, "failed": failed}, f, indent=1)
    by = {}
    for m in manifest:
        by.setdefault((m["category"], m["split"]), 0)
        by[(m["category"], m["split"])] += 1
    for (c, s), n in sorted(by.items()):
        print(f"{c:10} {s:5} {n:4}")
    print(f"{len(manifest)} models written to {a.out}, {len(failed)} failed")


if __name__ == "__main__":
    main()
