#!/usr/bin/env bash
# Runs the cargo-fuzz targets (fuzz/, nightly toolchain, `cargo install
# cargo-fuzz`) for a while each, on the committed corpora, and minimises
# each grown corpus back into fuzz/corpus/<target>.
#
#   tools/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]
#
# A crash leaves its input in fuzz/artifacts/<target>/: turn it into a test
# (tests/fuzz_regressions.rs) before fixing it. Limits: 4 GB RSS, 2 GB per
# malloc, 10 s per input (an allocation bomb or a hang is a crash too).
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
secs=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(mesh_obj mesh_gltf photo index_reader)
cargo +nightly fuzz build -O -a --sanitizer none
for t in "${targets[@]}"; do
  mkdir -p "corpus/$t"
  echo "== $t: ${secs}s"
  cargo +nightly fuzz run -O -a --sanitizer none "$t" "corpus/$t" -- \
    -max_total_time="$secs" -rss_limit_mb=4096 -malloc_limit_mb=2048 -timeout=10 \
    -max_len=65536 -print_final_stats=1 2>&1 | grep -E "^(#[0-9]+.*(DONE|pulse)|stat::|==|SUMMARY|.*ERROR)" || true
  # Merge what was found into the committed corpus, keeping it minimal.
  cargo +nightly fuzz cmin -O -a --sanitizer none "$t" "corpus/$t" -- -rss_limit_mb=4096 >/dev/null 2>&1 || true
done
