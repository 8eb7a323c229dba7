#!/usr/bin/env bash
# One entry point for set-up, build and the main jobs (see README.md):
#   ./build.sh demo    install what is missing, build, run a commissioning on the virtual unit
#   ./build.sh test    install what is missing, build, run every test (CI=true or
#                      LPRCAL_HARDENING=1 add load, sanitizer and fuzz stages)
#   ./build.sh bench   install what is missing, build, run the benchmarks (docs/performance.md)
#   ./build.sh build   install what is missing and build only
set -euo pipefail
cd "$(dirname "$0")"

job="${1:-demo}"
case "$job" in
  demo | test | bench | build) ;;
  *)
    echo "usage: $0 demo|test|bench|build" >&2
    exit 2
    ;;
esac

scripts/install-deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j"$(nproc)"

case "$job" in
  demo)
    exec scripts/commissioning-demo.sh --bin build/bin
    ;;
  test)
    (cd build && ctest --output-on-failure -j"$(nproc)" -LE load)
    # The hardening stage (docs/reliability.md): load, sanitizers, fuzzing.
    # CI runs it; a developer's `./build.sh test` stays quick without it.
    if [ "${CI:-}" = true ] || [ "${LPRCAL_HARDENING:-0}" = 1 ]; then
      exec scripts/hardening.sh
    fi
    ;;
  bench)
    exec scripts/run-benchmarks.sh
    ;;
  build) ;;
esac
