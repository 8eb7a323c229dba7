#!/usr/bin/env bash
# Solves simulated sites over a range of seeds and prints each survey's error
# against the simulated truth, one line per seed, then the worst case.
#   scripts/accuracy-sweep.sh KIND FIRST_SEED LAST_SEED
# e.g. scripts/accuracy-sweep.sh loop 1 20 (after ./build.sh build).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "$#" -ne 3 ]; then
  echo "usage: $0 hall|loop|seed|straight FIRST_SEED LAST_SEED" >&2
  exit 2
fi
kind="$1"
first="$2"
last="$3"
lprcal="${LPRCAL_BUILD_DIR:-build}/bin/lprcal"
[ -x "$lprcal" ] || { echo "accuracy-sweep: $lprcal not found; run ./build.sh build" >&2; exit 1; }

worst=0
refused=0
for seed in $(seq "$first" "$last"); do
  out=$("$lprcal" demo --kind "$kind" --seed "$seed" 2>/dev/null) && status=0 || status=$?
  summary=$(printf '%s\n' "$out" | grep -E '^(converged|no_convergence|failure):' | head -n 1)
  errors=$(printf '%s\n' "$out" | grep '^error against the simulated truth' || true)
  seconds=$(printf '%s\n' "$summary" | grep -o '[0-9.]* s (start' | head -n 1)
  attempts=$(printf '%s\n' "$summary" | grep -o '[0-9]* start attempts' || echo "1 start attempt")
  if [ "$status" -ne 0 ] || [ -z "$errors" ]; then
    refused=$((refused + 1))
    printf '%-8s seed %3s  refused (exit %s): %s\n' "$kind" "$seed" "$status" "${summary:0:160}"
    continue
  fi
  rms=$(printf '%s\n' "$errors" | sed -E 's/.*rms ([0-9.]+) m.*/\1/')
  max=$(printf '%s\n' "$errors" | sed -E 's/.*max ([0-9.]+) m.*/\1/')
  printf '%-8s seed %3s  rms %s m  max %s m  (%s, %s)\n' "$kind" "$seed" "$rms" "$max" \
    "${seconds% (start}" "$attempts"
  worst=$(awk -v a="$worst" -v b="$max" 'BEGIN { print (b > a) ? b : a }')
done
echo "worst max error ${worst} m; ${refused} refused"
