#!/usr/bin/env bash
# Install the project into a virtual environment.
#
#   scripts/install.sh [--venv DIR] [--editable] [--extras test,vm] [--apt]
#
# --apt also installs the Debian packages the SocketCAN tests need (a VM with vcan0:
# qemu-system-x86, linux-image-amd64, busybox-static, can-utils), with sudo when not root.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=.venv editable=0 extras="" apt=0
while (($#)); do
    case $1 in
        --venv) venv=$2; shift 2 ;;
        --editable) editable=1; shift ;;
        --extras) extras=$2; shift 2 ;;
        --apt) apt=1; shift ;;
        *) echo "install: error: unknown option '$1'" >&2; exit 2 ;;
    esac
done

if ((apt)); then
    pkgs=(qemu-system-x86 linux-image-amd64 busybox-static can-utils iproute2 kmod gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)
    missing=()
    for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
    if ((${#missing[@]})); then
        command -v apt-get >/dev/null || { echo "install: error: apt-get not found; install ${missing[*]} by hand" >&2; exit 2; }
        sudo=""; [[ $(id -u) == 0 ]] || sudo=sudo
        echo "install: apt-get install ${missing[*]}" >&2
        $sudo apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
    fi
fi

py=${PYTHON:-python3}
command -v "$py" >/dev/null || { echo "install: error: $py not found: install Python 3.10 or newer" >&2; exit 2; }
if [[ ! -x $venv/bin/python ]]; then
    "$py" -m venv "$venv" || { echo "install: error: '$py -m venv' failed: apt-get install python3-venv" >&2; exit 2; }
fi
"$venv/bin/python" -m pip install -q --upgrade pip
spec=.
[[ -n $extras ]] && spec=".[$extras]"
if ((editable)); then
    "$venv/bin/python" -m pip install -q -e "$spec"
else
    "$venv/bin/python" -m pip install -q "$spec"
fi
echo "install: ready in $venv ($("$venv/bin/python" --version))" >&2
