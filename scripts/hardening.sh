#!/usr/bin/env bash
# The hardening stage of `./build.sh test` (docs/reliability.md), after the
# normal build and tests. With LPRCAL_HARDENING=1:
#   1. the whole test suite under ASan + UBSan (scripts/sanitizer-tests.sh)
#   2. every fuzz target for LPRCAL_FUZZ_SECONDS each (scripts/fuzz.sh, default 30)
#   3. the load tests in the normal build (ctest -L load)
# With CI=true only: stage 2, LPRCAL_FUZZ_SECONDS default 5.
# Prints how long each stage took; fails on the first stage that fails.
set -euo pipefail
cd "$(dirname "$0")/.."

stage() {
  local name="$1"
  shift
  local start=$SECONDS
  echo "hardening: $name ..." >&2
  "$@"
  echo "hardening: $name took $((SECONDS - start)) s" >&2
}

# CI=true alone runs the fuzzing stage, time-bounded, so that a CI run on a
# 2-core machine stays near 20 minutes; the sanitizer build of the whole suite
# (about 35 min more there) and the hour-long load runs are the full stage,
# LPRCAL_HARDENING=1 (docs/reliability.md has what each takes).
if [ "${LPRCAL_HARDENING:-0}" = 1 ]; then
  stage "sanitizer tests" scripts/sanitizer-tests.sh
  stage "fuzzing" scripts/fuzz.sh "${LPRCAL_FUZZ_SECONDS:-30}"
  stage "load tests" bash -c 'cd build && ctest --output-on-failure -L load'
else
  stage "fuzzing" scripts/fuzz.sh "${LPRCAL_FUZZ_SECONDS:-5}"
fi
