#!/usr/bin/env bash
# The load test over SocketCAN: lpr-unit plays 100 Hz x 30 transponders onto
# vcan0 inside the qemu VM of tests/vm, lprcald records it there
# (tests/load/test_load.cc, SocketCanOnVcan...; docs/reliability.md).
#
#   scripts/load-vm.sh [BUILD_DIR]        default build
#
# Environment: LPRCAL_LOAD_CAN_SECONDS (drive length, default 600: the VM
# keeps its files in RAM), LPRCAL_LOAD_CAN_SPEED (default 20),
# LPRCAL_LOAD_REPORT (a file the figures are appended to).
set -euo pipefail
cd "$(dirname "$0")/.."
build="${1:-build}"
cmake --build "$build" -j"$(nproc)" --target lprcal_load_tests lprcald lpr-unit >/dev/null
exec tests/vm/can-vm.sh --timeout 1500 --memory 2048 --file "$build/bin" -- \
  "$build/bin/lprcal_load_tests" --gtest_filter='*SocketCan*'
