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
