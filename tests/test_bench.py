"""``supervisor bench`` (supervisor.cli.bench, running supervisor.rig) natively: the virtual bus, one process."""
import csv
import json
import os

import pytest

from supervisor import rig
from supervisor.cli import main as supervisor_main

NO_VCAN = not os.path.exists("/sys/class/net/vcan0")


def _bench_json(capsys, *flags):
    rc = supervisor_main(["bench", "--json", "--version", "1", *flags])
    out = capsys.readouterr()
    return rc, json.loads(out.out), out.err


@pytest.mark.parametrize("disk", [["--r", "1", "--alpha", "0"], ["--r", "0.2", "--alpha", "0.8"]],
                         ids=["r1-alpha0", "r0.2-alpha0.8"])
def test_bench_on_the_virtual_bus_is_exact_for_the_papers_designs(capsys, disk):
    rc, report, err = _bench_json(capsys, *disk, "--steps", "40", *([] if NO_VCAN else ["-i", "virtual"]))
    assert rc == 0
    assert report["exact"] is True and report["max_du_counts"] == 0
    assert report["processes"] == 1 and report["bus"]["interface"] == "virtual"
    assert len(report["y"]) == len(report["u"]) == 40 and report["samples_recorded"] == 40
    assert sum(report["faults"].values()) == 0
    assert {"rise_time_s", "settling_time_s", "overshoot_pct"} <= set(report["metrics"])
    if NO_VCAN:
        assert rig.NO_VCAN in err


def test_bench_writes_the_trace_csv(capsys, tmp_path):
    path = tmp_path / "trace.csv"
    rc, report, _ = _bench_json(capsys, "--steps", "12", "-i", "virtual", "--trace", str(path))
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["sample", "y0", "y", "u", "faults"] and len(rows) == 13
    assert [float(r[3]) for r in rows[1:]] == pytest.approx(report["u"])


def test_bench_logs_the_bus(capsys, tmp_path):
    path = tmp_path / "bus.log"
    _bench_json(capsys, "--steps", "5", "-i", "virtual", "--log", str(path))
    text = path.read_text()
    assert " 281#" in text and " 301#" in text and " 080#" in text


def test_bench_prints_a_text_summary_without_json(capsys):
    assert supervisor_main(["bench", "--steps", "10", "--version", "1", "-i", "virtual"]) == 0
    out = capsys.readouterr().out
    assert "exact vs simulate_integer: True" in out and "1 process(es) on virtual" in out


def test_bench_rejects_zero_steps(capsys):
    assert supervisor_main(["bench", "--steps", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: rig: steps: expected an integer >= 1, found 0") and err.count("\n") == 1


def test_bench_exit_status_is_one_line_error_for_a_bad_bus(capsys):
    assert supervisor_main(["bench", "--steps", "3", "-i", "udp_multicast", "-c", "239.0.0.1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: bus: interface 'udp_multicast' is refused") and err.count("\n") == 1


def _disk_file(tmp_path, version=50):
    path = tmp_path / "disk.json"
    rc = supervisor_main(["design", "--r", "0.2", "--alpha", "0.8", "--version", str(version), "-o", str(path)])
    assert rc == 0
    return str(path)


@pytest.mark.parametrize("mode", [[], ["--period", "0.1"]], ids=["lockstep", "realtime"])
def test_push_at_switches_at_exactly_that_sample_without_a_bump(capsys, tmp_path, mode):
    disk = _disk_file(tmp_path)
    capsys.readouterr()
    rc, report, _ = _bench_json(capsys, "--steps", "30", "-i", "virtual", "--push-at", "12", disk,
                                "--setpoint-at", "18", "1.5", *mode)
    assert rc == 0, report
    # the bus trace equals the integer simulation of the switched schedule, sample for sample
    assert report["exact"] is True and report["max_du_counts"] == 0
    changes = {c["kind"]: c for c in report["changes"]}
    assert changes["gainset"]["ok"] and changes["gainset"]["applied_at"] == 12 and changes["gainset"]["version"] == 50
    assert changes["setpoint"]["ok"] and changes["setpoint"]["applied_at"] == 18
    assert report["version"][11] == 1 and report["version"][12] == 50
    assert report["y0"][17] == 1.0 and report["y0"][18] == 1.5
    # no bump: the step at the switch is no larger than the loop's own recent increments
    u = report["u"]
    assert abs(u[12] - u[11]) <= max(abs(u[i] - u[i - 1]) for i in range(4, 12)) + 1e-9


def test_push_at_a_set_that_is_not_newer_is_refused_before_the_run(capsys, tmp_path):
    disk = _disk_file(tmp_path, version=1)
    capsys.readouterr()
    rc = supervisor_main(["bench", "--steps", "5", "-i", "virtual", "--version", "3", "--push-at", "2", disk])
    err = capsys.readouterr().err
    assert rc == 2 and "error: " in err and "not newer than the active version 3" in err


def test_push_at_needs_the_zenoh_link(capsys, tmp_path):
    disk = _disk_file(tmp_path)
    capsys.readouterr()
    rc = supervisor_main(["bench", "--steps", "5", "-i", "virtual", "--no-zenoh", "--push-at", "2", disk])
    assert rc == 2 and "need the Zenoh link" in capsys.readouterr().err
