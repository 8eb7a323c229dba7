#!/usr/bin/env bash
# Retakes the screenshot of the calibration report in docs/ (docs/report.md):
# runs the browser test that renders the loop simulation's report in
# chromium and copies the PNG it took to docs/report-loop.png. The test is
# the only source of the picture, so the docs show what the test checked.
# Usage: update-report-screenshots.sh [BUILD_DIR]   (default: build)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
tests="$build/bin/lprcal_report_tests"
if [ ! -x "$tests" ]; then
  echo "update-report-screenshots: $tests is missing: build first (./build.sh build)" >&2
  exit 2
fi
# CI=true: without chromium the test fails rather than skips, so no stale
# picture is copied.
CI=true "$tests" --gtest_filter='ReportBrowser.LoopSimulationReport'
shot="$build/tests/report/report-loop.png"
cp "$shot" "$root/docs/report-loop.png"
echo "update-report-screenshots: $shot -> docs/report-loop.png"
