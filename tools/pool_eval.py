#!/usr/bin/env python3
"""Pools `viewdex eval --per-query` files of one network into one set of figures.

    python3 tools/pool_eval.py [--models-from EVAL.json] ROWS.jsonl [ROWS.jsonl …]

Prints, over all the rows together: pose MedErr / Acc_pi/6 (symmetry-aware, the
category given) per category and their unweighted mean over categories, and Top-1
*Off* / *GT* (each crop's top model against its own) averaged over the categories
with >= 2 models in the index. The index's model counts come from the eval JSON
report given with --models-from (default: ROWS.json beside the first ROWS.jsonl).
Used to judge training recipes on two val sets of the same models at once
(tools/blender-mix-ab.sh), where one eval report per set would give two medians.
A crop without a pose counts as 180°.
"""

import collections
import json
import os
import statistics
import sys


def pooled(rows, models):
    by = collections.defaultdict(list)
    for r in rows:
        by[r["category"]].append(r)
    cats = sorted(by)
    err = {c: [180.0 if r.get("err_sym_deg") is None else r["err_sym_deg"] for r in by[c]] for c in cats}
    med = {c: statistics.median(err[c]) for c in cats}
    acc = {c: sum(e < 30.0 for e in err[c]) / len(err[c]) for c in cats}
    multi = [c for c in cats if models.get(c, 0) >= 2]
    top1 = {}
    for s in ("Off", "GT"):
        v = [sum(r["top1"].get(s) == r["model_id"] for r in by[c]) / len(by[c]) for c in multi]
        top1[s] = sum(v) / len(v) if v else float("nan")
    return {
        "crops": len(rows),
        "pose_mean": (sum(med.values()) / len(cats), sum(acc.values()) / len(cats)),
        "per_category": {c: (med[c], acc[c], len(by[c])) for c in cats},
        "top1": top1,
        "top1_categories": multi,
    }


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    report = None
    if argv[:1] == ["--models-from"]:
        if len(argv) < 2:
            sys.exit(__doc__)
        report, argv = argv[1], argv[2:]
    if not argv:
        sys.exit(__doc__)
    report = report or os.path.splitext(argv[0])[0] + ".json"
    try:
        with open(report) as f:
            models = json.load(f)["models_per_category"]
    except (OSError, ValueError, KeyError) as e:
        sys.exit(f"pool_eval: {report}: not an eval JSON report ({e!r})")
    rows = []
    for p in argv:
        try:
            with open(p) as f:
                for n, line in enumerate(f, 1):
                    if line.strip():
                        r = json.loads(line)
                        if not all(k in r for k in ("category", "model_id", "top1")):
                            sys.exit(f"pool_eval: {p}:{n}: not an `eval --per-query` row")
                        rows.append(r)
        except (OSError, ValueError) as e:
            sys.exit(f"pool_eval: {p}: {e}")
    if not rows:
        sys.exit("pool_eval: no rows")
    p = pooled(rows, models)
    m, a = p["pose_mean"]
    print(f"{p['crops']} crops: pose {m:.1f}° / {a:.2f} (mean over {len(p['per_category'])} categories); "
          f"Off {p['top1']['Off']:.3f}, GT {p['top1']['GT']:.3f} (mean over {len(p['top1_categories'])} "
          "categories with >= 2 models)")
    print("  " + ", ".join(f"{c} {v[0]:.1f}° / {v[1]:.2f} ({v[2]})" for c, v in p["per_category"].items()))


if __name__ == "__main__":
    main()
