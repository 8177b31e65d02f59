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
# (--category-batches 5 --hard-negatives). VF, VHF: the same with the depth network frozen.
# S+X: each averaged with the shipped networks (WiSE-FT, tools.train average).
# Blender training crops are drawn at 64 px over the mate-backgrounds photographs, never the
# plasma wallpapers of the val and test crops.
#
# Needs tools/real-test-set.sh's v2 data (VIEWDEX_DATA: real2, real2-q/blender-val),
# tools/train-shipped.sh's (VIEWDEX_TRAIN: coll-train, coll-test, q-val, shipped-ck from
# `tools.train from-onnx`). The generated-model crops are tools/real-look-ab.sh's qB-gen
# (GEN_OURS) and tools/blender-mix-ab.sh's bl-gen64 (GEN_BLENDER) when given, else made here
# with the same commands and seeds. Steps whose output exists are skipped, so a killed run
# resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
W="$(realpath -m "${1:-/var/tmp/viewdex-v2-finetune}")"
. tools/experiment-env.sh
GO="${GEN_OURS:-$W/qB-gen}"
GB="${GEN_BLENDER:-$W/bl-gen64}"
need "tools/real-test-set.sh, tools/train-shipped.sh" "$D/real2/train" "$D/real2/val" \
  "$D/real2-q/blender-val/annotations.jsonl" "$D/train-backgrounds" "$T/coll-train" \
  "$T/coll-test" "$T/q-val" "$T/shipped-ck/pose.pt"

have "$GO" 20000 || "$B" gen-queries "$T/coll-train" "$GO" --count 20000 --seed 301 --negatives --occluders 0.1 \
    --quiet --backgrounds "$D/train-backgrounds" --lighting rich --jpeg 0.4
bl "$T/coll-train" "$GB" 10000 402 train

have "$W/qV-real" 8000 || "$B" gen-queries "$D/real2/train" "$W/qV-real" --count 8000 --seed 501 --negatives --occluders 0.1 \
    --quiet --backgrounds "$D/train-backgrounds" --lighting rich --jpeg 0.4
bl "$D/real2/train" "$W/bl-train64" 4000 502 train
[ -f "$W/qV/annotations.jsonl" ] || python3 tools/merge_queries.py --take --split train "$W/qV" \
  "$GO:0:10000" "$GB:0:10000" "$W/qV-real:0:4300:250" "$W/bl-train64:0:3700:250"

arm() {  # NAME EXTRA_ARGS
  FINETUNE_ARGS="$2" tools/finetune-arm.sh "$T/shipped-ck" "$W/qV" "$T/q-val" "$W/ft$1"
}
arm V "" & arm VH "--category-batches 5 --hard-negatives" & wait
# VF, VHF: V and VH with the depth network frozen (--freeze-depth): only the pose network
# moves, so the descriptors of every model in an index stay the shipped ones.
arm VF "--freeze-depth" & arm VHF "--category-batches 5 --hard-negatives --freeze-depth" & wait
for a in V VH VF VHF; do
  [ -f "$W/ft$a/depth.pt" ] || { echo "training failed: $W/ft$a.log" >&2; exit 1; }
  [ -f "$W/avgS$a/depth.pt" ] || "$PY" -m tools.train average "$T/shipped-ck" "$W/ft$a" --out "$W/avgS$a"
done

# The start networks, judged beside the arms: START_MODELS, the exported networks that
# shipped-ck was made from (default fixtures/models, as when the arms were measured).
mkdir -p "$W/shipped" && ln -sfn "$(realpath "${START_MODELS:-fixtures/models}")" "$W/shipped/models"
for E in "$W/shipped" "$W"/ft*/ "$W"/avgS*/; do
  E="${E%/}"
  judge "$E" "$D/real2/val" real2-val "$D/real2-q/blender-val/annotations.jsonl"
  judge "$E" "$T/coll-test" gen-val "$T/q-val/annotations.jsonl"
done
for E in "$W/shipped" "$W"/ft*/ "$W"/avgS*/; do
  E="${E%/}"
  echo "== $(basename "$E")"
  python3 tools/pool_eval.py "$E/real2-val.jsonl"
  python3 tools/pool_eval.py "$E/gen-val.jsonl"
done

# CHOSEN=NAME (e.g. avgSVH), after the choice on validation: its silhouette head on its frozen
# features (16 epochs, as the shipped head, 2 threads) over 20,000 flat-look crops of the
# generated training models (tools/real-look-ab.sh's qA-gen, GEN_FLAT, else made here) and the
# real models' training crops of both renderers, and its evaluation on the test sets, every
# setup with refinement: v2's Blender and our renderer's test crops, and the 1,200 generated
# test crops. The networks with the head are in $W/final-NAME/models, ready to be copied to
# fixtures/models.
[ -n "${CHOSEN:-}" ] || exit 0
GF="${GEN_FLAT:-$W/qA-gen}"
have "$GF" 20000 || "$B" gen-queries "$T/coll-train" "$GF" --count 20000 --seed 301 --negatives --occluders 0.1 --quiet
with_head "$W/$CHOSEN" "$W/mask$CHOSEN" "$W/final-$CHOSEN" "$GF" "$W/qV-real" "$W/bl-train64"
fin blender-test real2-test "$D/real2-q/blender-test/annotations.jsonl"
fin ours-test real2-test "$D/real2-q/ours-test/annotations.jsonl"
fin gen-test gen-test "$T/q-test/annotations.jsonl"
echo "test reports in $F (.md, .json)"
