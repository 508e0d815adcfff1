#!/usr/bin/env bash
# Install everything and run every test: the native suite, then the SocketCAN (vcan0) tests
# in a VM (or natively where the kernel has vcan). This is the command .ci/run calls.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install.sh --venv .venv --editable --extras test,vm --apt
export PATH="$PWD/.venv/bin:$PATH"

echo "== native tests (virtual CAN bus, Zenoh on loopback)" >&2
python -m pytest -q

echo "== fault campaign, quick (docs/reliability.md; rows 3-5 need vcan0: they run with the SocketCAN tests)" >&2
python -m faults --quick

echo "== SocketCAN tests (vcan0), then the campaign's vcan rows 3-5, in one VM boot" >&2
mkdir -p .vcan-out
# Both run even when the first fails; a failure of either fails CI.
vm_steps='rc=0
python -m pytest -q -m vcan -p no:cacheprovider -p no:benchmark -p no:hypothesispytest --basetemp=.vcan-out/tmp \
    tests/test_vm_smoke.py tests/test_vcan_bench.py tests/test_vcan_tune.py || rc=1
python -m faults --quick --rows 3,4,5 || rc=1
exit $rc'
VCAN_VM_TIMEOUT=${VCAN_VM_TIMEOUT:-1800} scripts/vcan-vm.sh --native-if-possible --rwdir .vcan-out -- bash -c "$vm_steps"
