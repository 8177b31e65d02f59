#!/usr/bin/env python3
"""Merges gen-queries folders into one annotations.jsonl (paths made absolute),
so that one training run reads crops of several collections.

    python3 tools/merge_queries.py OUT SRC1 [SRC2 …]
"""

import json
import os
import sys


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2:
        sys.exit(__doc__)
    out, srcs = argv[0], argv[1:]
    for s in srcs:
        if os.path.abspath(s) == os.path.abspath(out):
            sys.exit(f"{out}: the output folder is also a source; pick another OUT")
    os.makedirs(out, exist_ok=True)
    n = 0
    # Written whole, then renamed: a killed merge leaves no short annotations.jsonl.
    final = os.path.join(out, "annotations.jsonl")
    with open(final + ".tmp", "w") as g:
        for s in srcs:
            base = os.path.abspath(s)
            path = os.path.join(s, "annotations.jsonl")
            try:
                f = open(path)
            except OSError as e:
                sys.exit(f"{path}: {e}")
            with f:
                for lineno, line in enumerate(f, 1):
                    if not line.strip():
                        continue
                    try:
                        r = json.loads(line)
                    except json.JSONDecodeError as e:
                        sys.exit(f"{path}:{lineno}: {e}")
                    for k in ("image", "depth", "negative_depth"):
                        if r.get(k):
                            r[k] = os.path.join(base, r[k])
                    g.write(json.dumps(r) + "\n")
                    n += 1
    os.replace(final + ".tmp", final)
    print(f"{n} records from {len(srcs)} folders in {out}/annotations.jsonl")


if __name__ == "__main__":
    main()
