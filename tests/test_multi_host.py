"""scripts/multi-host.sh: supervisor, two cells and a router in network namespaces (root only)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CAN_RUN = os.geteuid() == 0 and shutil.which("ip") is not None


@pytest.mark.slow
@pytest.mark.skipif(not CAN_RUN and not os.environ.get("CI"), reason="needs root and iproute2 (ip netns)")
def test_push_status_and_telemetry_cross_the_router_and_survive_its_restart():
    out = subprocess.run(["bash", "scripts/multi-host.sh", "--python", sys.executable], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = out.stdout.splitlines()
    for check in ("no cell is reachable from the supervisor except through the router",
                  "status: nodes", "push to node 1: node 1 applied", "push to node 2: node 2 applied",
                  "each node runs the version pushed to it", "router killed: the supervisor sees no unit",
                  "router restarted: every unit seen again", "node 1: version", "node 2: version"):
        assert any(check in l for l in lines if l.startswith("multi-host: ok: ")), (check, out.stdout)
    assert lines[-1].startswith("multi-host: all checks passed")
    assert not subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.count("mh"), \
        "namespaces left behind"
