#!/usr/bin/env bash
# Issue 15, "input size: 64 against 96/128 px": the shipped pose network fine-tuned at 64 and
# at 96 px from the same start, on the same crops drawn at each size, at equal steps; judged
# on protocol v2's real val split (Blender crops drawn at 128 px, which the query path resizes
# to each network's size) and on the generated val crops drawn at each size.
#
#   tools/input-size-ab.sh [WORK]      # default /var/tmp/viewdex-input-size
#
# The 96-px network keeps the 64-px network's stem and weights (`descriptor --resize-pose`):
# a ResNet ends in a global average pool, so the same weights run at any size, and at 96 px the
# last stage sees 6×6 cells instead of 4×4. The depth network stays at 64 px (the index renders
# at 64; its throughput floor), so a 96-px query crop is embedded against 64-px depth renders.
# Both arms: START (default v2-finetune.sh's avgSVH, the shipped networks less their silhouette
# head), the shipped recipe (3 joint epochs, within-category hard negatives, seed 15), one
# PyTorch thread each, side by side. Crops, our renderer only (Blender at 96 px would cost an
# hour): 14,000 rich-look crops of the 600 generated training models (seed 711) and 6,000 of
# protocol v2's 60 real training models (seed 712, at most 250 a model).
# 128 px is not tried: 4× the 64-px network's work per crop, and the 96-px arm already costs
# 2.25× (see the README for the times).
set -euo pipefail
cd "$(dirname "$0")/.."
W="$(realpath -m "${1:-/var/tmp/viewdex-input-size}")"
. tools/experiment-env.sh
START="${START:-/var/tmp/vx19/avgSVH}"
need "tools/v2-finetune.sh" "$START/pose.pt" "$START/depth.pt"
need "tools/real-test-set.sh" "$D/real2/train" "$D/real2/val" "$D/real2-q/blender-val/annotations.jsonl"
need "tools/train-shipped.sh" "$T/coll-train" "$T/coll-test" "$T/q-val/annotations.jsonl"

LOOK=(--negatives --occluders 0.1 --quiet --backgrounds "$D/train-backgrounds" --lighting rich --jpeg 0.4)
for s in 64 96; do
  have "$W/gen$s" 14000 || "$B" gen-queries "$T/coll-train" "$W/gen$s" --count 14000 --seed 711 --size $s "${LOOK[@]}"
  have "$W/real$s" 8000 || "$B" gen-queries "$D/real2/train" "$W/real$s" --count 8000 --seed 712 --size $s "${LOOK[@]}"
  [ -f "$W/q$s/annotations.jsonl" ] || python3 tools/merge_queries.py --take --split train "$W/q$s" \
    "$W/gen$s:0:14000" "$W/real$s:0:6000:250"
done
# Generated val crops at 96 px: q-val's command (seed 21) at the other size.
have "$W/val96" 600 || "$B" gen-queries "$T/coll-test" "$W/val96" --count 600 --seed 21 --negatives \
  --split val --quiet --threads 1 --size 96

arm() {  # NAME DATA VAL EXTRA
  FINETUNE_ARGS="--category-batches 5 --hard-negatives $4" tools/finetune-arm.sh "$START" "$2" "$3" "$W/ft$1"
}
arm 64 "$W/q64" "$T/q-val" "" & arm 96 "$W/q96" "$W/val96" "--resize-pose" & wait
for a in 64 96; do [ -f "$W/ft$a/depth.pt" ] || { echo "training failed: $W/ft$a.log" >&2; exit 1; }; done

judge "$W/ft64" "$D/real2/val" real2-val "$D/real2-q/blender-val/annotations.jsonl"
judge "$W/ft64" "$T/coll-test" gen-val "$T/q-val/annotations.jsonl"
judge "$W/ft96" "$D/real2/val" real2-val "$D/real2-q/blender-val/annotations.jsonl"
judge "$W/ft96" "$T/coll-test" gen-val "$W/val96/annotations.jsonl"
for E in "$START" "$W/ft64" "$W/ft96"; do
  echo "== $(basename "$E")"
  python3 tools/pool_eval.py "$E/real2-val.jsonl"
  python3 tools/pool_eval.py "$E/gen-val.jsonl"
done
