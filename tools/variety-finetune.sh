#!/usr/bin/env bash
# Issue 15, "procedural models with the structural variety of real ones": does training on
# the new sub-types of `gen-models` (sailplanes and flying wings for aeroplanes, galleys for
# boats; real RC aircraft and 0 A.D.'s ships are of those kinds, and the generator had none)
# help on real crops, at an equal budget?
#
#   tools/variety-finetune.sh [WORK]      # default /var/tmp/viewdex-variety
#
# Two arms from the networks shipped on 2026-12-18 (tools/v2-finetune.sh's avgSVH, START),
# both with the shipped recipe (VH: 3 joint epochs, within-category hard negatives, seed 15),
# side by side on one PyTorch thread each:
#   C  the shipped fine-tune's own 28,000 crops again (v2-finetune.sh's qV): a control for
#      the extra epochs;
#   N  the same, with 3,000 of its 10,000 rich-look generated crops and 2,000 of its 10,000
#      Blender generated crops replaced by crops of 140 models of the new sub-types (70
#      aircraft, 70 galleys; seed 31,000): same size, so equal steps.
# Each arm is also averaged with its start (WiSE-FT, as shipped). All four are judged on
# protocol v2's real val split (900 Blender crops) and on the generated val crops.
# Inputs: V2 (v2-finetune.sh's work folder: qV, qV-real, bl-train64, avgSVH), GEN_OURS and
# GEN_BLENDER (the generated crops qV was made from).
set -euo pipefail
cd "$(dirname "$0")/.."
W="$(realpath -m "${1:-/var/tmp/viewdex-variety}")"
. tools/experiment-env.sh
V2="${V2:-/var/tmp/vx19}"
GO="${GEN_OURS:-/var/tmp/viewdex-ab/qB-gen}"
GB="${GEN_BLENDER:-/var/tmp/vx17/bl-gen64}"
START="${START:-$V2/avgSVH}"
need "tools/v2-finetune.sh" "$V2/qV/annotations.jsonl" "$V2/qV-real/annotations.jsonl" \
  "$V2/bl-train64/annotations.jsonl" "$START/pose.pt" "$START/depth.pt"
need "tools/real-look-ab.sh, tools/blender-mix-ab.sh" "$GO/annotations.jsonl" "$GB/annotations.jsonl"
need "tools/real-test-set.sh" "$D/real2/val" "$D/real2-q/blender-val/annotations.jsonl"
need "tools/train-shipped.sh" "$T/coll-test" "$T/q-val/annotations.jsonl"

C="$W/coll-var"
if [ ! -f "$C/taxonomy.json" ]; then
  rm -rf "$C.tmp"
  "$B" gen-models "$C.tmp" --categories aeroplane,boat --variants glider,flyingwing,galley --generator 2 \
    --per-category 70 --seed 31000
  mv "$C.tmp" "$C"
fi
have "$W/qVar-ours" 3000 || "$B" gen-queries "$C" "$W/qVar-ours" --count 3000 --seed 601 --negatives \
  --occluders 0.1 --quiet --backgrounds "$D/train-backgrounds" --lighting rich --jpeg 0.4
bl "$C" "$W/bl-var64" 2000 602 train
[ -f "$W/qN/annotations.jsonl" ] || python3 tools/merge_queries.py --take --split train "$W/qN" \
  "$GO:0:7000" "$GB:0:8000" "$V2/qV-real:0:4300:250" "$V2/bl-train64:0:3700:250" \
  "$W/qVar-ours:0:3000" "$W/bl-var64:0:2000"

arm() {  # NAME DATA
  FINETUNE_ARGS="--category-batches 5 --hard-negatives" tools/finetune-arm.sh "$START" "$2" \
    "$T/q-val" "$W/ft$1"
}
arm C "$V2/qV" & arm N "$W/qN" & wait
# P (added after N's test run): the new models' 5,000 crops on top of the 28,000, none taken
# out: 33,000 crops, so 1,980 steps, 18 % more than C and N.
[ -f "$W/qP/annotations.jsonl" ] || python3 tools/merge_queries.py --take --split train "$W/qP" \
  "$GO:0:10000" "$GB:0:10000" "$V2/qV-real:0:4300:250" "$V2/bl-train64:0:3700:250" \
  "$W/qVar-ours:0:3000" "$W/bl-var64:0:2000"
arm P "$W/qP"
for a in C N P; do
  [ -f "$W/ft$a/depth.pt" ] || { echo "training failed: $W/ft$a.log" >&2; exit 1; }
  [ -f "$W/avg$a/depth.pt" ] || "$PY" -m tools.train average "$START" "$W/ft$a" --out "$W/avg$a"
done

for E in "$W"/ftC "$W"/ftN "$W"/ftP "$W"/avgC "$W"/avgN "$W"/avgP; do
  judge "$E" "$D/real2/val" real2-val "$D/real2-q/blender-val/annotations.jsonl"
  judge "$E" "$T/coll-test" gen-val "$T/q-val/annotations.jsonl"
done
for E in "$START" "$W"/ftC "$W"/ftN "$W"/ftP "$W"/avgC "$W"/avgN "$W"/avgP; do
  echo "== $(basename "$E")"
  python3 tools/pool_eval.py "$E/real2-val.jsonl"
  python3 tools/pool_eval.py "$E/gen-val.jsonl"
done

# CHOSEN=NAME (e.g. avgN), after the choice on validation: its silhouette head on its frozen
# features as the shipped head was made (16 epochs, 2 threads, over 20,000 flat-look crops of
# the generated training models, GEN_FLAT, and v2-finetune.sh's crops of the real training
# models of both renderers), and its evaluation on the test sets, every setup with refinement.
# The networks with the head are in $W/final-NAME/models, ready to be copied to fixtures/models.
[ -n "${CHOSEN:-}" ] || exit 0
GF="${GEN_FLAT:-/var/tmp/viewdex-ab/qA-gen}"
need "tools/real-look-ab.sh (qA-gen)" "$GF/annotations.jsonl"
with_head "$W/$CHOSEN" "$W/mask$CHOSEN" "$W/final-$CHOSEN" "$GF" "$V2/qV-real" "$V2/bl-train64"
# Val first (with the head: the refined pose and Off+Sil on validation crops), then the tests.
fin real2-val real2-val "$D/real2-q/blender-val/annotations.jsonl"
[ -n "${TEST:-}" ] || { echo "val report in $F/real2-val.md; TEST=1 runs the test sets"; exit 0; }
fin blender-test real2-test "$D/real2-q/blender-test/annotations.jsonl"
fin ours-test real2-test "$D/real2-q/ours-test/annotations.jsonl"
fin gen-test gen-test "$T/q-test/annotations.jsonl"
echo "test reports in $F (.md, .json)"
