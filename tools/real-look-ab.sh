#!/usr/bin/env bash
# Issue 15's appearance experiment, end to end: fine-tune the shipped networks at equal
# steps on two sets of crops that differ only in their look, and judge both on the real
# validation split (Blender crops of the 15 real val models) and on generated validation.
#
#   tools/real-look-ab.sh [WORK_DIR]
#
# Arm A, flat: what the shipped networks saw (procedural backgrounds, one Lambert light).
# Arm B, rich: `--backgrounds` (Debian mate-backgrounds' photographs, never the test
# crops' plasma wallpapers), `--lighting rich`, `--jpeg 0.4`.
# Both: the same seeds, so the same models, poses, boxes and occluders; 20,000 crops of the
# 600 generated training models of `tools/train-shipped.sh`'s first collection and 8,000 of
# the 36 real training models (a real model gets ~7× a generated one's crops), with
# same-category negatives; then 3 joint epochs (1,680 steps, peak lr 3e-4, in-batch
# negatives) from the shipped weights, recovered from the ONNX files (`tools.train
# from-onnx`). Needs the data of tools/real-test-set.sh (VIEWDEX_DATA) and a
# tools/train-shipped.sh work folder's coll-train, coll-test and q-val (VIEWDEX_TRAIN).
# Every step is skipped when its output exists, so a killed run resumes. The Top-1 figures of
# docs/training.md are means over the categories with >= 2 models, from the JSON reports.
set -euo pipefail
shopt -s nullglob
cd "$(dirname "$0")/.."
W="${1:-/var/tmp/viewdex-look}"
. tools/experiment-env.sh
need "tools/real-test-set.sh, tools/train-shipped.sh" "$D/real/train" "$D/real/val" \
  "$D/real-q/blender-val/annotations.jsonl" "$T/coll-train" "$T/coll-test" "$T/q-val/annotations.jsonl"

bash tools/real-packages.sh "$D" >/dev/null
mkdir -p "$D/train-backgrounds"
for f in "$D"/pkgs/mate-backgrounds/usr/share/backgrounds/mate/nature/*.jpg \
  "$D/pkgs/mate-backgrounds/usr/share/backgrounds/mate/abstract/Elephants.jpg"; do
  ln -sf "$f" "$D/train-backgrounds/$(basename "$f")"
done

RICH=(--backgrounds "$D/train-backgrounds" --lighting rich --jpeg 0.4)
q() { "$B" gen-queries "$@" --negatives --occluders 0.1 --quiet; }
q "$T/coll-train" "$W/qA-gen" --count 20000 --seed 301
q "$D/real/train" "$W/qA-real" --count 8000 --seed 302
q "$T/coll-train" "$W/qB-gen" --count 20000 --seed 301 "${RICH[@]}"
q "$D/real/train" "$W/qB-real" --count 8000 --seed 302 "${RICH[@]}"
for arm in A B; do
  [ -f "$W/q$arm/annotations.jsonl" ] ||
    python3 tools/merge_queries.py "$W/q$arm" "$W/q$arm-gen" "$W/q$arm-real"
done

[ -f "$W/shipped-ck/depth.pt" ] || "$PY" -m tools.train from-onnx --pose fixtures/models/pose.onnx \
  --depth fixtures/models/depth.onnx --data "$W/qA" --out "$W/shipped-ck" --threads 1

# The two arms side by side, one thread each (equal steps, so load does not favour either).
train() { tools/finetune-arm.sh "$W/shipped-ck" "$W/q$1" "$T/q-val" "$W/ft$1"; }
train A & train B & wait
[ -f "$W/ftA/depth.pt" ] && [ -f "$W/ftB/depth.pt" ] || { echo "training failed: $W/ft*.log" >&2; exit 1; }

for arm in A B; do
  E="$W/ft$arm"
  [ -f "$E/models/pose.onnx" ] || "$PY" -m tools.train export --ckpt "$E" --out "$E/models"
  [ -f "$E/index-real-val/MANIFEST.vdx" ] || "$B" build-index "$D/real/val" -o "$E/index-real-val" \
    --model-dir "$E/models"
  [ -f "$E/index-gen-val/MANIFEST.vdx" ] || "$B" build-index "$T/coll-test" -o "$E/index-gen-val" \
    --model-dir "$E/models"
  [ -f "$E/blender-val.json" ] || "$B" eval -i "$E/index-real-val" \
    --queries "$D/real-q/blender-val/annotations.jsonl" --setups gt,off \
    --pose-model "$E/models/pose.onnx" --json-out "$E/blender-val.json" > "$E/blender-val.md"
  [ -f "$E/gen-val.json" ] || "$B" eval -i "$E/index-gen-val" --queries "$T/q-val/annotations.jsonl" \
    --setups gt,off --pose-model "$E/models/pose.onnx" --json-out "$E/gen-val.json" > "$E/gen-val.md"
done

# The candidate chosen on validation: the mean of arm B and its start (WiSE-FT), with a new
# silhouette head (8 epochs over 7,000 crops of each of the four folders; occluded crops
# skipped), judged with every setup on the Blender val crops. Not shipped: its test figures
# (README, "Real test protocol") did not confirm the validation gain.
S="$W/avg-shipped-B"
[ -f "$S/pose.pt" ] || "$PY" -m tools.train average "$W/shipped-ck" "$W/ftB" --out "$S"
[ -f "$S/pose.onnx" ] || "$PY" -m tools.train export --ckpt "$S"
# mask.py writes pose.onnx before it checks the graft: the folder counts once it is renamed.
M="$W/mask-S-B"
if [ ! -d "$M" ]; then
  rm -rf "$M.tmp"
  "$PY" -m tools.train mask --pose "$S/pose.onnx" --data "$W/qA-gen" "$W/qB-gen" \
    "$W/qA-real" "$W/qB-real" --limit 7000 --val "$T/q-val" --out "$M.tmp" --epochs 8
  mv "$M.tmp" "$M"
fi
[ -f "$M/index-real-val/MANIFEST.vdx" ] || "$B" build-index "$D/real/val" -o "$M/index-real-val" \
  --model-dir "$M"
[ -f "$M/blender-val.json" ] || "$B" eval -i "$M/index-real-val" \
  --queries "$D/real-q/blender-val/annotations.jsonl" --setups gt,pred,off,cano,rand,off-sil,gt-sil \
  --refine --pose-model "$M/pose.onnx" --json-out "$M/blender-val.json" > "$M/blender-val.md"
echo "reports: $W/ft{A,B}/{blender,gen}-val.{md,json}, $M/blender-val.{md,json}"
