"""SocketCAN vcan0: plant-sim, local-unit and the bench driver as three OS processes.

Run inside the VM (the kernel here has no CAN):
    scripts/vcan-vm.sh --rwdir .vcan-out -- python -m pytest -q -m vcan -p no:cacheprovider \\
        --basetemp=.vcan-out/tmp tests/test_vcan_bench.py
"""
import os
import pathlib
import re
import subprocess
import sys
import threading
import time

import pytest

from contract import frames as fr
from fieldbus.dbc import DBC_PATH
from supervisor import pipeline, rig
from supervisor.spec import DesignSpec

# inside the VM (VCAN_VM=1) a missing vcan0 must fail, never skip
pytestmark = [pytest.mark.vcan,
              pytest.mark.skipif(not os.path.exists("/sys/class/net/vcan0") and not os.environ.get("VCAN_VM"),
                                 reason="needs SocketCAN vcan0")]
STEPS = 30


def _build(r, alpha):
    """The paper model's design with disk (r, alpha), version 1."""
    return pipeline.build(DesignSpec(r=r, alpha=alpha, version=1))


def _rig(res, tmp_path, **kw):
    """Run the rig on vcan0 with its three processes (plant-sim, local-unit, this recorder)."""
    return rig.run(res, rig.RigConfig(steps=STEPS, setpoint=1.0, bus=("socketcan", "vcan0"),
                                      workdir=str(tmp_path), **kw))


def _decode(log: pathlib.Path) -> list:
    """``candump -L`` log -> ``python -m cantools decode --single-line pid_loop.dbc`` lines."""
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC_PATH)],
                         stdin=log.open(), capture_output=True, text=True, timeout=600, check=True)
    return out.stdout.splitlines()


@pytest.mark.parametrize("r, alpha", [(1.0, 0.0), (0.2, 0.8)], ids=["r1-alpha0", "r0.2-alpha0.8"])
def test_three_processes_on_vcan0_trace_the_papers_designs_exactly(tmp_path, r, alpha):
    res = _build(r, alpha)
    log = tmp_path / "candump.log"
    dump = subprocess.Popen(["candump", "-L", "vcan0"], stdout=log.open("w"), stderr=subprocess.PIPE)
    try:
        time.sleep(0.5)
        report = _rig(res, tmp_path)
        time.sleep(0.5)
    finally:
        dump.terminate()
        dump.wait(10)
    print(f"r={r} alpha={alpha}: exact={report['exact']} max_du_counts={report['max_du_counts']}")
    assert report["processes"] == 3 and report["samples_recorded"] == STEPS
    assert report["exact"] is True and report["max_du_counts"] == 0, report
    assert sum(report["faults"].values()) == 0, report["faults"]
    # the recorded frames decode with the DBC to the same DAC counts
    ref = [res.dac.to_counts(u) for u in report["u"]]
    dac, lines = {}, _decode(log)
    assert any(line.endswith("SYNC(Sample: 0)") for line in lines)
    for line in lines:
        m = re.search(r"DAC_001\(.*Value: (\d+), Sample: (\d+)", line)
        if m:
            dac.setdefault(int(m.group(2)), int(m.group(1)))
    assert [dac.get(l) for l in range(STEPS)] == ref


def _cansend(frame: str) -> None:
    subprocess.run(["cansend", "vcan0", frame], check=True, timeout=60)


def test_bad_frames_from_cansend_are_rejected_counted_and_the_loop_runs_on(tmp_path):
    import can
    res = _build(1.0, 0.0)
    result = {}
    driver = threading.Thread(target=lambda: result.setdefault("report", _rig(res, tmp_path, period_s=0.25)))
    with can.Bus(interface="socketcan", channel="vcan0") as spy:
        driver.start()
        last = None
        while last is None or fr.decode(last.arbitration_id, bytes(last.data)).sample < 3:
            m = spy.recv(120)
            assert m is not None, "the loop never started"
            if m.arbitration_id == fr.ADC_BASE + 1:
                last = m
        data = bytes(last.data)
        _cansend(f"281#{data.hex().upper()}")                                  # repeated counter
        _cansend(f"281#{bytes([data[0] ^ 0x5A]).hex().upper()}{data[1:].hex().upper()}")   # wrong CRC
        _cansend(f"281#{data[:7].hex().upper()}")                               # wrong length (7 bytes)
        _cansend("123#DEADBEEF")                                                # unknown id
        driver.join(600)
    report = result["report"]
    faults = report["faults"]
    print("faults after injection:", {k: v for k, v in faults.items() if v})
    assert faults["crc"] >= 1 and faults["length"] >= 1, faults
    assert faults["unknown_id"] == 0, faults          # 0x123 never reaches the unit: its kernel filters drop it
    # the copy of ADC(3) is "repeated" while sample 3 is still the last one taken, "late" once ADC(4) was
    assert faults["repeated"] + faults["late"] + faults["wrong_sequence"] >= 1, faults
    assert faults["timeout"] == 0 and report["samples_recorded"] == STEPS
    assert report["exact"] is True, report


def test_a_push_over_zenoh_switches_the_unit_process_at_exactly_that_sample(tmp_path):
    free, disk = _build(1.0, 0.0), _build(0.2, 0.8)
    doc = dict(disk.doc)
    from contract import gainset
    doc = gainset.seal(dict(doc, version=2))
    report = _rig(free, tmp_path, pushes=((12, doc),), setpoints=((20, 1.5),), zenoh=(None, None))
    print("changes:", report["changes"])
    assert report["processes"] == 3 and report["samples_recorded"] == STEPS
    assert [(c["kind"], c["ok"], c["applied_at"]) for c in report["changes"]] == [("gainset", True, 12),
                                                                                   ("setpoint", True, 20)]
    assert report["version"][11] == 1 and report["version"][12] == 2
    assert report["exact"] is True and report["max_du_counts"] == 0, report
