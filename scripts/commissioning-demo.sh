#!/usr/bin/env bash
# The commissioning flow on the embedded default, no hardware: lpr-unit (the
# virtual measuring unit) plays a simulated drive over Modbus TCP on
# loopback, lprcald records it, `lprcal calibrate` solves it, `lprcal write`
# puts the table into lpr-unit, and the table lpr-unit then holds is compared
# with the simulated truth. Exits non-zero if any transponder is off by more
# than the site tolerance.
# Usage: commissioning-demo.sh [--bin DIR] [--kind KIND] [--speed X] [--transport modbus-tcp|socketcan]
# (socketcan needs a vcan0 interface: tests/vm/can-vm.sh runs it in a VM.)
set -euo pipefail
bin="$(dirname "$0")/../build/bin"
kind=seed
speed=50
transport=modbus-tcp
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) bin="$2"; shift 2 ;;
    --kind) kind="$2"; shift 2 ;;
    --speed) speed="$2"; shift 2 ;;
    --transport) transport="$2"; shift 2 ;;
    *) echo "usage: $0 [--bin DIR] [--kind KIND] [--speed X] [--transport modbus-tcp|socketcan]" >&2; exit 2 ;;
  esac
done
work=$(mktemp -d /tmp/lprcal-demo-XXXXXX)
pids=()
cleanup() {
  for pid in "${pids[@]}"; do
    kill "$pid" 2>/dev/null || true
  done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

say() { printf '\n== %s\n' "$*"; }
# wait_for WHAT SECONDS COMMAND...: polls every 0.1 s.
wait_for() {
  local what="$1" seconds="$2"
  shift 2
  for _ in $(seq 1 $((seconds * 10))); do
    if "$@" >/dev/null 2>&1; then
      return 0
    fi
    sleep 0.1
  done
  echo "demo: timed out after ${seconds} s waiting for $what" >&2
  tail -n 20 "$work"/*.log >&2 || true
  exit 1
}

say "simulating a '$kind' site"
"$bin/lprcal" simulate --kind "$kind" --seed 1 --out "$work/sim"
cycles=$(tail -n +2 "$work/sim/drive.csv" | cut -d, -f1 | uniq | wc -l)
tolerance=$(sed -n 's/^tolerance_m *= *\([0-9.]*\).*/\1/p' "$work/sim/site.toml")
port=$((20000 + RANDOM % 20000))
socket="$work/control.sock"
export LPRCAL_SOCKET="$socket"
if [ "$transport" = socketcan ]; then
  bus_settings='kind = "socketcan"
can_interface = "vcan0"'
  unit_bus=(--transport socketcan --interface vcan0)
  peer="CAN on vcan0"
else
  bus_settings="kind = \"modbus-tcp\"
modbus_host = \"127.0.0.1\"
modbus_port = $port
poll_interval_ms = 2"
  unit_bus=(--transport modbus-tcp --listen "127.0.0.1:$port" --wait-for-client)
  peer="Modbus TCP client of 127.0.0.1:$port"
fi
cat >"$work/lprcald.toml" <<TOML
[bus]
$bus_settings
reopen_min_ms = 20
reopen_max_ms = 200
[site]
file = "$work/sim/site.toml"
[storage]
database = "$work/lprcal.db"
[control]
socket = "$socket"
TOML

say "starting lprcald ($peer)"
"$bin/lprcald" --config "$work/lprcald.toml" 2>"$work/lprcald.log" &
pids+=($!)
wait_for "lprcald's control socket" 10 "$bin/lprcal" status
"$bin/lprcal" record start --name "demo drive"

say "lpr-unit plays $cycles cycles at ${speed}x real time"
"$bin/lpr-unit" serve "${unit_bus[@]}" \
  --drive "$work/sim/drive.csv" --speed "$speed" \
  --table-store "$work/unit-table.csv" --control "$work/unit.sock" \
  --ready-file "$work/unit.ready" 2>"$work/lpr-unit.log" &
pids+=($!)
wait_for "lpr-unit to serve" 10 test -e "$work/unit.ready"
played() { "$bin/lpr-unit" status --control "$work/unit.sock" | grep -q '"playback":"done"'; }
wait_for "the drive to be played" 600 played
sleep 0.5
"$bin/lprcal" status
"$bin/lprcal" record stop

say "calibrating"
"$bin/lprcal" calibrate
"$bin/lprcal" table

say "writing the table into the unit"
"$bin/lprcal" write

say "the table lpr-unit holds, against the simulated truth (tolerance $tolerance m)"
"$bin/lpr-unit" show-table --table-store "$work/unit-table.csv" >"$work/held.csv"
# Newton's square root: busybox awk (inside the CAN VM) has no math functions.
awk -F, -v tol="$tolerance" '
  function root(v,  r, i) { if (v <= 0) return 0; r = v > 1 ? v : 1; for (i = 0; i < 60; i++) r = (r + v / r) / 2; return r }
  FNR == 1 { next }
  NR == FNR { tx[$1] = $2; ty[$1] = $3; next }
  /^#/ || $1 == "transponder" { next }
  {
    dx = $2 / 1000 - tx[$1]; dy = $3 / 1000 - ty[$1]; e = root(dx * dx + dy * dy)
    printf "  transponder %4d  error %.3f m\n", $1, e
    n++; if (e > max) max = e; if (e > tol) bad++
  }
  END {
    printf "%d transponders in the unit, max error %.3f m, %d beyond the tolerance\n", n, max, bad
    exit (n == 0 || bad > 0)
  }' "$work/sim/truth.csv" "$work/held.csv"
say "done: every transponder in the unit is within $tolerance m of the truth"
