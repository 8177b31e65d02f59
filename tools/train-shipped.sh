#!/bin/bash
# Reproduces fixtures/models (the shipped pose and depth networks) from nothing:
# generated collections, the FlightGear real models, gen-queries crops, training,
# export. Its steps take ~9.5 hours (the silhouette head: ~47 min) on a 2-core CPU (PyTorch uses
# CUDA when there is one), stage 15 (real models of Debian packages, Blender crops) ~2 more and
# stage 16 (a new silhouette head) ~31 min.
#
#   tools/train-shipped.sh [WORK_DIR]          # default /var/tmp/viewdex-train
#
# Needs: `cargo build` done, tools/.venv with tools/requirements-train.txt,
# `assimp` (Debian assimp-utils) and apt access for the FlightGear packages
# (or FLIGHTGEAR_ROOT=…/usr/share/games/flightgear of unpacked packages).
set -euo pipefail
W="$(realpath -m "${1:-/var/tmp/viewdex-train}")"
cd "$(dirname "$0")/.."   # the repository root: relative paths below start here
B="${VIEWDEX_BIN:-target/debug/viewdex}"
PY="${VIEWDEX_TRAIN_PYTHON:-tools/.venv/bin/python}"
mkdir -p "$W"
[ -n "${VIEWDEX_BIN:-}" ] || cargo build
[ -x "$B" ] || { echo "no viewdex binary at $B" >&2; exit 2; }
# A step's marker is written when it succeeded; a killed step is redone from scratch
# (gen-queries resumes by itself, so it always runs).
# A step is also redone when the step before it was redone after it (its marker is newer).
PREV=""
once() {
  local mark="$W/.done-$1"; shift
  if [ ! -f "$mark" ] || { [ -n "$PREV" ] && [ "$PREV" -nt "$mark" ]; }; then
    "$@"; touch "$mark"
  fi
  PREV="$mark"
}
# Generated models: training collection and held-out test collection (other seed).
# --generator 1: the generator's version these networks were trained with (version 2 adds
# sailplanes, flying wings and galleys, which changes the aeroplanes and boats of every seed).
once coll-train "$B" gen-models "$W/coll-train" --per-category 50 --seed 1000 --force --generator 1
once coll-test "$B" gen-models "$W/coll-test" --per-category 5 --seed 2000 --force --generator 1
# Ten more training collections of 600 new models each for stages 6 to 11 (other seeds).
# (Not chained to the steps before them: adding them must not redo earlier stages of a work folder.)
for c in 2:3000 3:5000 4:7000 5:9000 6:11000 7:13000 8:15000 9:17000 10:19000 11:21000 12:23000 13:25000 14:27000 15:29000; do
  [ -f "$W/.done-coll-train${c%:*}" ] || { "$B" gen-models "$W/coll-train${c%:*}" --per-category 50 \
    --seed "${c#*:}" --force --generator 1 && touch "$W/.done-coll-train${c%:*}"; }
