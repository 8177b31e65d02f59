#!/usr/bin/env bash
# One arm of issue 15's fine-tuning experiments (tools/real-look-ab.sh, tools/blender-mix-ab.sh):
# the networks of START (pose.pt, depth.pt) trained 3 joint epochs on DATA at peak lr 3e-4
# (pose loss + triplet loss with in-batch negatives, seed 15, one PyTorch thread, so that two
# arms side by side make equal steps whatever the load), validated on VAL, written to OUT.
#
#   tools/finetune-arm.sh START DATA VAL OUT     # log: OUT.log; done when OUT/depth.pt exists
#   FINETUNE_ARGS adds options of `tools.train descriptor` (e.g. --hard-negatives).
#
# Trains into OUT.tmp and renames it when done, so a killed arm leaves no OUT and is redone.
set -euo pipefail
[ $# -eq 4 ] || { sed -n 2,8p "$0" >&2; exit 2; }
# Paths are the caller's, so made absolute before moving to the repository root.
START="$(realpath -m "$1")" DATA="$(realpath -m "$2")" VAL="$(realpath -m "$3")" OUT="$(realpath -m "$4")"
cd "$(dirname "$0")/.."
PY="${PYTHON:-tools/.venv/bin/python}"
[ -f "$OUT/depth.pt" ] && exit 0
rm -rf "$OUT.tmp"
OMP_NUM_THREADS=1 "$PY" -m tools.train descriptor --pose "$START/pose.pt" \
  --init-depth "$START/depth.pt" --data "$DATA" --val "$VAL" --out "$OUT.tmp" \
  --epochs 3 --lr 3e-4 --batch-negatives 1 --device cpu --seed 15 ${FINETUNE_ARGS:-} > "$OUT.log" 2>&1 ||
  { echo "training failed: $OUT.log" >&2; exit 1; }
rm -rf "$OUT" && mv "$OUT.tmp" "$OUT"
