#!/usr/bin/env bash
# Bring up the virtual CAN interface vcan0 on a Linux machine whose kernel has the vcan module.
set -euo pipefail
ch=${1:-vcan0}
die() { echo "error: $*" >&2; exit 2; }
if ip link show "$ch" >/dev/null 2>&1; then
    ip link show "$ch" | grep -q "[<,]UP[,>]" && { echo "$ch is already up"; exit 0; }
else
    if [[ $(id -u) != 0 ]]; then
        die "bringing up $ch needs root (ip link add): run 'sudo $0 $ch'"
    fi
    modprobe vcan 2>/dev/null || die "no vcan module in this kernel ($(uname -r)): use scripts/vcan-vm.sh -- COMMAND, or the virtual bus (leave out -i/-c)"
    ip link add dev "$ch" type vcan || die "ip link add dev $ch type vcan failed"
fi
[[ $(id -u) == 0 ]] || die "ip link set up $ch needs root: run 'sudo $0 $ch'"
ip link set up "$ch" || die "ip link set up $ch failed"
echo "$ch is up"
