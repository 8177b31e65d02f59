#!/usr/bin/env bash
# Issue 15: fine-tune the shipped networks with protocol v2's 60 real training models, judged
# on v2's real val split (900 Blender crops of its 25 val models) and on generated val.
#
#   tools/v2-finetune.sh [WORK_DIR]
#
# Recipe V (E of tools/blender-mix-ab.sh, class-balanced as its G, with v2's models):
# 10,000 rich-look crops of our renderer + 10,000 Blender crops of the 600 generated
# training models; 4,300 rich-look + 3,700 Blender crops of the 60 real training models,
# at most 250 a model from each (crops are drawn category by category, so the one training
# TV has 500 of each folder's 4,000; the cap leaves 3,716 of the Blender ones); 3 joint epochs from
# the shipped networks, peak lr 3e-4, seed 15 (tools/finetune-arm.sh).
# VH: V with within-category hard negatives: batches of 5 categories (runs of 10 crops of
# one category) and each crop's hardest same-category negative in the batch
# (--category-batches 5 --hard-negatives). S+V, S+VH: each averaged with the shipped
# networks (WiSE-FT, tools.train average).
# Blender training crops are drawn at 64 px over the mate-backgrounds photographs, never the
# plasma wallpapers of the val and test crops.
#
# Needs tools/real-test-set.sh's v2 data (VIEWDEX_DATA: real2, real2-q/blender-val),
# tools/train-shipped.sh's (VIEWDEX_TRAIN: coll-test, q-val, shipped-ck from `tools.train
# from-onnx`) and tools/real-look-ab.sh's and tools/blender-mix-ab.sh's generated-model crops
# (GEN_OURS, GEN_BLENDER). Steps whose output exists are skipped, so a killed run resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
W="$(realpath -m "${1:-/var/tmp/viewdex-v2-finetune}")"
D="${VIEWDEX_DATA:-/var/tmp/viewdex-data}"
T="${VIEWDEX_TRAIN:-/var/tmp/viewdex-train}"
GO="${GEN_OURS:-/var/tmp/viewdex-look/qB-gen}"
GB="${GEN_BLENDER:-/var/tmp/viewdex-blender-mix/bl-gen64}"
B="${VIEWDEX_BIN:-target/release/viewdex}"
PY="${PYTHON:-tools/.venv/bin/python}"
mkdir -p "$W"
[ -x "$B" ] || { echo "no viewdex binary at $B (cargo build --release)" >&2; exit 2; }
for f in "$GO/annotations.jsonl" "$GB/annotations.jsonl" "$D/real2/train" "$D/real2/val" \
  "$D/real2-q/blender-val/annotations.jsonl" "$D/train-backgrounds" "$T/coll-test" \
  "$T/q-val" "$T/shipped-ck/pose.pt"; do
  [ -e "$f" ] || { echo "missing $f (real-test-set.sh, train-shipped.sh, real-look-ab.sh, blender-mix-ab.sh)" >&2; exit 2; }
done

[ -f "$W/qV-real/meta.json" ] && [ "$(grep -c . "$W/qV-real/annotations.jsonl")" -ge 8000 ] ||
  "$B" gen-queries "$D/real2/train" "$W/qV-real" --count 8000 --seed 501 --negatives --occluders 0.1 \
    --quiet --backgrounds "$D/train-backgrounds" --lighting rich --jpeg 0.4
if ! { [ -f "$W/bl-train64/meta.json" ] && [ "$(grep -c . "$W/bl-train64/annotations.jsonl")" -ge 4000 ]; }; then
  blender -b --python-exit-code 1 -P tools/blender_crops.py -- "$D/real2/train" "$W/bl-train64" \
    --count 4000 --seed 502 --size 64 --split train --backgrounds "$D/train-backgrounds" \
    > "$W/bl-train64.log" 2>&1 || { echo "blender crops failed: $W/bl-train64.log" >&2; exit 1; }
fi
[ -f "$W/qV/annotations.jsonl" ] || python3 tools/merge_queries.py --take --split train "$W/qV" \
  "$GO:0:10000" "$GB:0:10000" "$W/qV-real:0:4300:250" "$W/bl-train64:0:3700:250"

arm() {  # NAME EXTRA_ARGS
  FINETUNE_ARGS="$2" tools/finetune-arm.sh "$T/shipped-ck" "$W/qV" "$T/q-val" "$W/ft$1"
}
arm V "" & arm VH "--category-batches 5 --hard-negatives" & wait
for a in V VH; do
  [ -f "$W/ft$a/depth.pt" ] || { echo "training failed: $W/ft$a.log" >&2; exit 1; }
  [ -f "$W/avgS$a/depth.pt" ] || "$PY" -m tools.train average "$T/shipped-ck" "$W/ft$a" --out "$W/avgS$a"
done

judge() {  # NETWORK_DIR INDEX_COLLECTION NAME QUERIES
  local E="$1" C="$2" N="$3" q="$4"
  [ -f "$E/models/depth.onnx" ] || "$PY" -m tools.train export --ckpt "$E" --out "$E/models"
  [ -f "$E/index-$N/MANIFEST.vdx" ] || "$B" build-index "$C" -o "$E/index-$N" --model-dir "$E/models"
  [ -f "$E/$N.jsonl" ] || "$B" eval -i "$E/index-$N" --queries "$q" --setups gt,off \
    --pose-model "$E/models/pose.onnx" --json-out "$E/$N.json" --per-query "$E/$N.jsonl" > "$E/$N.md"
}
mkdir -p "$W/shipped" && ln -sfn "$PWD/fixtures/models" "$W/shipped/models"
for E in "$W/shipped" "$W/ftV" "$W/ftVH" "$W/avgSV" "$W/avgSVH"; do
  judge "$E" "$D/real2/val" real2-val "$D/real2-q/blender-val/annotations.jsonl"
  judge "$E" "$T/coll-test" gen-val "$T/q-val/annotations.jsonl"
done
for E in "$W/shipped" "$W/ftV" "$W/ftVH" "$W/avgSV" "$W/avgSVH"; do
  echo "== $(basename "$E")"
  python3 tools/pool_eval.py "$E/real2-val.jsonl"
  python3 tools/pool_eval.py "$E/gen-val.jsonl"
done
