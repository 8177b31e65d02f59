#!/usr/bin/env bash
# Issue 15: do Blender-drawn training crops help on real models? Two-fold, at equal steps.
#
#   tools/blender-mix-ab.sh [WORK_DIR]
#
# The 15 real val models are too few to choose networks on (docs/training.md, "The real
# training models and a photographic look": a 10.9° validation gain was not there on test).
# So every recipe is trained twice from the shipped networks, once on each of the two
# disjoint sets of real models that are not test models, and judged on the other:
#   fold 1: real/train (36 models) in training, judged on Blender crops of real/val (15
#           models: blender-val + blender-val-b, 1,200 crops);
#   fold 2: real/val in training, judged on Blender crops of real/train (blender-train, 900).
# Recipes (28,000 crops, 3 joint epochs, peak lr 3e-4, seed 15, as tools/real-look-ab.sh):
#   B: our renderer only, rich look: 20,000 generated + 8,000 real crops (arm B there).
#   E: half of B's crops replaced by Blender crops of the same collections: 10,000 ours +
#      10,000 Blender of the generated models, 4,000 ours + 4,000 Blender of the real ones.
# Blender training crops are drawn at 64 px over the mate-backgrounds photographs, never the
# plasma wallpapers of the val and test crops, and never of a val or test model of the fold.
# Each arm is also averaged with its start (WiSE-FT, `tools.train average`).
#
# Needs tools/real-look-ab.sh's work folder (LOOK: qB-gen, qB-real), tools/real-test-set.sh's
# data (VIEWDEX_DATA) and tools/train-shipped.sh's (VIEWDEX_TRAIN: coll-train, coll-test,
# q-val, shipped-ck from `tools.train from-onnx`), Debian's blender. Steps whose output
# exists are skipped, so a killed run resumes (blender_crops.py resumes by itself).
set -euo pipefail
cd "$(dirname "$0")/.."
W="$(realpath -m "${1:-/var/tmp/viewdex-blender-mix}")"
. tools/experiment-env.sh
L="${LOOK:-/var/tmp/viewdex-look}"
need "tools/real-look-ab.sh, real-test-set.sh, train-shipped.sh" "$L/qB-gen/annotations.jsonl" \
  "$L/qB-real/annotations.jsonl" "$D/real/train" "$D/real/val" \
  "$D/real-q/blender-val/annotations.jsonl" "$D/real-q/blender-val-b/annotations.jsonl" \
  "$D/real-q/blender-train/annotations.jsonl" \
  "$D/train-backgrounds" "$T/coll-train" "$T/coll-test" "$T/q-val" "$T/shipped-ck/pose.pt"
bl "$D/real/train" "$W/bl-train64" 4000 401 train
bl "$T/coll-train" "$W/bl-gen64" 10000 402 train
bl "$D/real/val" "$W/bl-val64" 4000 403 val
[ -f "$W/qB-realval/annotations.jsonl" ] || "$B" gen-queries "$D/real/val" "$W/qB-realval" --count 8000 --seed 303 --negatives --occluders 0.1 \
  --quiet --backgrounds "$D/train-backgrounds" --lighting rich --jpeg 0.4

# --split train: training reads only records of split "train"; the real val models' crops are
# training crops in fold 2 (a first run lost them to their "val" label).
mix() { [ -f "$W/q$1/annotations.jsonl" ] || python3 tools/merge_queries.py --take --split train "$W/q$1" "${@:2}"; }
mix B1 "$L/qB-gen:0:20000" "$L/qB-real:0:8000"
mix B2 "$L/qB-gen:0:20000" "$W/qB-realval:0:8000"
mix E1 "$L/qB-gen:0:10000" "$W/bl-gen64:0:10000" "$L/qB-real:0:4000" "$W/bl-train64:0:4000"
mix E2 "$L/qB-gen:0:10000" "$W/bl-gen64:0:10000" "$W/qB-realval:0:4000" "$W/bl-val64:0:4000"

train() { tools/finetune-arm.sh "$T/shipped-ck" "$W/q$1" "$T/q-val" "$W/ft$1"; }  # two at a time
train B1 & train E1 & wait
train B2 & train E2 & wait
for arm in B1 E1 B2 E2; do
  [ -f "$W/ft$arm/depth.pt" ] || { echo "training failed: $W/ft$arm.log" >&2; exit 1; }
done

judge() {  # NETWORK_DIR INDEX_COLLECTION NAME QUERIES...
  local E="$1" C="$2" N="$3"; shift 3
  [ -f "$E/models/depth.onnx" ] || "$PY" -m tools.train export --ckpt "$E" --out "$E/models"
  [ -f "$E/index-$N/MANIFEST.vdx" ] || "$B" build-index "$C" -o "$E/index-$N" --model-dir "$E/models"
  for q in "$@"; do
    local s; s="$(basename "$(dirname "$q")")"
    [ -f "$E/$s.jsonl" ] || "$B" eval -i "$E/index-$N" --queries "$q" --setups gt,off \
      --pose-model "$E/models/pose.onnx" --json-out "$E/$s.json" --per-query "$E/$s.jsonl" > "$E/$s.md"
  done
}
for arm in B1 E1 B2 E2; do
  [ -f "$W/avgS$arm/depth.pt" ] || "$PY" -m tools.train average "$T/shipped-ck" "$W/ft$arm" --out "$W/avgS$arm"
  for E in "$W/ft$arm" "$W/avgS$arm"; do
    judge "$E" "$T/coll-test" gen-val "$T/q-val/annotations.jsonl"
    case $arm in
      *1) judge "$E" "$D/real/val" real-val "$D/real-q/blender-val/annotations.jsonl" \
            "$D/real-q/blender-val-b/annotations.jsonl" ;;
      *2) judge "$E" "$D/real/train" real-train "$D/real-q/blender-train/annotations.jsonl" ;;
    esac
  done
done
for arm in B1 E1 B2 E2; do
  for E in "$W/ft$arm" "$W/avgS$arm"; do
    echo "== $(basename "$E")"
    case $arm in
      *1) python3 tools/pool_eval.py "$E/blender-val.jsonl" "$E/blender-val-b.jsonl" ;;
      *2) python3 tools/pool_eval.py "$E/blender-train.jsonl" ;;
    esac
    python3 tools/pool_eval.py "$E/q-val.jsonl"
  done
done
