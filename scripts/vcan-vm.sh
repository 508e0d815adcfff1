#!/usr/bin/env bash
# Run a command with SocketCAN vcan0 available, inside a virtme-ng VM.
#
#   scripts/vcan-vm.sh [--rwdir DIR]... [--native-if-possible] -- COMMAND...
#
# The VM sees the host filesystem read-only (guest /tmp is a throw-away
# overlay); --rwdir DIR makes DIR writable and shared with the host.
# COMMAND runs as root in the current directory with the host's PATH (so
# the same python/venv is used); its exit status is this script's status.
# Env: VCAN_VM_KERNEL (default: newest /boot/vmlinuz-*), VCAN_VM_TIMEOUT
# (seconds, default 600), VCAN_VM_MEMORY (default 2G), VCAN_VM_ENV (extra
# variable names to pass into the VM), VCAN_VM_FAST=0 (no cached python
# mount, see below), VCAN_VM_DEBUG=1 (print the script run in the VM).
# Exit status 125 (plus an "error:" line) when the VM/vcan0 itself failed.
set -euo pipefail

die() { echo "vcan-vm: error: $*" >&2; exit 125; }
note() { echo "vcan-vm: $*" >&2; }

rwdirs=() native=0
while (($#)); do
    case $1 in
        --rwdir) (($# >= 2)) || die "--rwdir needs a directory"
                 [[ -d $2 ]] || die "--rwdir $2: no such directory"
                 rwdirs+=("$(cd -- "$2" && pwd)"); shift 2 ;;
        --native-if-possible) native=1; shift ;;
        --) shift; break ;;
        *) die "unknown option '$1' (usage: $0 [--rwdir DIR]... [--native-if-possible] -- COMMAND...)" ;;
    esac
