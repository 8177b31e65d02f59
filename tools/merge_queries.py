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
    parts = spec.rsplit(":", 3)
    if len(parts) == 4:
        d, start, count, cap = parts
    else:
        parts = spec.rsplit(":", 2)
        if len(parts) != 3:
            raise ValueError(f"{spec}: expected DIR:START:COUNT[:CAP]")
        (d, start, count), cap = parts, None
    try:
        start, count = int(start), int(count)
        cap = int(cap) if cap is not None else None
    except ValueError:
        raise ValueError(f"{spec}: START, COUNT and CAP must be integers") from None
    if start < 0 or count < 1 or (cap is not None and cap < 1):
        raise ValueError(f"{spec}: START must be >= 0, COUNT and CAP >= 1")
    return d, start, count, cap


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
    with open(final + ".tmp", "w") as g:
        for s, start, count, cap in srcs:
            base = os.path.abspath(s)
            path = os.path.join(s, "annotations.jsonl")
            per_model = collections.Counter()
            k = 0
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
                    try:
                        r = json.loads(line)
                    except json.JSONDecodeError as e:
                        sys.exit(f"{path}:{lineno}: {e}")
                    if lineno - 1 < start:
                        continue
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
                os.remove(final + ".tmp")
                sys.exit(f"{path}: only {k} records from line {start + 1} on (cap {cap}), {count} asked")
            n += k
    os.replace(final + ".tmp", final)
    print(f"{n} records from {len(srcs)} folders in {out}/annotations.jsonl")


if __name__ == "__main__":
    main()
