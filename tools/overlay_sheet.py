#!/usr/bin/env python3
"""Contact sheet of query crops with `viewdex query --overlay` drawings: one crop per
model (the first of each, in annotation order), each captioned with its model, the
top-1 model after silhouette verification and whether it is right.

    python3 tools/overlay_sheet.py ANNOTATIONS.jsonl INDEX OUT.png [--per-row 6] [--max 18]
        [--verify 0] [--viewdex target/release/viewdex] [-- extra query flags]

Needs numpy and OpenCV (tools/requirements-test.txt). The overlays are drawn by
viewdex itself (at least 256 px: the retrieved model in blue under the predicted pose,
the predicted box with its front face red, the predicted silhouette's outline).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np


def main():
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("annotations")
    ap.add_argument("index")
    ap.add_argument("out")
    ap.add_argument("--per-row", type=int, default=6)
    ap.add_argument("--max", type=int, default=18)
    ap.add_argument("--verify", type=int, default=0, help="--verify N (0: every model of the category)")
    ap.add_argument("--viewdex", default="target/release/viewdex")
    a = ap.parse_args(argv)
    base = os.path.dirname(os.path.abspath(a.annotations))
    recs, seen = [], set()
    with open(a.annotations) as f:
        for line in f:
            r = json.loads(line)
            if r["model_id"] not in seen:
                seen.add(r["model_id"])
                recs.append(r)
    recs = recs[: a.max]
    tiles = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, r in enumerate(recs):
            K = r["K"]
            out = os.path.join(tmp, f"{i}.png")
            n_verify = a.verify or 1000
            cmd = [a.viewdex, "query", os.path.join(base, r["image"]), "-i", a.index, "--framed",
                   "--focal", str(K[0][0]), "--principal", f"{K[0][2]},{K[1][2]}",
                   "--category", r["category"], "--verify", str(n_verify), "--overlay", out,
                   "--json", *extra]
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode != 0:
                sys.exit(f"{' '.join(cmd)}: exit {p.returncode}: {p.stderr.strip()[-300:]}")
            res = json.loads(p.stdout)
            res = res[0] if isinstance(res, list) else res
            top_id = res["results"][0]["model_id"] if res["results"] else "?"
            img = cv2.imread(out)
            img = cv2.resize(img, (256, 256), interpolation=cv2.INTER_AREA)
            ok = top_id == r["model_id"]
            cap = np.full((30, 256, 3), 255, np.uint8)
            cv2.putText(cap, r["model_id"][-30:], (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1)
            cv2.putText(cap, ("top-1 right" if ok else f"top-1 {top_id[-22:]}"), (3, 26),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 120, 0) if ok else (0, 0, 200), 1)
            tiles.append(np.concatenate([img, cap], 0))
    while len(tiles) % a.per_row:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.concatenate(tiles[i : i + a.per_row], 1) for i in range(0, len(tiles), a.per_row)]
    sheet = np.concatenate(rows, 0)
    cv2.imwrite(a.out, sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {a.out}: {len(recs)} crops")


if __name__ == "__main__":
    main()
