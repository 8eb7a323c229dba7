#!/usr/bin/env bash
# Installs the build into a scratch root as a package would (prefix /usr),
# checks every file lands in its FHS place, then checks the installed unit
# with systemd-analyze: `verify` must pass, `security` exposure must stay
# at or below 2.0. Usage: check-unit.sh BUILD_DIR
set -euo pipefail
build="$1"
if ! command -v systemd-analyze >/dev/null; then
  echo "SKIP: systemd-analyze is not installed"
  exit 77
fi
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
DESTDIR="$root" cmake --install "$build" --prefix /usr >/dev/null

for file in usr/bin/lprcal usr/bin/lprcald usr/bin/lpr-unit \
  usr/lib/systemd/system/lprcald.service usr/lib/sysusers.d/lprcal.conf \
  etc/lprcal/lprcald.toml usr/share/doc/lprcal/lprcald.toml.example \
  usr/share/doc/lprcal/control.md usr/share/doc/lprcal/protocol.md; do
  if [ ! -e "$root/$file" ]; then
    echo "FAIL: cmake --install did not install /$file"
    exit 1
  fi
done
# The installed example configuration must be one lprcald accepts.
"$root/usr/bin/lprcald" --config "$root/etc/lprcal/lprcald.toml" --check-config \
  --set site.file=/dev/null >/dev/null

# verify checks that ExecStart names an executable: point it into the scratch root.
unit="$root/lprcald.service"
sed "s|/usr/bin/lprcald|$root/usr/bin/lprcald|g" "$root/usr/lib/systemd/system/lprcald.service" >"$unit"
if ! out=$(systemd-analyze verify "$unit" 2>&1); then
  echo "FAIL: systemd-analyze verify: $out"
  exit 1
fi
if [ -n "$out" ]; then
  echo "FAIL: systemd-analyze verify complained: $out"
  exit 1
fi
report=$(systemd-analyze security --offline=yes "$unit" 2>&1)
exposure=$(printf '%s\n' "$report" | sed -n 's/.*Overall exposure level for [^:]*: \([0-9.]*\).*/\1/p')
if [ -z "$exposure" ]; then
  echo "FAIL: no exposure level in systemd-analyze security output: $report"
  exit 1
fi
echo "systemd-analyze security exposure: $exposure (limit 2.0)"
awk -v e="$exposure" 'BEGIN { exit !(e <= 2.0) }' || {
  echo "FAIL: exposure $exposure is above 2.0"
  exit 1
}
