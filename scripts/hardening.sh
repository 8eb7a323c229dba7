#!/usr/bin/env bash
# The hardening stage of `./build.sh test` (docs/reliability.md), after the
# normal build and tests; CI (CI=true) and LPRCAL_HARDENING=1 run it:
#   1. the load tests in the normal build (ctest -L load), first, while the
#      machine has nothing else to do: they time the control socket
#   2. the whole test suite under ASan + UBSan (scripts/sanitizer-tests.sh)
#   3. every fuzz target for LPRCAL_FUZZ_SECONDS each (scripts/fuzz.sh;
#      default 10 in CI, 30 otherwise)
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

if [ "${CI:-}" = true ]; then
  fuzz_seconds="${LPRCAL_FUZZ_SECONDS:-10}"
else
  fuzz_seconds="${LPRCAL_FUZZ_SECONDS:-30}"
fi
start=$SECONDS
stage "load tests" bash -c 'cd build && ctest --output-on-failure -L load'
stage "sanitizer tests" scripts/sanitizer-tests.sh
stage "fuzzing" scripts/fuzz.sh "$fuzz_seconds"
echo "hardening: all stages took $((SECONDS - start)) s" >&2
