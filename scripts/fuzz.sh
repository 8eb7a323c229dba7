#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz) with clang in build-fuzz and runs
# each for a bounded time on a copy of its seed corpus; prints a table of the
# executions per target (docs/reliability.md).
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET]      default 60
#
# Environment: LPRCAL_FUZZ_TARGETS="drive_csv candump" runs only those;
# LPRCAL_FUZZ_JOBS (default 2) targets run at once.
# A crash leaves its input in build-fuzz/findings/<target>/ and fails the
# script (exit 1): minimise it (fuzz_<target> -minimize_crash=1 FILE), fix
# the parser, and add it to tests/fuzz/regressions/<target>/.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds="${1:-60}"
if ! [[ "$seconds" =~ ^[0-9]+$ ]] || [ "$seconds" -lt 1 ]; then
  echo "usage: $0 [SECONDS_PER_TARGET]" >&2
  exit 2
fi
jobs="${LPRCAL_FUZZ_JOBS:-2}"
build=build-fuzz

if ! command -v clang++ >/dev/null; then
  echo "fuzz.sh: clang++ is missing (scripts/install-deps.sh installs it)" >&2
  exit 1
fi
cmake -S . -B "$build" -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DLPRCAL_BUILD_FUZZERS=ON -DLPRCAL_BUILD_TESTS=OFF -DLPRCAL_BUILD_BENCHMARKS=OFF >/dev/null
cmake --build "$build" -j"$(nproc)" --target lprcal_fuzzers >/dev/null

targets="${LPRCAL_FUZZ_TARGETS:-$(cd tests/fuzz/corpus && ls)}"
work="$build/fuzz-run"
rm -rf "$work"
mkdir -p "$work"

run_one() {
  local target="$1"
  local dir="$work/$target"
  mkdir -p "$dir/corpus" "$build/findings/$target"
  # A copy: the fuzzer adds what it finds to its corpus, the checked-in seeds stay small.
  cp tests/fuzz/corpus/"$target"/* "$dir/corpus/"
  if [ -d tests/fuzz/regressions/"$target" ]; then
    cp tests/fuzz/regressions/"$target"/* "$dir/corpus/" 2>/dev/null || true
  fi
  local status=0
  # -timeout: one input taking longer than 10 s is a finding (a hang).
  # -rss_limit_mb: the parsers must not need more than this for any input.
  "$build/bin/fuzz_$target" -max_total_time="$seconds" -print_final_stats=1 \
    -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
    -artifact_prefix="$build/findings/$target/" "$dir/corpus" >"$dir/log" 2>&1 || status=$?
  echo "$status" >"$dir/status"
}

pids=()
for target in $targets; do
  run_one "$target" &
  pids+=($!)
  if [ "${#pids[@]}" -ge "$jobs" ]; then
    wait "${pids[0]}"
    pids=("${pids[@]:1}")
  fi
done
wait

failed=0
printf '| target | seconds | execs | execs/s | corpus | result |\n'
printf '|--------|---------|-------|---------|--------|--------|\n'
for target in $targets; do
  dir="$work/$target"
  execs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$dir/log" | tail -1)"
  rate="$(sed -n 's/^stat::average_exec_per_sec: *//p' "$dir/log" | tail -1)"
  corpus="$(find "$dir/corpus" -type f | wc -l)"
  if [ "$(cat "$dir/status")" = 0 ]; then
    result=ok
  else
    result="FAILED (exit $(cat "$dir/status")): $(ls "$build/findings/$target" | head -1)"
    failed=1
    grep -m1 -E "ERROR|property broken|SUMMARY" "$dir/log" >&2 || true
  fi
  printf '| %s | %s | %s | %s | %s | %s |\n' "$target" "$seconds" "${execs:-?}" "${rate:-?}" \
    "$corpus" "$result"
done
exit "$failed"
