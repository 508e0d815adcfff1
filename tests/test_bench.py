"""``supervisor bench`` (supervisor.cli.bench, running supervisor.rig) natively: in-process buses, one process."""
import csv
import json
import os
import threading
import time

import pytest

from supervisor import rig
from supervisor.cli import main as supervisor_main

NO_VCAN = not os.path.exists("/sys/class/net/vcan0")
# the keys of the report before --loops, timing and the bus load came: kept, with the same meaning
KEYS_BEFORE = {"bus", "processes", "node", "steps", "mode", "period_s", "changes", "y0", "version", "y", "u",
               "faulty_samples", "samples_recorded", "exact", "max_du_counts", "metrics", "faults", "plant"}


def _bench_json(capsys, *flags):
    rc = supervisor_main(["bench", "--json", "--version", "1", *flags])
    out = capsys.readouterr()
    return rc, json.loads(out.out), out.err


@pytest.mark.parametrize("bus", [[] if NO_VCAN else ["-i", "vbus"], ["-i", "virtual"]], ids=["default", "virtual"])
@pytest.mark.parametrize("disk", [["--r", "1", "--alpha", "0"], ["--r", "0.2", "--alpha", "0.8"]],
                         ids=["r1-alpha0", "r0.2-alpha0.8"])
def test_bench_on_an_in_process_bus_is_exact_for_the_papers_designs(capsys, disk, bus):
    rc, report, err = _bench_json(capsys, *disk, "--steps", "40", *bus)
    assert rc == 0
    assert report["exact"] is True and report["max_du_counts"] == 0 and report["first_difference"] is None
    assert report["processes"] == 1 and report["bus"]["interface"] == (bus[1] if bus else "vbus")
    assert len(report["y"]) == len(report["u"]) == 40 and report["samples_recorded"] == 40
    assert sum(report["faults"].values()) == 0
    assert {"rise_time_s", "settling_time_s", "overshoot_pct"} <= set(report["metrics"])
    if not bus:
        assert rig.NO_VCAN in err


def test_loops_1_is_todays_bench_with_the_same_keys_and_results(capsys):
    from supervisor.intsim import simulate_integer
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec
    flags = ["--r", "0.2", "--alpha", "0.8", "--steps", "30", "-i", "vbus"]
    _, plain, _ = _bench_json(capsys, *flags)
    rc, one, _ = _bench_json(capsys, *flags, "--loops", "1")
    assert rc == 0 and KEYS_BEFORE <= set(one) and KEYS_BEFORE <= set(plain)
    for k in KEYS_BEFORE - {"bus"}:
        assert one[k] == plain[k], k
    res = build(DesignSpec(r=0.2, alpha=0.8, version=1))
    sim = simulate_integer(res.gainset, res.plant.A, res.plant.B, res.plant.C, res.adc, res.dac, 30)
    assert one["u"] == [res.dac.to_value(int(c)) for c in sim["dac"]] and one["version"] == [1] * 30
    assert [lp["node"] for lp in one["loops"]] == [1] and one["aggregate"]["loops"] == 1


def test_loops_n_runs_nodes_1_to_n_on_one_plant_node_each_exact(capsys):
    rc, report, _ = _bench_json(capsys, "--steps", "25", "-i", "vbus", "--loops", "5", "--no-zenoh")
    assert rc == 0 and report["exact"] is True
    assert [(lp["node"], lp["exact"], lp["max_du_counts"]) for lp in report["loops"]] == [(n, True, 0) for n in range(1, 6)]
    assert all(set(lp) >= {"node", "exact", "max_du_counts", "metrics", "faults"} for lp in report["loops"])
    assert report["plant"]["samples"] == 25 and report["plant"]["missing"] == 0
    assert report["aggregate"]["loop_samples_per_s"] > 0 and report["timing"]["loop_samples"] == 125


