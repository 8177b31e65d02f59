#!/usr/bin/env bash
# The kill -9 sweep (README "Reliability"): `build-index` is killed at every
# fault-injection point of the build protocol (VIEWDEX_CRASH_AT=<point>:<n>,
# each side of every fsync and rename; n = 1..3 occurrences) and at random
# moments, then resumed (`--resume`, again until it finishes). Every resumed
# index must equal an uninterrupted build byte for byte, `verify` must call it
# clean, and every model must be indexed exactly once.
#
#   tools/kill-sweep.sh [WORK_DIR] [RANDOM_KILLS]
#
# Needs a release build (built here if missing). Prints one line per run and
# a summary; exits non-zero on the first difference.
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:-/tmp/viewdex-kill-sweep}
randoms=${2:-20}
bin=target/release/viewdex
[ -x "$bin" ] || cargo build --release
rm -rf "$work" && mkdir -p "$work"
"$bin" gen-models "$work/coll" --per-category 3 --seed 7 >/dev/null

# Small grid, CPU renderer, the test depth network: a build of ~36 models
# that takes seconds, journaled every 3 models so there is a lot to resume.
args=(--grid "az=30,el=0:30:30,theta=0,dist=3" --renderer cpu --backend tract
      --depth-model tests/data/tiny_depth.onnx --threads 1 --sync-every 3)
build() {
  "$bin" build-index "$work/coll" -o "$1" "${args[@]}" "${@:2}"
}
# Starts a build in the background as the shell's own child (not a
# function's subshell), so $! is the viewdex process itself.
spawn() {
  "$bin" build-index "$work/coll" -o "$1" "${args[@]}" "${@:2}" >/dev/null 2>&1 &
  pid=$!
}

t0=$(date +%s.%N)
build "$work/ref" >/dev/null
t1=$(date +%s.%N)
one_go=$(python3 -c "import sys;print(round(float(sys.argv[2])-float(sys.argv[1]),2))" "$t0" "$t1")
n_models=$(python3 -c "import json,sys;print(json.load(open(sys.argv[1]))['models_indexed'])" "$work/ref/build-report.json")
echo "reference build: $n_models models in ${one_go}s"

same() { # index dirs equal on every .vdx file, verify clean, no build left
  local a=$1 b=$2
  [ ! -e "$b/.build" ] || { echo "  $b: .build left behind"; return 1; }
  for f in "$a"/*.vdx; do
    cmp -s "$f" "$b/$(basename "$f")" || { echo "  $(basename "$f") differs"; return 1; }
  done
  [ "$(ls "$a"/*.vdx | wc -l)" = "$(ls "$b"/*.vdx | wc -l)" ] || { echo "  file sets differ"; return 1; }
  "$bin" verify "$b" >/dev/null || { echo "  verify failed"; return 1; }
}

resume_to_end() { # resume until the build finishes (at most 3 tries)
  for _ in 1 2 3; do
    if build "$1" --resume >/dev/null 2>"$1.err"; then return 0; fi
  done
  cat "$1.err"; return 1
}

runs=0; killed=0; unreached=0
# The writer's list of fault points (index::writer::CRASH_POINTS).
points=$(sed -n '/^pub const CRASH_POINTS/,/^];/p' src/index/writer.rs | grep -o '"[a-z-]*"' | tr -d '"')
for p in $points; do
  for n in 1 2 3; do
    d="$work/pt-$p-$n"
    set +e
    VIEWDEX_CRASH_AT="$p:$n" build "$d" >/dev/null 2>&1
    rc=$?
    set -e
    runs=$((runs + 1))
    if [ $rc -ne 137 ]; then
      unreached=$((unreached + 1)); echo "$p:$n not reached (exit $rc)"; rm -rf "$d"; continue
    fi
    killed=$((killed + 1))
    resume_to_end "$d"
    same "$work/ref" "$d" || { echo "FAIL $p:$n"; exit 1; }
    echo "$p:$n killed, resumed: identical, verify clean"
    rm -rf "$d"
  done
done

for i in $(seq 1 "$randoms"); do
  d="$work/rand-$i"
  delay=$(python3 -c "import random,sys;print(round(random.uniform(0.05,float(sys.argv[1])),3))" "$one_go")
  spawn "$d"
  sleep "$delay"; kill -9 $pid 2>/dev/null || true; wait $pid 2>/dev/null || true
  note="killed at ${delay}s"
  # Half the time, kill the first resume too.
  if [ $((i % 2)) -eq 0 ] && [ -d "$d/.build" ]; then
    note="$note, its resume killed too"
    spawn "$d" --resume
    sleep "$(python3 -c "import random,sys;print(round(random.uniform(0.05,float(sys.argv[1])),3))" "$one_go")"
    kill -9 $pid 2>/dev/null || true; wait $pid 2>/dev/null || true
  fi
  runs=$((runs + 1)); killed=$((killed + 1))
  if [ -e "$d/MANIFEST.vdx" ] && [ ! -e "$d/.build" ]; then
    note="$note (it had finished)"
  else
    resume_to_end "$d"; note="$note, resumed"
  fi
  same "$work/ref" "$d" || { echo "FAIL random $i"; exit 1; }
  echo "random $i: $note: identical, verify clean"
  rm -rf "$d"
done
echo "sweep: $runs runs, $killed kills ($unreached fault points not reached), every resumed index identical to the uninterrupted build and clean"
