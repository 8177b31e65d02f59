#!/usr/bin/env python3
"""Merges gen-queries folders into one annotations.jsonl (paths made absolute),
so that one training run reads crops of several collections.

    python3 tools/merge_queries.py OUT SRC1 [SRC2 …]
    python3 tools/merge_queries.py --take OUT DIR:START:COUNT[:CAP] …
    python3 tools/merge_queries.py [--take] --split train OUT SRC …

With --take each source is a slice: from record START (0-based) on, the first COUNT
records whose model has fewer than CAP records taken from that source so far (no
CAP: no limit). A recipe can thus take half of one folder and cap what a category
with one model contributes, without copying crops. Fewer than COUNT left is an error.

--split NAME sets every record's "split" to NAME. Training reads only records of
split "train" (and validates on "val"), so crops made as a val set (`--split val`)
that one recipe trains on must be relabelled, or they are silently left out.
"""

import collections
import json
import os
import sys


def parse_take(spec):
    """DIR:START:COUNT[:CAP] -> (DIR, START, COUNT, CAP or None). A folder name may hold ':';
    where both readings parse, the one naming an existing folder wins (then the one with CAP)."""
    readings = []
    for n in (3, 2):
        parts = spec.rsplit(":", n)
        if len(parts) != n + 1:
            continue
        try:
            nums = [int(x) for x in parts[1:]]
        except ValueError:
            continue
        start, count = nums[0], nums[1]
        cap = nums[2] if n == 3 else None
        if start < 0 or count < 1 or (cap is not None and cap < 1):
            raise ValueError(f"{spec}: START must be >= 0, COUNT and CAP >= 1")
        readings.append((parts[0], start, count, cap))
    if not readings:
        raise ValueError(f"{spec}: expected DIR:START:COUNT[:CAP] with integer START, COUNT, CAP")
    existing = [r for r in readings if os.path.isdir(r[0])]
    return (existing or readings)[0]


def _copy(src, g, split):
    """Writes SRC's chosen records to g; returns how many. START and COUNT count records
    (blank lines are not records)."""
    s, start, count, cap = src
    base = os.path.abspath(s)
    path = os.path.join(s, "annotations.jsonl")
    per_model = collections.Counter()
    k = 0
    index = -1
    try:
        f = open(path)
    except OSError as e:
        sys.exit(f"{path}: {e}")
    with f:
        for lineno, line in enumerate(f, 1):
            if count is not None and k >= count:
                break
            if not line.strip():
                continue
            index += 1
            if index < start:
                continue
            try:
                r = json.loads(line)
            except json.JSONDecodeError as e:
                sys.exit(f"{path}:{lineno}: {e}")
            if cap is not None and per_model[r.get("model_id")] >= cap:
                continue
            per_model[r.get("model_id")] += 1
            if split is not None:
                r["split"] = split
            for key in ("image", "depth", "negative_depth"):
                if r.get(key):
                    r[key] = os.path.join(base, r[key])
            g.write(json.dumps(r) + "\n")
            k += 1
    if count is not None and k < count:
        limit = f", at most {cap} a model" if cap is not None else ""
        sys.exit(f"{path}: only {k} records from record {start} on{limit}; {count} asked")
    return k


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    take, split = False, None
    while argv and argv[0] in ("--take", "--split"):
        if argv[0] == "--take":
            take, argv = True, argv[1:]
        elif len(argv) < 2:
            sys.exit(__doc__)
        else:
            split, argv = argv[1], argv[2:]
    if len(argv) < 2:
        sys.exit(__doc__)
    out, srcs = argv[0], argv[1:]
    try:
        srcs = [parse_take(s) if take else (s, 0, None, None) for s in srcs]
    except ValueError as e:
        sys.exit(str(e))
    for s, *_ in srcs:
        if os.path.abspath(s) == os.path.abspath(out):
            sys.exit(f"{out}: the output folder is also a source; pick another OUT")
    os.makedirs(out, exist_ok=True)
    n = 0
    # Written whole, then renamed: a killed merge leaves no short annotations.jsonl.
    final = os.path.join(out, "annotations.jsonl")
    try:
        with open(final + ".tmp", "w") as g:
            for src in srcs:
                n += _copy(src, g, split)
    except BaseException:
        os.remove(final + ".tmp")
        raise
    os.replace(final + ".tmp", final)
    print(f"{n} records from {len(srcs)} folders in {out}/annotations.jsonl")


if __name__ == "__main__":
    main()
