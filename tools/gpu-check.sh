#!/usr/bin/env bash
# The GPU check (README "GPUs"): which adapter wgpu finds, and on a hardware
# GPU the render throughput of the wgpu renderer against the CPU rasterizer
# (a fixture model's whole 324-view grid, 64 and 128 px) and `build-index`
# of the fixtures with each renderer, in views/s per stage.
#
#   tools/gpu-check.sh [VIEWDEX_BINARY]
#
# Works offline: give it a viewdex binary built elsewhere (the default,
# target/release/viewdex, is built with cargo only when missing and cargo is
# there). Without a hardware GPU it says "no GPU" and exits 0.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-${VIEWDEX_BIN:-target/release/viewdex}}
if [ ! -x "$bin" ]; then
  if command -v cargo >/dev/null 2>&1; then
    cargo build --release
    bin=target/release/viewdex
  else
    echo "gpu-check: no viewdex binary at $bin and no cargo to build one" >&2
    exit 2
  fi
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
model=fixtures/shapenet/03001627/2b9546f4582b6eab/models/model_normalized.obj

echo "== machine"
if command -v nvidia-smi >/dev/null 2>&1; then nvidia-smi -L || true; else echo "nvidia-smi: not found"; fi

if ! out=$(RUST_LOG=info "$bin" render "$model" --grid --renderer gpu --size 64 -o "$work/probe.png" 2>&1); then
  echo "no GPU: wgpu found no adapter"
  echo "$out" | tail -n 2
  exit 0
fi
adapter=$(echo "$out" | sed -n 's/.*wgpu adapter: //p' | head -n 1)
echo "wgpu adapter: $adapter"
case "$adapter" in
  *", Cpu)"*)
    echo "no GPU: wgpu's only adapter is a software rasterizer"
    # GPU_CHECK_SOFTWARE=1 measures it anyway (to check this script).
    [ -n "${GPU_CHECK_SOFTWARE:-}" ] || exit 0
    ;;
esac

echo "== render: one model's 324-view grid (second of two runs: pipelines warm)"
for r in gpu cpu; do
  for size in 64 128; do
    "$bin" render "$model" --grid --renderer "$r" --size "$size" -o "$work/$r.png" >/dev/null 2>&1
    line=$("$bin" render "$model" --grid --renderer "$r" --size "$size" -o "$work/$r.png" 2>&1 | tail -n 1)
    ms=$(echo "$line" | sed -n 's/.*, \([0-9.]*\) ms)$/\1/p')
    awk -v r="$r" -v s="$size" -v ms="$ms" \
      'BEGIN { printf "render %-3s %3d px: %7.1f ms, %8.0f views/s\n", r, s, ms, 324 / (ms / 1000) }'
  done
done

echo "== build-index of the fixtures (default grid, shipped depth network)"
for r in gpu cpu; do
  "$bin" build-index fixtures/shapenet -o "$work/idx-$r" --renderer "$r" >/dev/null 2>&1
  rep="$work/idx-$r/build-report.json"
  field() { sed -n "s/.*\"$1\": \([0-9.]*\).*/\1/p" "$rep" | head -n 1 | awk '{ printf "%.0f", $1 }'; }
  printf "build-index %-3s: %s views/s end to end (render %s/s, embed %s/s), backend %s\n" \
    "$r" "$(field views_per_s)" "$(field render_views_per_s)" "$(field embed_views_per_s)" \
    "$(sed -n 's/.*"backend": "\([^"]*\)".*/\1/p' "$rep" | head -n 1)"
done
echo "ONNX Runtime's CUDA provider: not wired into viewdex yet (networks run on the CPU)"
