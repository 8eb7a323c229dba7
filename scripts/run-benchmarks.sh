#!/usr/bin/env bash
# Runs the Google Benchmark cases and prints their Markdown table
# (docs/performance.md). Builds nothing: `./build.sh bench` builds first.
#   scripts/run-benchmarks.sh [benchmark args...]
# Extra arguments go to lprcal_bench, e.g. --benchmark_filter=BM_Solve or
# --benchmark_repetitions=3. LPRCAL_BUILD_DIR picks another build tree
# (default: build).
set -euo pipefail
cd "$(dirname "$0")/.."

build_dir="${LPRCAL_BUILD_DIR:-build}"
bench="$build_dir/bin/lprcal_bench"
out="$build_dir/bench.json"
if [ ! -x "$bench" ]; then
  echo "run-benchmarks: $bench not found; build first (./build.sh build)" >&2
  exit 1
fi

"$bench" --benchmark_out="$out" --benchmark_out_format=json "$@"
echo
python3 scripts/benchmark-table.py "$out"
