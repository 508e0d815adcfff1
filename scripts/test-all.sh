#!/usr/bin/env bash
# Install everything and run every test: the native suite, then the SocketCAN (vcan0) tests
# in a VM (or natively where the kernel has vcan). This is the command .ci/run calls.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install.sh --venv .venv --editable --extras test,vm --apt
export PATH="$PWD/.venv/bin:$PATH"

echo "== native tests (virtual CAN bus, Zenoh on loopback)" >&2
python -m pytest -q

echo "== SocketCAN tests (vcan0)" >&2
mkdir -p .vcan-out
VCAN_VM_TIMEOUT=${VCAN_VM_TIMEOUT:-1500} scripts/vcan-vm.sh --native-if-possible --rwdir .vcan-out -- \
    python -m pytest -q -m vcan -p no:cacheprovider -p no:benchmark -p no:hypothesispytest --basetemp=.vcan-out/tmp tests/test_vm_smoke.py tests/test_vcan_bench.py
