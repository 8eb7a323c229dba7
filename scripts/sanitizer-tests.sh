#!/usr/bin/env bash
# Builds everything with AddressSanitizer and UndefinedBehaviorSanitizer (gcc)
# in build-asan and runs the whole test suite there (docs/reliability.md).
# The end-to-end tests run the sanitized lprcald, lpr-unit and lprcal, so the
# daemon's own code paths are checked too, not only the libraries.
#
#   scripts/sanitizer-tests.sh [CTEST ARGS...]     e.g. -R Commissioning
#
# Every finding fails its test: UBSan does not recover, ASan aborts, and a
# leak at a clean exit (LeakSanitizer) makes the exit code non-zero.
# Left out by default, to keep CI within its budget (docs/reliability.md):
#  - the qemu VM tests (label vm): emulation and ASan together take longer
#    than the rest of the suite; the normal build runs them. LPRCAL_SANITIZE_VM=1
#    runs them too.
#  - the load tests (label load): their figures mean something only unsanitized.
#  - all but the first seed of the solver's seed sweeps: the other seeds run
#    the same code with other numbers. LPRCAL_SANITIZE_ALL=1 runs every seed.
# The report's 10^6-cycle limits test times Chromium drawing the page; it runs
# after the others, alone, so that sanitized tests beside it do not slow the
# browser it times.
set -euo pipefail
cd "$(dirname "$0")/.."

build=build-asan
flags="-fsanitize=address,undefined -fsanitize=float-cast-overflow -fno-sanitize-recover=all"
flags="$flags -fno-omit-frame-pointer"
# Instrumented, gcc 12 reports libstdc++'s own std::regex automaton (used by
# the report tests) as maybe-uninitialized; the normal build has no warning.
flags="$flags -Wno-maybe-uninitialized"
# -O2 keeps the solver's tests within their timeouts; -g1 gives line numbers
# in reports at a fraction of -g's build time; no NDEBUG, so asserts stay on.
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O2 -g1" \
  -DCMAKE_CXX_FLAGS="$flags" \
  -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" \
  -DLPRCAL_BUILD_BENCHMARKS=OFF >/dev/null
cmake --build "$build" -j"$(nproc)"

# detect_stack_use_after_return: the usual extra check, cheap here.
# abort_on_error: a report ends the process with SIGABRT, which no test mistakes for success.
export ASAN_OPTIONS="detect_stack_use_after_return=1:abort_on_error=1:strict_string_checks=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"
labels="load"
if [ "${LPRCAL_SANITIZE_VM:-0}" != 1 ]; then
  labels="vm|load"
fi
alone='ReportBrowser\.MillionCycleDriveStaysSmallAndFast'
skipped="$alone"
if [ "${LPRCAL_SANITIZE_ALL:-0}" != 1 ]; then
  skipped="$skipped|(_seed[2-9]|RightOrRefusedNeverWrongAndOk/([7-9]|[1-9][0-9])|LoopStartTest\.[A-Za-z]+/[2-9])( |\$)"
fi
cd "$build"
ctest --output-on-failure -j"$(nproc)" -LE "$labels" -E "$skipped" "$@"
if [ $# -eq 0 ]; then
  ctest --output-on-failure -LE "$labels" -R "$alone"
fi
