#!/usr/bin/env bash
# Installs the Debian 12 packages lprcal needs to build, test and benchmark.
# Idempotent: packages already present are not touched, apt is not even
# consulted when nothing is missing, so a second run costs a second.
set -euo pipefail

packages=(
  build-essential cmake pkg-config
  libeigen3-dev libsuitesparse-dev
  libtomlplusplus-dev libcli11-dev nlohmann-json3-dev
  libmodbus-dev
  libsqlite3-dev libsystemd-dev
  # tests/systemd: systemd-analyze verify and security on the installed unit
  systemd
  libgtest-dev libgmock-dev libbenchmark-dev
  # bench/: Ceres Solver, the yardstick of the benchmark only (the product never links it)
  libceres-dev
  clang-format
  # scripts/fuzz.sh: libFuzzer targets (docs/reliability.md)
  clang libclang-rt-14-dev
  # tests/report: the calibration report in a real browser; zlib decodes its screenshots
  chromium zlib1g-dev
  # tests/vm/can-vm.sh: SocketCAN tests in a qemu VM (its kernel comes via apt-get download)
  qemu-system-x86 busybox-static cpio xz-utils
  can-utils
)

missing=()
for pkg in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$pkg")
  fi
done

if [ "${#missing[@]}" -eq 0 ]; then
  exit 0
fi

echo "install-deps: installing ${missing[*]}" >&2
if [ "$(id -u)" -ne 0 ]; then
  sudo=sudo
else
  sudo=
fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -q
$sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
