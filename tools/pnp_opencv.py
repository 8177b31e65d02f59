#!/usr/bin/env python3
"""Solve PnP cases with OpenCV, for comparison with viewdex's EPnP + LM.

Usage: pnp_opencv.py CASES.json OUT.json
CASES.json: {"cases": [{"world": [[x,y,z]…], "image": [[u,v]…],
             "k": [fx, fy, cx, cy]}, …]}
OUT.json:   {"opencv_version": "…", "results": [{"R": 3×3, "t": [3]}, …]}
Method: SOLVEPNP_EPNP for the start, then SOLVEPNP_ITERATIVE (LM) from it,
the same two stages viewdex runs.
"""
import json
import sys

import cv2
import numpy as np


def main() -> int:
    cases = json.load(open(sys.argv[1]))["cases"]
    out = []
    for c in cases:
        world = np.asarray(c["world"], dtype=np.float64)
        image = np.asarray(c["image"], dtype=np.float64)
        fx, fy, cx, cy = c["k"]
        k = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
        ok, rvec, tvec = cv2.solvePnP(world, image, k, None, flags=cv2.SOLVEPNP_EPNP)
        ok2, rvec, tvec = cv2.solvePnP(
            world, image, k, None, rvec, tvec, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE
        )
        r, _ = cv2.Rodrigues(rvec)
        out.append({"ok": bool(ok and ok2), "R": r.tolist(), "t": tvec.ravel().tolist()})
    json.dump({"opencv_version": cv2.__version__, "results": out}, open(sys.argv[2], "w"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