def test_the_bus_load_is_in_the_report_at_the_models_period_in_lockstep_and_the_run_period_in_real_time(capsys):
    # the paper's model samples at 1 s: SYNC 75 + ADC 135 + DAC 135 + a heartbeat 65 bits per second
    rc, report, _ = _bench_json(capsys, "--steps", "5", "-i", "vbus", "--no-zenoh", "--bitrate", "250000")
    assert rc == 0 and report["bus_load"]["bitrate"] == 250000 and report["bus_load"]["period_s"] == 1.0
    assert report["bus_load"]["bits_per_sample"] == pytest.approx(410.0)
    assert report["bus_load"]["load_pct"] == pytest.approx(100 * 410 / 250000)
    rc, report, _ = _bench_json(capsys, "--steps", "5", "-i", "vbus", "--no-zenoh", "--period", "0.01")
    assert report["bus_load"]["period_s"] == 0.01 and report["bus_load"]["bits_per_sample"] == pytest.approx(345.65)


def test_bench_refuses_a_bus_above_100_percent_before_running(capsys):
    # 16 loops at 1 ms on 125 kbit/s: 75 + 16 x (270 + 0.065) = 4396 bits in 125 bit times, 3516.8 %
    t0 = time.monotonic()
    assert supervisor_main(["bench", "--loops", "16", "--period", "0.001", "--bitrate", "125000"]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(errors) == 1 and errors[0].startswith("error: bus load 3516.8 %") and "expected at most 100 %" in errors[0]
    assert time.monotonic() - t0 < 30


def test_bench_warns_above_70_percent(capsys):
    # 16 loops at 10 ms on 500 kbit/s: 88.1 % (tests/test_busload.py)
    rc, report, err = _bench_json(capsys, "--loops", "16", "--period", "0.01", "--steps", "3", "-i", "vbus",
                                  "--no-zenoh")
    assert "warning: bus load 88.1 %" in err and report["bus_load"]["load_pct"] == pytest.approx(88.108)


def test_real_time_timing_counts_every_dac_later_than_the_deadline(capsys):
    rc, report, _ = _bench_json(capsys, "--steps", "10", "--period", "0.02", "-i", "vbus", "--no-zenoh", "--loops",
                                "2", "--deadline", "1e-9")
    t = report["timing"]
    assert t["deadline_misses"] == 20 and t["deadline_s"] == 1e-9 and t["loop_samples"] == 20
    assert t["sync_period_s"]["p50"] == pytest.approx(0.02, rel=0.5) and t["response_s"]["max"] > 1e-9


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
    assert "timing: SYNC period p50 " in out and "bus load 0.1 % of 500000 bit/s (1 loop(s)" in out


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


def test_a_push_and_a_set_point_from_another_shell_are_listed_and_the_trace_is_still_exact(capsys, tmp_path):
    # another supervisor changes node 1 mid-run: the bench reads the versions off the DAC frames
    # (70000 does not fit the frame's 16 bits: widened by the ack), lists both changes with
    # their samples, simulates with them and exits 0
    from contract import gainset
    from fieldbus import keyfile
    from fieldbus.zenoh_session import open_session
    from supervisor import link
    doc = gainset.load(_disk_file(tmp_path, version=70000)).doc
    capsys.readouterr()
    done, seen = {}, {}

    def other_shell():
        with open_session() as s:
            while (link.query_state(s, 1, timeout_s=0.5).get(1) or {}).get("sample", -1) < 15:
                if "rc" in done:
                    return
                time.sleep(0.01)
            signed = gainset.seal(doc, keyfile.load_default())     # the key the bench made for its run
            seen["push"] = link.push(s, 1, signed, timeout_s=10)
            seen["setpoint"] = link.set_setpoint(s, 1, 1.25, timeout_s=10, key=keyfile.load_default())

    t = threading.Thread(target=other_shell, daemon=True)
    t.start()
    done["rc"] = supervisor_main(["bench", "--json", "--version", "1", "--steps", "120", "--period", "0.05",
                                  "-i", "vbus"])
    t.join(20)
    report = json.loads(capsys.readouterr().out)
    assert seen["push"]["ok"] and seen["setpoint"]["ok"], seen
    at, y0_at = seen["push"]["sample"], seen["setpoint"]["sample"]
    ext = [(c["kind"], c["applied_at"], c["external"]) for c in report["changes"]]
    assert ext == [("gainset", at, True), ("setpoint", y0_at, True)]
    assert report["version"][at - 1] == 1 and report["version"][at] == 70000 and report["version"][-1] == 70000
    assert report["y0"][y0_at - 1] == 1.0 and report["y0"][y0_at] == 1.25
    assert report["exact"] is True and done["rc"] == 0, (report["first_difference"], report["faults"], report["timing"])
