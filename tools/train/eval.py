"""Viewpoint evaluation of an exported pose model (the paper's Table 2 layout).

For every held-out sample: onnxruntime → 8 corners + dims of the GT category's
head and of the agnostic head → PnP (EPnP, then iterative refinement) with the
crop's K → R; error = geodesic angle to the GT R. Reports MedErr (degrees) and
Acc_π/6 per category and their mean over the categories present.

Usage: python -m tools.train.eval --model OUT/pose.onnx --data DIR [--split test] [--json F]
"""

import argparse
import json
import os

import numpy as np

from . import AGNOSTIC, CATEGORIES
from .card import encode_rgb
from .data import load_samples
from .geometry import box_corners, geodesic_deg


def pose_from_corners(corners_px, dims, K):
    """R, t from 8 corner projections [8, 2] (crop pixels) and box dims, by PnP."""
    import cv2

    obj = box_corners(np.clip(np.asarray(dims, float), 1e-3, None)).astype(np.float64)
    img = np.asarray(corners_px, np.float64).reshape(8, 1, 2)
    K = np.asarray(K, np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_EPNP)
    if not ok:
        return None, None
    ok2, rvec2, tvec2 = cv2.solvePnP(
        obj, img, K, None, rvec, tvec, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE
    )
    if ok2:
        rvec, tvec = rvec2, tvec2
    R, _ = cv2.Rodrigues(rvec)
    return R, tvec.reshape(3)


def run_pose_model(model_path, rgb, batch=64):
    from .export import run_onnx

    outs = []
    for i in range(0, len(rgb), batch):
        outs.append(run_onnx(model_path, encode_rgb(rgb[i : i + batch]))["pose"])
    return np.concatenate(outs)


def summarize(errors, cats):
    """{"specific"|"agnostic": {category: {MedErr, Acc_pi_6, n}, "mean": …}}."""
    res = {}
    for head, err in errors.items():
        row = {}
        for k, name in enumerate(CATEGORIES):
            e = err[cats == k]
            if len(e):
                row[name] = {
                    "MedErr": float(np.median(e)),
                    "Acc_pi_6": float(np.mean(e < 30.0)),
                    "n": len(e),
                }
        if row:
            row["mean"] = {
                "MedErr": float(np.mean([v["MedErr"] for v in row.values()])),
                "Acc_pi_6": float(np.mean([v["Acc_pi_6"] for v in row.values()])),
                "n": int(sum(v["n"] for v in row.values())),
            }
        res[head] = row
    return res


def markdown(res):
    cols = CATEGORIES + ["mean"]
    short = [c[:5] for c in CATEGORIES] + ["mean"]
    lines = []
    for metric, fmt in (("MedErr", "{:.1f}"), ("Acc_pi_6", "{:.2f}")):
        lines.append(f"| {metric} | " + " | ".join(short) + " |")
        lines.append("|---" * (len(cols) + 1) + "|")
        for head in ("specific", "agnostic"):
            row = res.get(head, {})
            cells = [fmt.format(row[c][metric]) if c in row else "–" for c in cols]
            lines.append(
                f"| {'category-specific' if head == 'specific' else 'agnostic'} | "
                + " | ".join(cells)
                + " |"
            )
        lines.append("")
    return "\n".join(lines)


def evaluate(model_path, data, split="test"):
    s = load_samples(data, split=split)
    pred = run_pose_model(model_path, s.rgb)
    known = s.cat >= 0
    idx = np.flatnonzero(known)
    errors = {"specific": np.empty(len(idx)), "agnostic": np.empty(len(idx))}
    failed = 0
    for n, i in enumerate(idx):
        r = s.records[i]
        R_gt = np.asarray(r["R"], float)
        for head, k in (("specific", s.cat[i]), ("agnostic", AGNOSTIC)):
            out = pred[i, k]
            R, _ = pose_from_corners(out[:16].reshape(8, 2) * s.size, out[16:], r["K"])
            if R is None:
                failed += 1
                errors[head][n] = 180.0
            else:
                errors[head][n] = geodesic_deg(R_gt, R)
    res = summarize(errors, s.cat[idx])
    res["samples"] = len(idx)
    res["skipped_unknown_category"] = int((~known).sum())
    res["pnp_failures"] = failed
    res["model"] = os.path.abspath(model_path)
    res["data"] = os.path.abspath(data)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m tools.train.eval", description="MedErr / Acc_pi/6 of an exported pose model"
    )
    ap.add_argument("--model", required=True, help="pose.onnx")
    ap.add_argument("--data", required=True, help="annotations folder or .jsonl")
    ap.add_argument(
        "--split",
        default="test",
        help="records of this split (records without a split always count)",
    )
    ap.add_argument("--json", help="write the results here")
    a = ap.parse_args(argv)
    res = evaluate(a.model, a.data, a.split)
    print(markdown(res))
    print(
        f"{res['samples']} samples, {res['pnp_failures']} PnP failures, "
        f"{res['skipped_unknown_category']} of unknown category skipped"
    )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()
