# Shared set-up of issue 15's experiment scripts (real-look-ab.sh, blender-mix-ab.sh,
# v2-finetune.sh), sourced from the repository root after W (the work folder) is set:
# the data folders, the binary and the training Python, and `need` for their inputs.
#   VIEWDEX_DATA   tools/real-test-set.sh's folder (default /var/tmp/viewdex-data)
#   VIEWDEX_TRAIN  tools/train-shipped.sh's folder (default /var/tmp/viewdex-train)
#   VIEWDEX_BIN    the viewdex binary (default target/release/viewdex)
#   PYTHON         the training Python (default tools/.venv/bin/python)
D="${VIEWDEX_DATA:-/var/tmp/viewdex-data}"
T="${VIEWDEX_TRAIN:-/var/tmp/viewdex-train}"
B="${VIEWDEX_BIN:-target/release/viewdex}"
PY="${PYTHON:-tools/.venv/bin/python}"
mkdir -p "$W"
[ -x "$B" ] || { echo "no viewdex binary at $B (cargo build --release)" >&2; exit 2; }

# need WHO FILE...: exits 2 naming the first FILE that does not exist and the script(s) that make it.
need() {
  local who="$1"; shift
  for f in "$@"; do
    [ -e "$f" ] || { echo "missing $f ($who)" >&2; exit 2; }
  done
}

# have OUT COUNT: OUT is a finished crop folder (gen-queries or blender_crops.py) of at least
# COUNT crops.
have() { [ -f "$1/meta.json" ] && [ "$(grep -c . "$1/annotations.jsonl")" -ge "$2" ]; }

# bl COLLECTION OUT COUNT SEED SPLIT: COUNT Blender training crops at 64 px over the
# mate-backgrounds photographs (never the plasma wallpapers of the val and test crops);
# skipped when OUT has them, resumed by blender_crops.py otherwise.
bl() {
  have "$2" "$3" && return 0
  blender -b --python-exit-code 1 -P tools/blender_crops.py -- "$1" "$2" --count "$3" --seed "$4" \
    --size 64 --split "$5" --backgrounds "$D/train-backgrounds" > "$2.log" 2>&1 ||
    { echo "blender crops failed: $2.log" >&2; exit 1; }
}

# judge NETWORK_DIR INDEX_COLLECTION NAME QUERIES: exports NETWORK_DIR's checkpoints (once),
# indexes INDEX_COLLECTION with them and evaluates the pose net and Top-1 GT / Off on QUERIES
# into NETWORK_DIR/NAME.{md,json,jsonl}; each step skipped when its output exists.
judge() {  # NETWORK_DIR INDEX_COLLECTION NAME QUERIES
  local E="$1" C="$2" N="$3" q="$4"
  [ -f "$E/models/depth.onnx" ] || "$PY" -m tools.train export --ckpt "$E" --out "$E/models"
  [ -f "$E/index-$N/MANIFEST.vdx" ] || "$B" build-index "$C" -o "$E/index-$N" --model-dir "$E/models"
  [ -f "$E/$N.jsonl" ] || "$B" eval -i "$E/index-$N" --queries "$q" --setups gt,off \
    --pose-model "$E/models/pose.onnx" --json-out "$E/$N.json" --per-query "$E/$N.jsonl" > "$E/$N.md"
}

# with_head NET_DIR MASK_DIR FINAL_DIR DATA...: a silhouette head for NET_DIR's exported pose
# net, as the shipped heads were made (16 epochs on its frozen features over the DATA crop
# folders, val q-val, 2 threads, seed 19; log MASK_DIR.log), and NET_DIR's networks with it in
# FINAL_DIR/models; FINAL_DIR gets indexes of v2's real test models (index-real2-test), of
# the generated test models (index-gen-test) and of v2's real val models (index-real2-val).
# Then fin NAME INDEX QUERIES evaluates every setup with refinement into FINAL_DIR/NAME.*.
with_head() {
  local C="$1" M="$2"; F="$3"; shift 3
  [ -f "$M/pose.onnx" ] || "$PY" -m tools.train mask --pose "$C/models/pose.onnx" --data "$@" \
    --val "$T/q-val" --out "$M" --epochs 16 --threads 2 --seed 19 > "$M.log" 2>&1 ||
    { echo "mask head failed: $M.log" >&2; exit 1; }
  mkdir -p "$F/models"
  cp "$C/models/depth.onnx" "$C/models/depth.json" "$C/models/depth.golden.json" "$F/models/"
  cp "$M/pose.onnx" "$M/pose.json" "$M/pose.golden.json" "$F/models/"
  local s c
  for s in real2-test:"$D/real2/test" gen-test:"$T/coll-test" real2-val:"$D/real2/val"; do
    c="${s#*:}" s="${s%%:*}"
    [ -f "$F/index-$s/MANIFEST.vdx" ] || "$B" build-index "$c" -o "$F/index-$s" --model-dir "$F/models"
  done
}
fin() {  # NAME INDEX QUERIES
  [ -f "$F/$1.json" ] || "$B" eval -i "$F/index-$2" --queries "$3" --setups \
    gt,pred,off,cano,rand,off-sil,gt-sil --refine --pose-model "$F/models/pose.onnx" \
    --json-out "$F/$1.json" --per-query "$F/$1.jsonl" > "$F/$1.md"
}
