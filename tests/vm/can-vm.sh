#!/usr/bin/env bash
# can-vm.sh: runs one command inside a throw-away qemu VM whose kernel has
# SocketCAN and a virtual bus vcan0 (up, mtu 72, so CAN FD works too).
#
#   tests/vm/can-vm.sh [--cache DIR] [--timeout SECONDS] [--memory MIB]
#                      [--file PATH]... -- COMMAND [ARGS...]
#
# The VM boots Debian's stock kernel (downloaded once with apt-get download,
# cached under DIR, default ${LPRCAL_VM_CACHE:-$HOME/.cache/lprcal-vm}) from a
# fresh initramfs holding busybox, the CAN modules, COMMAND, every --file
# (file or directory) and the shared libraries of every ELF among them, all at
# their host paths. COMMAND runs as root in the directory this script was
# called from, with LPRCAL_IN_CAN_VM=1; its output streams to this terminal.
#
# Exit status: COMMAND's status inside the VM; 1 when the VM timed out or did
# not report; 77 (after a line "SKIP: reason") when no VM can be had here
# (qemu missing, kernel not downloadable), except with CI=true, where that is
# a failure (1) because CI must run the CAN tests for real. See README.md.
set -euo pipefail

readonly MARKER=LPRCAL-VM-EXIT
readonly SETUP_FAILED=LPRCAL-VM-SETUP-FAILED
# Loaded in dependency order (resolved from each module's depends= field).
readonly WANTED_MODULES=(can can_raw can_bcm vcan)
readonly GUEST_PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

cache_dir=${LPRCAL_VM_CACHE:-${HOME:-/tmp}/.cache/lprcal-vm}
timeout_s=300
memory_mib=1024
files=()

usage() {
  sed -n '5,6p' "$0" | sed 's/^# \{0,1\}//' >&2
  exit 2
}

say() { echo "can-vm: $*" >&2; }
die() {
  say "$*"
  exit 1
}
# No VM to be had here: a skip, or a failure where CI must run the CAN tests.
skip() {
  if [ "${CI:-}" = true ]; then
    die "FAIL (CI=true, the CAN VM is required): $*"
  fi
  echo "SKIP: $*"
  exit 77
}

while [ $# -gt 0 ]; do
  case $1 in
    --cache) [ $# -ge 2 ] || usage; cache_dir=$2; shift 2 ;;
    --cache=*) cache_dir=${1#*=}; shift ;;
    --timeout) [ $# -ge 2 ] || usage; timeout_s=$2; shift 2 ;;
    --timeout=*) timeout_s=${1#*=}; shift ;;
    --memory) [ $# -ge 2 ] || usage; memory_mib=$2; shift 2 ;;
    --memory=*) memory_mib=${1#*=}; shift ;;
    --file) [ $# -ge 2 ] || usage; files+=("$2"); shift 2 ;;
    --file=*) files+=("${1#*=}"); shift ;;
    --) shift; break ;;
    -h | --help) usage ;;
    *) say "unknown option '$1'"; usage ;;
  esac
