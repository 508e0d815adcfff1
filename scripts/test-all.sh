#!/usr/bin/env bash
# Install everything and run every test: the native suite, the fault campaign's native rows,
# then the SocketCAN (vcan0) tests and the campaign's vcan rows in one VM (or natively where
# the kernel has vcan). This is the command .ci/run calls.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install.sh --venv .venv --editable --extras test,vm --apt
export PATH="$PWD/.venv/bin:$PATH"
status=0

echo "== native tests (virtual CAN bus, Zenoh on loopback)" >&2
python -m pytest -q

echo "== fault campaign, native rows (python -m faults --quick; docs/reliability.md)" >&2
python -m faults --quick || status=$?

echo "== SocketCAN tests (vcan0), then the fault campaign's vcan rows 3-5" >&2
mkdir -p .vcan-out
VCAN_VM_TIMEOUT=${VCAN_VM_TIMEOUT:-1500} scripts/vcan-vm.sh --native-if-possible --rwdir .vcan-out -- bash -c '
    python -m pytest -q -m vcan -p no:cacheprovider -p no:benchmark -p no:hypothesispytest \
        --basetemp=.vcan-out/tmp tests/test_vm_smoke.py tests/test_vcan_bench.py; t=$?
    python -m faults --quick --rows 3,4,5; f=$?
    exit $((t ? t : f))' || status=$?
exit $status
