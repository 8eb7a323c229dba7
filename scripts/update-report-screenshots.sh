#!/usr/bin/env bash
# Retakes the screenshots of the calibration report in docs/ (docs/report.md):
# runs the browser tests that render the loop simulation's report and the
# Plaza1 validation's report in chromium and copies the PNGs they took to
# docs/report-loop.png and docs/report-plaza1.png. The test is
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
CI=true "$tests" --gtest_filter='ReportBrowser.LoopSimulationReport:ReportBrowser.Plaza1ValidationReport'
for name in report-loop report-plaza1; do
  shot="$build/tests/report/$name.png"
  cp "$shot" "$root/docs/$name.png"
  echo "update-report-screenshots: $shot -> docs/$name.png"
done