done
# Real models: FlightGear AI aircraft + trains/bus (AC3D → OBJ), 1 in 4 held out.
if [ -z "${FLIGHTGEAR_ROOT:-}" ]; then
  if [ ! -f "$W/.done-fg" ]; then
    rm -rf "$W/fg" && mkdir -p "$W/fg"
    (cd "$W/fg" && apt-get download flightgear-data-ai flightgear-data-models)
    for f in "$W"/fg/*.deb; do dpkg -x "$f" "$W/fg/x"; done
    touch "$W/.done-fg"
  fi
  FLIGHTGEAR_ROOT="$W/fg/x/usr/share/games/flightgear"
fi
[ -f "$W/.done-real" ] || { rm -rf "$W/real"; python3 tools/flightgear_collection.py "$FLIGHTGEAR_ROOT" "$W/real"; touch "$W/.done-real"; }
# Crops (the one-bus collection is left out of training: a third of the real crops would be one model).
q() { "$B" gen-queries "$@" --quiet; }
# Training crops: two sets of 24,000 of a generated collection and 4,000 real ones, a seed each.
train_crops() {  # COLLECTION GEN_A SEED_A GEN_B SEED_B REAL SEED_REAL
  q "$W/$1" "$W/$2" --count 24000 --seed "$3" --negatives --occluders 0.1 --split train
  q "$W/$1" "$W/$4" --count 24000 --seed "$5" --negatives --occluders 0.1 --split train
  q "$W/real/train" "$W/$6" --count 4000 --seed "$7" --negatives --occluders 0.1 --split train \
    --categories aeroplane,train
}
train_crops coll-train q-gen-train 11 q-gen-train2 12 q-real-train 13
q "$W/coll-test" "$W/q-val" --count 600 --seed 21 --negatives --split val
q "$W/coll-test" "$W/q-test" --count 1200 --seed 22 --negatives --split test
q "$W/real/test" "$W/q-real-test" --count 600 --seed 23 --negatives --split test
python3 tools/merge_queries.py "$W/q-train" "$W/q-gen-train" "$W/q-gen-train2" "$W/q-real-train"
# Fresh crops of the same training models (other seeds) for the last stage: twice the data.
train_crops coll-train q-gen-train3 31 q-gen-train4 32 q-real-train2 33
python3 tools/merge_queries.py "$W/q-train-b" "$W/q-gen-train" "$W/q-gen-train2" "$W/q-real-train" \
  "$W/q-gen-train3" "$W/q-gen-train4" "$W/q-real-train2"
# Fresh crops of the 600 new models (and of the real ones) for stage 6: 156,000 crops in all.
train_crops coll-train2 q-gen-train5 41 q-gen-train6 42 q-real-train3 43
python3 tools/merge_queries.py "$W/q-train-c" "$W/q-gen-train" "$W/q-gen-train2" "$W/q-real-train" \
  "$W/q-gen-train3" "$W/q-gen-train4" "$W/q-real-train2" "$W/q-gen-train5" "$W/q-gen-train6" "$W/q-real-train3"
# Fresh crops of the third collection for stage 7, merged with stage 6's new crops: 104,000.
train_crops coll-train3 q-gen-train7 51 q-gen-train8 52 q-real-train4 53
python3 tools/merge_queries.py "$W/q-train-d" "$W/q-gen-train5" "$W/q-gen-train6" "$W/q-real-train3" \
  "$W/q-gen-train7" "$W/q-gen-train8" "$W/q-real-train4"
# Two new collections' training crops, merged into OUT (collection A's, then B's):
two_collections() {  # OUT, then train_crops' 7 arguments for A, then for B
  local out="$1"; shift
  train_crops "${@:1:7}"
  train_crops "${@:8:7}"
  python3 tools/merge_queries.py "$W/$out" "$W/$2" "$W/$4" "$W/$6" "$W/$9" "$W/${11}" "$W/${13}"
}
# Fresh crops of the fourth and fifth collections for stage 8: 104,000, all of models not seen yet.
two_collections q-train-e coll-train4 q-gen-train9 61 q-gen-train11 62 q-real-train5 63 \
  coll-train5 q-gen-train10 71 q-gen-train12 72 q-real-train6 73
# And of the sixth and seventh for stage 9, the eighth and ninth for stage 10, the tenth and
# eleventh for stage 11, the twelfth and thirteenth for stage 12, the fourteenth and fifteenth
# for stage 13.
two_collections q-train-f coll-train6 q-gen-train13 81 q-gen-train15 82 q-real-train7 83 \
  coll-train7 q-gen-train14 91 q-gen-train16 92 q-real-train8 93
two_collections q-train-h coll-train8 q-gen-train17 101 q-gen-train18 102 q-real-train9 103 \
  coll-train9 q-gen-train19 111 q-gen-train20 112 q-real-train10 113
two_collections q-train-i coll-train10 q-gen-train21 121 q-gen-train22 122 q-real-train11 123 \
  coll-train11 q-gen-train23 131 q-gen-train24 132 q-real-train12 133
two_collections q-train-j coll-train12 q-gen-train25 141 q-gen-train26 142 q-real-train13 143 \
  coll-train13 q-gen-train27 151 q-gen-train28 152 q-real-train14 153
two_collections q-train-k coll-train14 q-gen-train29 161 q-gen-train30 162 q-real-train15 163 \
  coll-train15 q-gen-train31 171 q-gen-train32 172 q-real-train16 173
# Training, in thirteen stages and three averages (each keeps its checkpoint; a finished stage is not redone):
# 1. 8 pose epochs + 2 joint descriptor epochs from scratch (session 2's shipped networks);
once train-1 "$PY" -m tools.train all --data "$W/q-train" --val "$W/q-val" --test "$W/q-test" \
  --out "$W/models" --epochs 8 --desc-epochs 2 --lr 2e-3
# 2. 4 more pose epochs from them;
once train-2 "$PY" -m tools.train pose --init "$W/models/pose.pt" --data "$W/q-train" \
  --val "$W/q-val" --out "$W/cont" --epochs 4 --lr 1e-3
# 3. 4 more joint epochs (pose loss + triplet loss), both networks from their last checkpoints.
once train-3 "$PY" -m tools.train descriptor --pose "$W/cont/pose.pt" --init-depth "$W/models/depth.pt" \
  --data "$W/q-train" --val "$W/q-val" --out "$W/joint" --epochs 4 --lr 5e-4
# Stages 4-13 continue both networks from the stage before (pose loss + triplet loss, the
# triplet loss also against the batch's other models of the crop's category).
joint() {  # STEP FROM OUT DATA EPOCHS LR
  once "$1" "$PY" -m tools.train descriptor --pose "$W/$2/pose.pt" --init-depth "$W/$2/depth.pt" \
    --data "$W/$4" --val "$W/q-val" --out "$W/$3" --epochs "$5" --lr "$6" --batch-negatives 1
}
# 4. 8 more joint epochs (--batch-negatives from here on).
joint train-4 joint joint2 q-train 8 5e-4
# 5. 2 more joint epochs over the old and the fresh crops (104,000).
joint train-5 joint2 joint3 q-train-b 2 3e-4
# 6. 3 more joint epochs over all 156,000 crops, a third of them of the 600 new models.
joint train-6 joint3 joint4 q-train-c 3 3e-4
# 7. 1 more joint epoch over the newest 104,000 crops (collections 2 and 3, real).
joint train-7 joint4 joint5 q-train-d 1 2e-4
# 8. 2 more joint epochs over the 104,000 crops of collections 4 and 5 (and real).
joint train-8 joint5 joint6 q-train-e 2 3e-4
# 9. The same over the 104,000 crops of collections 6 and 7.
joint train-9 joint6 joint7 q-train-f 2 3e-4
# 10. And over the 104,000 crops of collections 8 and 9.
joint train-10 joint7 joint8 q-train-h 2 3e-4
# 11. And over the 104,000 crops of collections 10 and 11.
joint train-11 joint8 joint9 q-train-i 2 3e-4
# The mean of stages 10 and 11's weights (better on validation than either) ...
once average "$PY" -m tools.train average "$W/joint8" "$W/joint9" --out "$W/avg10-11" --val "$W/q-val"
# 12. ... goes on for 2 joint epochs over the 104,000 crops of collections 12 and 13.
joint train-12 avg10-11 joint10 q-train-j 2 3e-4
# The mean of stages 10, 11 and 12 (the best pose on validation of the means tried) ...
once average-2 "$PY" -m tools.train average "$W/joint8" "$W/joint9" "$W/joint10" --out "$W/avg10-12" \
  --val "$W/q-val"
# 13. ... goes on over the 104,000 crops of collections 14 and 15.
joint train-13 avg10-12 joint11 q-train-k 2 3e-4
# The shipped networks are the mean of stages 12 and 13 (the best Top-1 GT and Off on validation
# of the candidates tried; docs/training.md).
once average-3 "$PY" -m tools.train average "$W/joint10" "$W/joint11" --out "$W/avg12-13" --val "$W/q-val"
F="$W/avg12-13"
"$PY" -m tools.train export --ckpt "$F"
once eval "$PY" -m tools.train eval --model "$F/pose.onnx" --data "$W/q-test" --split test \
  --json "$F/eval.json"
# Again, so that the pose card carries the test figures.
"$PY" -m tools.train export --ckpt "$F" --test-json "$F/eval.json"
# 14. The silhouette head (tools/train/mask.py): a decoder on the frozen features of the
# exported pose network, so pose, descriptor and the depth pairing stay as they are. Its
# crops: 24,000 of collection 12 (seed 23000) and 6,000 of the real training models, no
# occluders (their depth would show hidden parts), other seeds than every stage before.
q "$W/coll-train12" "$W/q-mask-gen" --count 24000 --seed 301 --split train
q "$W/real/train" "$W/q-mask-real" --count 6000 --seed 302 --split train --categories aeroplane,train
once mask "$PY" -m tools.train mask --pose "$F/pose.onnx" --data "$W/q-mask-gen" "$W/q-mask-real" \
  --val "$W/q-val" --out "$W/mask" --epochs 16
mkdir -p fixtures/models
for f in depth.onnx depth.json depth.golden.json; do
  cp "$F/$f" fixtures/models/
done
for f in pose.onnx pose.json pose.golden.json; do
  cp "$W/mask/$f" fixtures/models/
done
echo "fixtures/models updated from $F and $W/mask (stage 14)"
# 15. (2026-12-18) Fine-tuned with the 60 real training models of the real test protocol v2
# (tools/v2-finetune.sh: 3 joint epochs from stage 14's networks with within-category hard
# negatives, averaged with them, a new silhouette head; on the 2-core VM ~1 h 10 min of
# training and judging (its four arms, 25 min; the head, 35 min) and ~1 h 20 min of Blender and
# gen-queries crops, the real test protocol's included). Needs what tools/real-test-set.sh needs (Debian's blender,
# assimp, apt access for the packages); SKIP_REAL=1 stops at stage 14.
[ -z "${SKIP_REAL:-}" ] || exit 0
R="${VIEWDEX_DATA:-/var/tmp/viewdex-data}"
[ -x target/release/viewdex ] || cargo build --release
VIEWDEX_BIN=target/release/viewdex bash tools/real-test-set.sh "$R"
once from-onnx "$PY" -m tools.train from-onnx --pose "$W/mask/pose.onnx" --depth "$F/depth.onnx" \
  --data "$W/q-train" --out "$W/shipped-ck" --threads 1
CHOSEN=avgSVH VIEWDEX_DATA="$R" VIEWDEX_TRAIN="$W" START_MODELS="$W/mask" PYTHON="$PY" \
  VIEWDEX_BIN=target/release/viewdex bash tools/v2-finetune.sh "$W/v2"
# (The committed cards also carry a `training.summary` line, written by hand after this step.)
cp "$W/v2/final-avgSVH/models/"{depth,pose}.{onnx,json,golden.json} fixtures/models/
echo "fixtures/models updated from $W/v2/final-avgSVH (stage 15)"
# 16. (2026-12-18) A new silhouette head on stage 15's frozen features, with a trainable encoder
# of its own on the input (mask.py --rgb-branch deep) and each crop's mirror image (--mirror): 6
# epochs over stage 15's head crops, 31 min on the 2-core VM. Pose and descriptor are stage 15's,
# bit for bit, so indexes built with stage 15 stay valid.
once mask16 "$PY" -m tools.train mask --pose "$W/v2/final-avgSVH/models/pose.onnx" \
  --data "$W/v2/qA-gen" "$W/v2/qV-real" "$W/v2/bl-train64" --val "$W/q-val" --out "$W/mask16" \
  --epochs 6 --rgb-branch deep --mirror --threads 2 --seed 19
# (The committed card's `training.summary` also names stage 16, added by hand.)
cp "$W/mask16/"pose.{onnx,json,golden.json} fixtures/models/
echo "fixtures/models updated from $W/mask16 (stage 16)"
