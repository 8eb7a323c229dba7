#!/usr/bin/env bash
# The hardening stage of `./build.sh test` (run with CI=true or
# LPRCAL_HARDENING=1; docs/reliability.md), after the normal build and tests:
#   1. the whole test suite under ASan + UBSan (scripts/sanitizer-tests.sh)
#   2. every fuzz target for LPRCAL_FUZZ_SECONDS each (scripts/fuzz.sh, default 30)
#   3. the load tests in the normal build (ctest -L load)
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

stage "sanitizer tests" scripts/sanitizer-tests.sh
stage "fuzzing" scripts/fuzz.sh "${LPRCAL_FUZZ_SECONDS:-30}"
stage "load tests" bash -c 'cd build && ctest --output-on-failure -L load'