done
(($#)) || die "no COMMAND given (usage: $0 [--rwdir DIR]... [--native-if-possible] -- COMMAND...)"

vcan_up='ip link show vcan0 2>/dev/null | grep -q "[<,]UP[,>]"'
vcan_setup="{ ip link show vcan0 >/dev/null 2>&1 || { modprobe vcan && ip link add dev vcan0 type vcan; }; } && ip link set up vcan0 && ip link set lo up && $vcan_up"

if ((native)); then
    if bash -c "$vcan_up || { $vcan_setup; }" 2>/dev/null; then
        note "native vcan0 is available: running COMMAND natively, without a VM"
        exec "$@"
    fi
    note "no native vcan0 (cannot create it here): falling back to the VM"
fi

# --- preflight ---------------------------------------------------------------
command -v vng >/dev/null || die "vng not found: pip install virtme-ng (or pip install -e '.[vm]')"
command -v qemu-system-x86_64 >/dev/null || die "qemu-system-x86_64 not found: apt-get install qemu-system-x86"
bb=$(command -v busybox-static busybox.static busybox | head -n1 || true)
[[ -n $bb && $(LC_ALL=C ldd "$bb" 2>&1 || true) == *"not a dynamic"* ]] \
    || die "no statically linked busybox (vng needs one for its initramfs): apt-get install busybox-static"
kernel=${VCAN_VM_KERNEL:-$(ls /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n1 || true)}
[[ -n $kernel ]] || die "no kernel in /boot/vmlinuz-*: apt-get install linux-image-amd64 (or set VCAN_VM_KERNEL)"
[[ -r $kernel ]] || die "kernel $kernel is not readable (set VCAN_VM_KERNEL or fix permissions)"

# pyenv shims fork ~20 processes per call (~10 s in the VM): put the bin dir
# they resolve to (same python) just before the shims dir in the guest PATH.
guest_path=$PATH
if command -v pyenv >/dev/null && pfx=$(pyenv prefix 2>/dev/null); then
    shims=$(pyenv root)/shims p=":$PATH:"
    p=${p/":$shims:"/":${pfx//://bin:}/bin:$shims:"}; p=${p#:}; guest_path=${p%:}
fi

# The guest root is an uncached 9p mount and python imports stat hundreds of
# files: re-mount the interpreter prefix and venv from a second, read-only,
# cache=loose 9p export (imports ~2-3x faster). VCAN_VM_FAST=0 disables it.
ro_dirs=()
if [[ ${VCAN_VM_FAST:-1} == 1 ]]; then
    for d in "$(PATH=$guest_path python3 -c 'import sys; print(sys.base_prefix)' 2>/dev/null || true)" "${VIRTUAL_ENV:-}"; do
        [[ -d $d && $d != / && $d != /usr ]] || continue
        for r in "${rwdirs[@]}"; do [[ $d/ == "$r"/* ]] && continue 2; done
        ro_dirs+=("$d")
    done
fi

# --- inner script: runs as the VM's init command ------------------------------
state=$(mktemp -d "${TMPDIR:-/tmp}/vcan-vm.XXXXXX")   # shared rw with the guest
trap 'rm -rf -- "$state"' EXIT
{
    echo "st=$(printf %q "$state")"
    echo "if ! { $vcan_setup; }; then echo setup-failed > \"\$st/status\"; exit 98; fi"
    echo "echo ready > \"\$st/status\""
    if ((${#ro_dirs[@]})); then
        echo "mkdir -p /run/vcan-vm-ro && mount -t 9p -o ro,trans=virtio,version=9p2000.L,cache=loose,msize=524288,access=any vcanvmro /run/vcan-vm-ro || echo 'vcan-vm: note: cached mount failed, python stays slow' >&2"
        for d in "${ro_dirs[@]}"; do echo "mount --bind /run/vcan-vm-ro$(printf %q "$d") $(printf %q "$d") 2>/dev/null"; done
    fi
    for v in VIRTUAL_ENV PYTHONPATH PYENV_VERSION ${VCAN_VM_ENV:-}; do
        [[ -v $v ]] && echo "export $v=$(printf %q "${!v}")"
    done
    echo "export PATH=$(printf %q "$guest_path") VCAN_VM=1"
    # 9p shows other st_dev/st_ino than the host's git index has, so every git
    # status/describe --dirty (pytest-benchmark runs one) re-hashes all files.
    echo "export GIT_CONFIG_COUNT=2 GIT_CONFIG_KEY_0=core.checkStat GIT_CONFIG_VALUE_0=minimal GIT_CONFIG_KEY_1=core.trustctime GIT_CONFIG_VALUE_1=false"
    echo "cd -- $(printf %q "$PWD") || { echo no-cwd > \"\$st/status\"; exit 98; }"
    printf '%q ' "$@"; echo
    echo "rc=\$?; echo \$rc > \"\$st/rc\"; exit \$rc"
} > "$state/inner.sh"
[[ ${VCAN_VM_DEBUG:-0} == 1 ]] && sed 's/^/vcan-vm: inner: /' "$state/inner.sh" >&2

vng_cmd=(vng --disable-kvm -m "${VCAN_VM_MEMORY:-2G}" --run "$kernel" --rwdir "$state")
for d in "${rwdirs[@]}"; do vng_cmd+=(--rwdir "$d"); done
((${#ro_dirs[@]})) && vng_cmd+=("--qemu-opts=-fsdev local,id=vcanvmro,path=/,security_model=none,readonly=on,multidevs=remap -device virtio-9p-pci,fsdev=vcanvmro,mount_tag=vcanvmro")
vng_cmd+=(--exec "bash $(printf %q "$state/inner.sh")")

timeout_s=${VCAN_VM_TIMEOUT:-600}
note "booting $(basename "$kernel") in a VM (timeout ${timeout_s}s)..."
start=$SECONDS
# timeout runs the VM in its own process group, which ^C does not reach:
# forward INT/TERM to that group so no qemu is left behind (the VM runs in
# the background so that `wait` lets this trap fire at once).
trap 'kill -TERM -- "-$(cat "$state/tpid" 2>/dev/null)" 2>/dev/null; die "interrupted"' INT TERM
# qemu opens /proc/self/fd/{1,2} with O_TRUNC: give it pipes, never files,
# or it truncates/overwrites the caller's redirected log.
{
    set +e
    bash -c 'echo $$ > "$0"; exec timeout -k 10 "$@"' "$state/tpid" "$timeout_s" "${vng_cmd[@]}" \
        </dev/null 2>&1 >&3 3>&- | cat >&2
    { echo "${PIPESTATUS[0]}" > "$state/vng_rc"; } 2>/dev/null   # gone if interrupted
} 3>&1 | cat &
wait $! || true
vng_rc=$(cat "$state/vng_rc" 2>/dev/null || echo unknown)
status=$(cat "$state/status" 2>/dev/null || true)

[[ $vng_rc == 124 || $vng_rc == 137 ]] && die "VM timed out after ${timeout_s}s (VCAN_VM_TIMEOUT)"
case $status in
    ready) ;;
    setup-failed) die "vcan0 could not be brought up inside the VM (is the vcan module in /lib/modules/$(basename "$kernel" | sed 's/^vmlinuz-//')?)" ;;
    no-cwd) die "working directory $PWD does not exist inside the VM" ;;
    *) die "VM did not boot or never ran the command (vng exit status $vng_rc)" ;;
esac
[[ -f $state/rc ]] || die "COMMAND did not finish inside the VM (crash or VM died; vng exit status $vng_rc)"
rc=$(cat "$state/rc")
note "COMMAND exited with status $rc after $((SECONDS - start))s in the VM"
exit "$rc"