done
[ $# -ge 1 ] || usage
[[ $timeout_s =~ ^[1-9][0-9]*$ ]] || die "--timeout wants whole seconds, got '$timeout_s'"
[[ $memory_mib =~ ^[1-9][0-9]*$ ]] || die "--memory wants MiB, got '$memory_mib'"

for tool in cpio timeout ldd realpath; do
  command -v "$tool" >/dev/null || skip "$tool is not installed (scripts/install-deps.sh)"
done
command -v qemu-system-x86_64 >/dev/null ||
  skip "qemu-system-x86_64 is not installed (scripts/install-deps.sh: qemu-system-x86)"
busybox=$(command -v busybox || true)
[ -n "$busybox" ] || skip "busybox is not installed (scripts/install-deps.sh: busybox-static)"
busybox=$(realpath "$busybox")

# Resolve COMMAND and the --file paths to absolute host paths (symlinks in the
# path kept: the guest sees the same names).
command_path=$1
shift
if [[ $command_path != */* ]]; then
  resolved=$(command -v -- "$command_path" || true)
  [[ $resolved == /* ]] || die "command not found: $command_path"
  command_path=$resolved
fi
command_path=$(realpath -s -- "$command_path")
[ -f "$command_path" ] || die "command not found: $command_path"
for i in "${!files[@]}"; do
  [ -e "${files[$i]}" ] || die "--file ${files[$i]}: no such file or directory"
  files[i]=$(realpath -s -- "${files[$i]}")
done
work_dir=$(pwd)

work=
qemu_pid=
prepare_tmp=
download_error=
# shellcheck disable=SC2317 # called by the EXIT trap
cleanup() {
  if [ -n "$prepare_tmp" ]; then
    rm -rf "$prepare_tmp"
  fi
  if [ -n "$qemu_pid" ]; then
    kill "$qemu_pid" 2>/dev/null || true
  fi
  if [ -n "$work" ]; then
    rm -rf "$work"
  fi
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
work=$(mktemp -d "${TMPDIR:-/tmp}/can-vm.XXXXXX")

# --- the kernel: vmlinux + CAN modules, cached per kernel version ---------

as_root() {
  if [ "$(id -u)" -eq 0 ]; then
    "$@"
  elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then
    sudo -n "$@"
  else
    return 1
  fi
}

# Prints "PACKAGE VERSION" of the newest stock (not cloud, not rt) amd64 6.x
# kernel image apt knows about, or nothing.
resolve_kernel_package() {
  local pkg=${LPRCAL_VM_KERNEL_PACKAGE:-}
  if [ -z "$pkg" ]; then
    pkg=$(apt-cache depends linux-image-amd64 2>/dev/null |
      sed -n 's/^ *Depends: \(linux-image-[0-9][^ ]*-amd64\)$/\1/p' | head -n 1)
  fi
  if [ -z "$pkg" ]; then
    pkg=$(apt-cache search --names-only '^linux-image-[0-9.]+-[0-9]+-amd64$' 2>/dev/null |
      cut -d' ' -f1 | sort -V | tail -n 1)
  fi
  [ -n "$pkg" ] || return 0
  local version
  version=$(apt-cache policy "$pkg" 2>/dev/null | sed -n 's/^ *Candidate: //p')
  if [ -n "$version" ] && [ "$version" != "(none)" ]; then
    echo "$pkg $version"
  fi
}

newest_cached_kernel() {
  local dir
  for dir in "$cache_dir"/*/; do
    if [ -f "$dir/modules/load-order" ]; then
      basename "$dir"
    fi
  done | sort -V | tail -n 1
}

# Decompresses the kernel payload of a bzImage ($1) to an ELF vmlinux ($2),
# as the kernel's scripts/extract-vmlinux does: try each compressor's magic.
extract_vmlinux() {
  local image=$1 out=$2 magic tool pos
  local -a tries=(
    '\xfd7zXZ\x00' 'xz -dcq'
    '\x28\xb5\x2f\xfd' 'zstd -dcq'
    '\x1f\x8b\x08' 'gzip -dcq'
    'BZh' 'bzip2 -dcq'
    '\x02\x21\x4c\x18' 'lz4 -dcq'
    '\x89\x4c\x5a' 'lzop -dcq'
    '\x5d\x00\x00\x00' 'xz --format=lzma -dcq'
  )
  local i
  for ((i = 0; i < ${#tries[@]}; i += 2)); do
    magic=${tries[i]}
    tool=${tries[i + 1]}
    command -v "${tool%% *}" >/dev/null || continue
    for pos in $(LC_ALL=C grep -obUaP "$magic" "$image" | head -n 8 | cut -d: -f1); do
      # Trailing bytes after the payload make the decompressor complain.
      tail -c "+$((pos + 1))" "$image" | $tool >"$out" 2>/dev/null || true
      if [ "$(head -c 4 "$out" | od -An -tx1 | tr -d ' \n')" = 7f454c46 ]; then
        return 0
      fi
    done
  done
  return 1
}

# The depends= field of a module's .modinfo (no modinfo needed: busybox's
# wants a modules.dep, kmod may be missing).
module_depends() {
  tr '\0' '\n' <"$1" | LC_ALL=C grep -a -m 1 '^depends=' | cut -d= -f2- | tr ',-' ' _'
}

# Not called in an if: errexit must stay on inside. A failed download sets
# download_error and returns 0; anything else failing ends the script.
prepare_kernel() { # $1 package, $2 version, $3 cache key
  local pkg=$1 version=$2 key=$3 tmp log
  mkdir -p "$cache_dir"
  find "$cache_dir" -maxdepth 1 -name '.tmp-*' -mmin +1440 -exec rm -rf {} + 2>/dev/null || true
  tmp=$(mktemp -d "$cache_dir/.tmp-$key.XXXXXX")
  # Removed by the EXIT trap if anything below fails.
  prepare_tmp=$tmp
  log=$tmp/apt.log
  say "preparing kernel $pkg $version in $cache_dir/$key (once)"
  if ! command -v apt-get >/dev/null || ! command -v dpkg-deb >/dev/null; then
    download_error="no apt-get/dpkg-deb"
    return 0
  fi
  if ! (cd "$tmp" && apt-get download "$pkg=$version") >"$log" 2>&1; then
    if grep -qiE "unable to locate|can't select|couldn't find" "$log"; then
      say "apt does not know $pkg=$version; running apt-get update"
      as_root apt-get update -q >>"$log" 2>&1 || true
    fi
    if ! (cd "$tmp" && apt-get download "$pkg=$version") >>"$log" 2>&1; then
      download_error=$(grep -E '^(E|Err):' "$log" | tail -n 1 || true)
      download_error=${download_error:-apt-get download failed}
      return 0
    fi
  fi
  mkdir "$tmp/deb"
  dpkg-deb -x "$tmp"/*.deb "$tmp/deb"
  rm -f "$tmp"/*.deb

  local image kver
  image=$(find "$tmp/deb/boot" -maxdepth 1 -name 'vmlinuz-*' | head -n 1)
  [ -n "$image" ] || die "no /boot/vmlinuz-* in $pkg"
  kver=${image##*/vmlinuz-}
  if ! extract_vmlinux "$image" "$tmp/vmlinux"; then
    say "could not extract vmlinux from $image; booting the bzImage (slower)"
    rm -f "$tmp/vmlinux"
    cp "$image" "$tmp/vmlinuz"
  fi

  local modroot=
  for modroot in "$tmp/deb/lib/modules/$kver" "$tmp/deb/usr/lib/modules/$kver"; do
    [ -d "$modroot" ] && break
  done
  [ -d "$modroot" ] || die "no modules directory for $kver in $pkg"
  # name (with _) -> file, for every module of the package.
  local -A module_file=()
  local file name
  while IFS= read -r -d '' file; do
    name=${file##*/}
    name=${name%%.ko*}
    module_file[${name//-/_}]=$file
  done < <(find "$modroot" \( -name '*.ko' -o -name '*.ko.xz' -o -name '*.ko.zst' -o -name '*.ko.gz' \) -print0)

  mkdir "$tmp/modules"
  local -A done_modules=()
  local order=()
  add_module() { # depth-first: dependencies first
    local m=$1 src dep
    [ -z "${done_modules[$m]:-}" ] || return 0
    done_modules[$m]=1
    src=${module_file[$m]:-}
    if [ -z "$src" ]; then
      # Built in (listed in modules.builtin) needs no loading.
      if grep -qE "/${m//_/[-_]}\.ko$" "$modroot/modules.builtin" 2>/dev/null; then
        return 0
      fi
      die "module $m not found in $pkg"
    fi
    case $src in
      *.ko.xz) xz -dc "$src" >"$tmp/modules/$m.ko" ;;
      *.ko.zst) zstd -dcq "$src" >"$tmp/modules/$m.ko" ;;
      *.ko.gz) gzip -dc "$src" >"$tmp/modules/$m.ko" ;;
      *) cp "$src" "$tmp/modules/$m.ko" ;;
    esac
    for dep in $(module_depends "$tmp/modules/$m.ko"); do
      add_module "$dep"
    done
    order+=("$m")
  }
  local m
  for m in "${WANTED_MODULES[@]}"; do
    add_module "$m"
  done
  printf '%s\n' "${order[@]}" >"$tmp/modules/load-order"
  chmod 755 "$tmp"
  echo "$kver" >"$tmp/kernel-release"
  echo "$pkg $version" >"$tmp/kernel-package"
  rm -rf "$tmp/deb" "$log"

  # Atomic: a concurrent run may have won the race; then its copy is used.
  if mv -T "$tmp" "$cache_dir/$key" 2>/dev/null; then
    :
  else
    rm -rf "$tmp"
    [ -f "$cache_dir/$key/modules/load-order" ] || die "could not create $cache_dir/$key"
  fi
  prepare_tmp=
}

# apt-cache takes a second or more per call here; its answer is kept until
# the apt lists change (apt-get update) or LPRCAL_VM_KERNEL_PACKAGE is set.
choice_file=$cache_dir/kernel-choice
choose_kernel() {
  local lists=/var/lib/apt/lists
  if [ -z "${LPRCAL_VM_KERNEL_PACKAGE:-}" ] && [ -s "$choice_file" ] &&
    [ -z "$(find "$lists" -maxdepth 1 -newer "$choice_file" -print -quit 2>/dev/null)" ]; then
    cat "$choice_file"
    return 0
  fi
  local choice
  choice=$(resolve_kernel_package)
  if [ -n "$choice" ] && [ -z "${LPRCAL_VM_KERNEL_PACKAGE:-}" ]; then
    mkdir -p "$cache_dir"
    echo "$choice" >"$choice_file.$$" && mv -f "$choice_file.$$" "$choice_file"
  fi
  echo "$choice"
}

key=
kernel_pkg=
kernel_version=
read -r kernel_pkg kernel_version < <(choose_kernel; echo) || true
if [ -z "${kernel_pkg:-}" ] && [ -z "$(newest_cached_kernel)" ]; then
  # Empty apt lists (a fresh container): refresh them once, if allowed.
  if command -v apt-get >/dev/null && as_root apt-get update -q >/dev/null 2>&1; then
    read -r kernel_pkg kernel_version < <(choose_kernel; echo) || true
  fi
fi
if [ -n "${kernel_pkg:-}" ]; then
  key="${kernel_pkg#linux-image-}_${kernel_version}"
  if [ ! -f "$cache_dir/$key/modules/load-order" ]; then
    prepare_kernel "$kernel_pkg" "$kernel_version" "$key"
    if [ -n "$download_error" ]; then
      rm -rf "$prepare_tmp"
      prepare_tmp=
      key=$(newest_cached_kernel)
      if [ -n "$key" ]; then
        say "could not download $kernel_pkg=$kernel_version ($download_error); using cached $key"
      else
        skip "cannot download kernel $kernel_pkg=$kernel_version ($download_error)"
      fi
    fi
  fi
else
  key=$(newest_cached_kernel)
  [ -n "$key" ] ||
    skip "apt knows no ${LPRCAL_VM_KERNEL_PACKAGE:-linux-image-*-amd64} kernel and none is cached in $cache_dir"
fi
kernel_dir=$cache_dir/$key
kver=$(cat "$kernel_dir/kernel-release")
if [ -f "$kernel_dir/vmlinux" ]; then
  kernel_image=$kernel_dir/vmlinux
else
  kernel_image=$kernel_dir/vmlinuz
fi

# --- the initramfs --------------------------------------------------------

root=$work/root
mkdir -p "$root"/usr/{bin,sbin,lib}
# The host's top-level symlinks (merged /usr: /bin -> usr/bin, /lib -> usr/lib)
# so that a file copied at either spelling of its path lands in one place.
# Made relative: an absolute one would lead the copies below onto the host.
for entry in /*; do
  if [ -L "$entry" ]; then
    target=$(readlink "$entry")
    target=${target#/}
    mkdir -p "$root/$target"
    ln -s "$target" "$root/${entry#/}"
  fi
done
mkdir -p "$root"/{bin,sbin,dev,proc,sys,tmp,root,etc,run}
chmod 1777 "$root/tmp"

declare -A copied=()
copy_file() { # $1 absolute host path; copied with its content, at that path
  local path=$1
  [ -z "${copied[$path]:-}" ] || return 0
  copied[$path]=1
  mkdir -p "$root${path%/*}"
  cp -L -- "$path" "$root$path"
}
is_elf() { [ "$(head -c 4 "$1" 2>/dev/null | od -An -tx1 | tr -d ' \n')" = 7f454c46 ]; }
copy_libraries() { # the shared libraries (and loader) of ELF file $1
  local line lib
  while read -r line; do
    lib=
    case $line in
      *'=> not found'*) say "warning: ${line%% =>*} (needed by $1) not found on the host" ;;
      *'=> /'*) lib=${line#*=> }; lib=${lib%% (*} ;;
      /*) lib=${line%% (*} ;;
    esac
    if [ -n "$lib" ] && [ -e "$lib" ]; then
      copy_file "$lib"
    fi
  done < <(ldd "$1" 2>/dev/null || true)
}
add_executable() { # a file to run: itself, its libraries, its #! interpreter
  local path=$1 interp rest
  copy_file "$path"
  if is_elf "$path"; then
    copy_libraries "$path"
  elif [ "$(head -c 2 "$path")" = '#!' ]; then
    read -r interp rest < <(head -n 1 "$path" | cut -c3-) || true
    if [[ ${interp:-} == /* ]] && [ -f "$interp" ]; then
      add_executable "$interp"
    fi
    if [ "${interp##*/}" = env ] && [ -n "${rest:-}" ]; then
      interp=$(command -v "${rest%% *}" || true)
      if [[ $interp == /* ]] && [ -f "$interp" ]; then
        add_executable "$interp"
      fi
    fi
  fi
}

add_executable "$command_path"
for path in "${files[@]}"; do
  if [ -d "$path" ]; then
    mkdir -p "$root$(dirname "$path")"
    cp -a -- "$path" "$root$(dirname "$path")/"
    while IFS= read -r -d '' file; do
      if is_elf "$file"; then
        copy_libraries "$file"
      fi
    done < <(find "$path" -type f \( -perm -u+x -o -name '*.so*' \) -print0)
  else
    add_executable "$path"
  fi
done

# busybox; its applets are linked in by the init (where no file is yet).
mkdir -p "$root/.can-vm"
cp "$busybox" "$root/.can-vm/busybox"
copy_libraries "$busybox" # nothing for busybox-static

# The CAN modules.
mkdir -p "$root/lib/modules/$kver/can-vm"
cp "$kernel_dir"/modules/*.ko "$kernel_dir/modules/load-order" "$root/lib/modules/$kver/can-vm/"

# busybox's ip creates links of any kind, vcan included, on the 6.1 kernels
# seen so far; iproute2's ip is the fallback if the host has one.
host_ip=
for candidate in /usr/sbin/ip /sbin/ip /usr/bin/ip /bin/ip; do
  if [ -x "$candidate" ] && is_elf "$candidate"; then
    host_ip=$(realpath "$candidate")
    break
  fi
done
if [ -n "$host_ip" ]; then
  mkdir -p "$root/.can-vm/iproute2"
  cp "$host_ip" "$root/.can-vm/iproute2/ip"
  copy_libraries "$host_ip"
fi

# Single-quoted for sh, whatever the string holds.
quote() {
  local s=${1//\'/\'\\\'\'}
  printf "'%s'" "$s"
}
command_line=$(quote "$command_path")
for arg in "$@"; do
  command_line+=" $(quote "$arg")"
done
# Variables worth carrying into the VM: the project's and gtest's.
env_line=
while IFS='=' read -r name _; do
  if [[ $name =~ ^(LPRCAL_[A-Za-z0-9_]*|GTEST_[A-Za-z0-9_]*)$ ]] && [ "$name" != LPRCAL_IN_CAN_VM ] &&
    [[ $name != LPRCAL_VM_* ]]; then
    env_line+=" $name=$(quote "${!name}")"
  fi
done < <(env)

cat >"$root/init" <<EOF
#!/.can-vm/busybox sh
# Generated by tests/vm/can-vm.sh: set up SocketCAN, run the command, report.
bb=/.can-vm/busybox
setup_failed() {
  echo "$SETUP_FAILED \$*"
  \$bb sync
  \$bb poweroff -f
  exit 1
}
\$bb mount -t devtmpfs devtmpfs /dev 2>/dev/null || \$bb mount -t tmpfs tmpfs /dev
exec </dev/console >/dev/console 2>&1
\$bb mount -t proc proc /proc
# After /proc: busybox finds itself through /proc/self/exe.
\$bb --install -s /bin || setup_failed "busybox --install"
\$bb mount -t sysfs sysfs /sys
# /tmp and /run are tmpfs unless files were copied there (e.g. a test binary
# under /tmp): a mount would hide them, and the rootfs is in RAM anyway.
[ -n "\$(\$bb ls -A /tmp)" ] || \$bb mount -t tmpfs -o mode=1777 tmpfs /tmp
[ -n "\$(\$bb ls -A /run)" ] || \$bb mount -t tmpfs -o mode=755 tmpfs /run
\$bb mkdir -p /dev/pts /dev/shm
\$bb mount -t devpts devpts /dev/pts 2>/dev/null
\$bb mount -t tmpfs -o mode=1777 tmpfs /dev/shm
mods=/lib/modules/$kver/can-vm
for m in \$(\$bb cat \$mods/load-order); do
  \$bb insmod \$mods/\$m.ko || setup_failed "insmod \$m.ko"
done
\$bb ip link set lo up || setup_failed "ip link set lo up"
if ! \$bb ip link add dev vcan0 type vcan 2>/dev/null; then
  [ -x /.can-vm/iproute2/ip ] || setup_failed "busybox ip cannot add a vcan link"
  /.can-vm/iproute2/ip link add dev vcan0 type vcan || setup_failed "ip link add dev vcan0 type vcan"
fi
\$bb ip link set vcan0 mtu 72 || setup_failed "ip link set vcan0 mtu 72"
\$bb ip link set vcan0 up || setup_failed "ip link set vcan0 up"
\$bb hostname can-vm
\$bb mkdir -p $(quote "$work_dir")
cd $(quote "$work_dir") || setup_failed "cd $(quote "$work_dir")"
\$bb env -i PATH=$GUEST_PATH HOME=/root TMPDIR=/tmp USER=root LOGNAME=root TERM=dumb \\
  LPRCAL_IN_CAN_VM=1$env_line \\
  $command_line </dev/null
status=\$?
echo "$MARKER \$status"
\$bb sync
\$bb poweroff -f
EOF
chmod 755 "$root/init"

initrd=$work/initramfs.cpio
(cd "$root" && find . -print0 | LC_ALL=C sort -z | cpio --null -o -H newc --quiet -R 0:0) >"$initrd"

# --- boot -----------------------------------------------------------------

status_file=$work/status
: >"$status_file"
# Streams the console: CRs dropped, the marker turned into the exit status.
relay() {
  local line status=
  while IFS= read -r line || [ -n "$line" ]; do
    line=${line%$'\r'}
    if [[ $line =~ ^(.*)$MARKER\ ([0-9]+)$ ]]; then
      if [ -n "${BASH_REMATCH[1]}" ]; then
        printf '%s\n' "${BASH_REMATCH[1]}"
      fi
      status=${BASH_REMATCH[2]}
      echo "exit $status" >"$status_file"
    elif [[ $line =~ $SETUP_FAILED\ (.*)$ ]]; then
      echo "setup ${BASH_REMATCH[1]}" >"$status_file"
    else
      printf '%s\n' "$line"
    fi
  done
}

set +e
timeout --kill-after=5 "$timeout_s" qemu-system-x86_64 \
  -accel tcg -machine pc -cpu max -m "$memory_mib" -smp 1 \
  -display none -no-reboot -nodefaults -serial stdio \
  -kernel "$kernel_image" -initrd "$initrd" \
  -append "console=ttyS0 quiet loglevel=0 panic=-1 mitigations=off rdinit=/init" \
  </dev/null 2>"$work/qemu.stderr" > >(relay) &
qemu_pid=$!
wait "$qemu_pid"
qemu_status=$?
qemu_pid=
# Let the relay drain what qemu wrote last.
wait
set -e

report=$(cat "$status_file")
if [ "$qemu_status" -eq 124 ] || [ "$qemu_status" -eq 137 ]; then
  die "the VM timed out after ${timeout_s}s (--timeout); qemu killed"
fi
case $report in
  "exit "*) exit "${report#exit }" ;;
  "setup "*) die "the VM could not set up CAN: ${report#setup }" ;;
esac
if [ -s "$work/qemu.stderr" ]; then
  say "qemu: $(tail -n 3 "$work/qemu.stderr" | tr '\n' ' ')"
fi
die "the VM did not report ($MARKER missing; qemu exit $qemu_status)"
