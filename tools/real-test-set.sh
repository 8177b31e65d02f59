#!/usr/bin/env bash
# The real test protocol (issue 15), end to end: real models from Debian packages,
# split by model, crops of the val and test models drawn by Blender (a renderer that is
# not ours) and by viewdex's own renderer, one index per split, `viewdex eval`; and Blender
# crops of the training models against one index of the training and val models (a larger
# validation set for networks not trained on those models).
#
#   tools/real-test-set.sh [DATA_DIR] [RESULTS_DIR]
#       DATA_DIR     default /var/tmp/viewdex-data (packages, collection, crops, indexes)
#       RESULTS_DIR  default DATA_DIR/real-eval (eval reports, .md and .json)
#   VIEWDEX_PROTOCOL=1 (default 2) runs protocol v1: the five first packages (85 models),
#   every folder as before (real, real-q, real-index, real-eval). Protocol v2 (2026-12-18)
#   adds the packages since; its v1 models keep their split; its folders are real2,
#   real2-q, real2-index and real2-eval.
#
# Needs: a release build (`cargo build --release`), Debian's blender, python3-numpy and
# assimp-utils (apt-get install -y blender python3-numpy assimp-utils), apt access for
# `apt-get download`. Every step is skipped when its output exists (Blender crops and
# gen-queries resume by themselves). ORT_DYLIB_PATH selects ONNX Runtime (faster);
# without it eval uses tract. Pass VIEWDEX_EVAL_ARGS to add e.g. `--pose-model FILE`.
# Times on the 2-core VM: packages ~1 min, collection 6 s, Blender ~2.5 min for 300
# val crops and ~6 min for 600 test crops at 128 px (900 more val crops: ~4.5 min on a quiet
# machine; 900 training-model crops ~4.7 min), indexes ~15 s, evals ~1 min each.
#
# The furniture package reserved for an independent evaluation (README, "Real test
# protocol") is neither fetched nor read here.
set -euo pipefail
cd "$(dirname "$0")/.."
D="$(realpath -m "${1:-/var/tmp/viewdex-data}")"
case "${VIEWDEX_PROTOCOL:-2}" in
  1) P=real ;;
  2) P=real2 ;;
  *) echo "VIEWDEX_PROTOCOL must be 1 or 2" >&2; exit 2 ;;
esac
R="$(realpath -m "${2:-$D/$P-eval}")"
B="${VIEWDEX_BIN:-target/release/viewdex}"
[ -x "$B" ] || { echo "no viewdex binary at $B (cargo build --release)" >&2; exit 2; }
command -v blender >/dev/null || { echo "blender not found (apt-get install blender python3-numpy)" >&2; exit 2; }
command -v assimp >/dev/null || { echo "assimp not found (apt-get install assimp-utils)" >&2; exit 2; }
mkdir -p "$D" "$R"

bash tools/real-packages.sh "$D"
[ -f "$D/$P/manifest.json" ] || python3 tools/real_collection.py "$D" "$D/$P" --protocol "${VIEWDEX_PROTOCOL:-2}"

# The photographs among Plasma's wallpapers (not the paintings or drawings).
mkdir -p "$D/backgrounds"
for n in BytheWater ColdRipple DarkestHour EveningGlow FallenLeaf Grey OneStandsOut Path summer_1am; do
  ln -sf "$D/pkgs/plasma-workspace-wallpapers/usr/share/wallpapers/$n/contents/images/1920x1080.jpg" \
    "$D/backgrounds/$n.jpg"
done

Q="$D/$P-q"; I="$D/$P-index"
blender_crops() {  # SPLIT COUNT SEED [FOLDER SUFFIX]
  blender -b --python-exit-code 1 -P tools/blender_crops.py -- "$D/$P/$1" "$Q/blender-$1${4:-}" \
    --count "$2" --seed "$3" --size 128 --split "$1" --backgrounds "$D/backgrounds"
}
if [ "$P" = real ]; then
  blender_crops val 300 21
  # 900 more val crops of the same 15 models (added 2026-12-17): 300 crops moved settings that
  # should not matter by ±4° of MedErr.
  blender_crops val 900 23 -b
  blender_crops test 600 22
  # 900 crops of the 36 real training models (added 2026-12-17), which the shipped networks
  # never saw: evaluated with val-b against one index of the 51 training and val models, a
  # selection set with test-like candidate counts for inference settings (README, "A larger
  # real validation set"). A network trained on the real training models makes it void.
  blender_crops train 900 24
  "$B" gen-queries "$D/$P/test" "$Q/ours-test" --count 600 --seed 22 --split test --quiet
else
  # v2: 75 test crops per category as in v1 (9 categories), 150 val crops per category
  # (6 categories), other seeds than v1's.
  blender_crops val 900 31
  blender_crops test 675 32
  blender_crops train 900 34
  "$B" gen-queries "$D/$P/test" "$Q/ours-test" --count 675 --seed 32 --split test --quiet
fi

# The training and val models in one ShapeNet-layout folder, by symbolic links; made again
# (with its index) when the collection is newer.
if [ "$D/$P/manifest.json" -nt "$D/$P/trainval/models.txt" ]; then
  rm -rf "$D/$P/trainval" "$I/trainval"
fi
if [ ! -f "$D/$P/trainval/models.txt" ]; then
  for s in train val; do
    for syn in "$D/$P/$s"/*/; do
      mkdir -p "$D/$P/trainval/$(basename "$syn")"
      for m in "$syn"*; do ln -sfn "$m" "$D/$P/trainval/$(basename "$syn")/$(basename "$m")"; done
    done
  done
  cat "$D/$P/train/models.txt" "$D/$P/val/models.txt" > "$D/$P/trainval/models.txt"
fi
for s in val test trainval; do
  [ -f "$I/$s/MANIFEST.vdx" ] || "$B" build-index "$D/$P/$s" -o "$I/$s"
done

ev() {  # NAME SPLIT QUERIES
  # shellcheck disable=SC2086
  "$B" eval -i "$I/$2" --queries "$3" --setups gt,pred,off,cano,rand,off-sil,gt-sil \
    --refine ${VIEWDEX_EVAL_ARGS:-} --json-out "$R/$1.json" > "$R/$1.md"
}
ev blender-val val "$Q/blender-val/annotations.jsonl"
ev blender-test test "$Q/blender-test/annotations.jsonl"
ev ours-test test "$Q/ours-test/annotations.jsonl"
if [ "$P" = real ]; then
  ev blender-val-b val "$Q/blender-val-b/annotations.jsonl"
  ev blender-train-51 trainval "$Q/blender-train/annotations.jsonl"
  ev blender-val-b-51 trainval "$Q/blender-val-b/annotations.jsonl"
else
  ev blender-train-trainval trainval "$Q/blender-train/annotations.jsonl"
  ev blender-val-trainval trainval "$Q/blender-val/annotations.jsonl"
fi
echo "reports in $R (.md, .json)"
