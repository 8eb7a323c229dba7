#!/usr/bin/env bash
# The Plaza1 validation of docs/validation.md: solves the real asynchronous
# drive of tests/data/plaza1 with and without the range-scale term and with
# and without odometry in the solve, fits each result rigidly (or by Helmert)
# to the surveyed tags and prints one table row per run: tag RMS after the
# fit, the scale estimate, the solve time. No run gets start values: the
# path starts from dead reckoning of the odometry.
# Usage: plaza1-validation.sh [BUILD_DIR]   (default: build)
set -uo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$root/build}"
lprcal="$build/bin/lprcal"
data="$root/tests/data/plaza1"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
if [ ! -x "$lprcal" ]; then
  echo "plaza1-validation: $lprcal is missing: build first" >&2
  exit 2
fi

run() {
  local name="$1"
  shift
  local log="$out/log"
  local started ended status
  started=$(date +%s.%N)
  "$lprcal" solve --drive "$data/drive.csv" --site "$data/site.toml" \
    --odometry "$data/odometry.csv" --align "$data/align.csv" --out "$out/table.csv" \
    --quiet "$@" >"$log" 2>&1
  status=$?
  ended=$(date +%s.%N)
  local rms scale
  rms=$(sed -n 's/^alignment.* rms \([0-9.]*\) m$/\1/p' "$log")
  scale=$(sed -n 's/^range scale (all transponders): \([0-9.]*\) +- \([0-9.]*\).*/\1 ± \2/p' "$log")
  if [ "$status" -ne 0 ]; then
    printf '| %s | refused (exit %d) | %s | — |\n' "$name" "$status" \
      "$(tail -1 "$log" | sed 's/^lprcal: [^ ]*: //' | cut -c1-110)"
  else
    printf '| %s | %s | %s | %.2f s |\n' "$name" "${rms:-?}" "${scale:-not estimated}" \
      "$(echo "$ended - $started" | bc)"
  fi
}

echo "| run | tag rms after the fit (m) | range scale | wall time |"
echo "|---|---|---|---|"
run "ranges + odometry + scale, rigid fit" --range-scale
run "ranges + odometry, no scale, rigid fit"
run "ranges + odometry + scale, Helmert fit" --range-scale --align-model helmert
run "ranges only (motion prior), no scale, rigid fit" --odometry-start-only
run "ranges only (motion prior), no scale, Helmert fit" --odometry-start-only --align-model helmert
run "ranges only (motion prior) + scale" --odometry-start-only --range-scale
echo
echo "Odometry distance sigma per knot interval (sigma_m + fraction * distance), ranges + odometry + scale, rigid fit:"
echo
echo "| sigma_m | fraction | tag rms (m) | range scale | wall time |"
echo "|---|---|---|---|---|"
for sigma in 0.01 0.02 0.05 0.1; do
  for fraction in 0.02 0.1; do
    row=$(run "x" --range-scale --odometry-distance-sigma "$sigma" \
      --odometry-distance-fraction "$fraction")
    echo "| $sigma | $fraction ${row#| x }"
  done
done
