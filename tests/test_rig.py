"""supervisor.rig (and rig_nodes): the run config, the bus choice, the runners, the trace check."""
import csv
import dataclasses
import os
import subprocess
import sys
import uuid

import pytest

import loophelpers
from supervisor import rig, rig_nodes


def _virtual(steps=10, **kw):
    return rig.RigConfig(steps=steps, bus=("virtual", f"test-rig-{uuid.uuid4().hex}"), zenoh=None, **kw)


def test_choose_bus_defaults():
    iface, channel = rig.choose_bus(None, None)
    if os.path.exists("/sys/class/net/vcan0"):
        assert (iface, channel) == ("socketcan", "vcan0")
    else:
        assert iface == "vbus" and channel.startswith("rig-") and channel != rig.choose_bus(None, None)[1]
    assert rig.choose_bus("socketcan", None) == ("socketcan", "vcan0")
    assert rig.choose_bus("virtual", "x") == ("virtual", "x")
    assert rig.choose_bus(None, "can1") == ("socketcan", "can1")


@pytest.mark.parametrize("kwargs, match", [
    ({"steps": 0}, "rig: steps: expected an integer >= 1, found 0"),
    ({"steps": 2.0}, "rig: steps: expected an integer >= 1, found 2.0"),
    ({"steps": 5, "zenoh": None, "setpoints": [(3, 1.5)]}, "need the Zenoh link"),
    ({"steps": 5, "zenoh": None, "pushes": [(3, {})]}, "need the Zenoh link"),
    ({"steps": 5, "period_s": -1.0}, r"rig: period: expected seconds > 0, found -1\.0"),
    ({"steps": 5, "period_s": float("nan")}, "rig: period: expected seconds > 0, found nan"),
    ({"steps": 5, "period_s": float("inf")}, "rig: period: expected seconds > 0, found inf"),
    ({"steps": 5, "timeout_s": 0.0}, r"rig: timeout: expected seconds > 0, found 0\.0"),
    ({"steps": 5, "response_deadline_s": -0.1}, r"rig: deadline: expected seconds > 0, found -0\.1"),
    ({"steps": 5, "loops": 0}, r"rig: loops: expected an integer 1\.\.127, found 0"),
    ({"steps": 5, "loops": 128}, r"rig: loops: expected an integer 1\.\.127, found 128"),
    ({"steps": 5, "rt_priority": 100}, r"rig: real-time priority: expected an integer 1\.\.99, found 100"),
])
def test_a_bad_run_config_is_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        rig.RigConfig(bus=("virtual", "x"), **kwargs)


def test_a_period_of_zero_means_lockstep():
    assert rig.RigConfig(steps=5, bus=("vbus", "x"), period_s=0).period_s is None


def test_the_in_process_buses_always_run_in_process_and_the_deadline_follows_the_run():
    assert rig.RigConfig(steps=1, bus=("vbus", "x")).in_process
    cfg = rig.RigConfig(steps=100, bus=("virtual", "x"))
    assert cfg.in_process and cfg.deadline_s == 60.0
    sock = dataclasses.replace(cfg, bus=("socketcan", "vcan0"), period_s=0.5)
    assert not sock.in_process and sock.deadline_s == 250.0
    assert dataclasses.replace(sock, inprocess=True).in_process
    assert dataclasses.replace(sock, timeout_s=3.0).deadline_s == 3.0
    assert rig.bus_note(cfg, True) == rig.NO_VCAN and rig.bus_note(cfg, False) == rig.VIRTUAL_IN_PROCESS
    assert "separate processes" in rig.bus_note(sock, True)


def test_run_on_the_virtual_bus_is_exact_and_writes_the_trace(paper_disk, tmp_path):
    report = rig.run(paper_disk, _virtual(steps=15))
    assert report["exact"] is True and report["max_du_counts"] == 0 and report["processes"] == 1
    assert report["samples_recorded"] == 15 and report["mode"] == "lockstep" and report["changes"] == []
    assert sum(report["faults"].values()) == 0 and report["plant"]["samples"] == 15
    path = tmp_path / "trace.csv"
    rig.write_trace(path, report)
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["sample", "y0", "y", "u", "faults"] and len(rows) == 16
    assert [float(r[3]) for r in rows[1:]] == pytest.approx(report["u"])


def test_two_loops_in_process_share_one_plant_node_and_each_is_exact():
    sets = {1: loophelpers.paper_gainset("r1", node=1), 2: loophelpers.paper_gainset("r02", node=2)}
    plants = {n: _plant() for n in sets}
    cfg = _virtual(steps=12)
    got = rig.run_inprocess(sets, plants, cfg)
    rec = got.recorder.finish()
    for n, gs in sets.items():
        out = rig.compare(rec, n, gs, _model(), loophelpers.ADC, loophelpers.DAC, cfg.steps, cfg.setpoint)
        assert out["exact"] is True and out["samples_recorded"] == 12, (n, out)
    assert set(got.faults) == {1, 2} and got.plant_stats["samples"] == 12
    # the two designs differ, so the two traces do too
    assert [rec.dac[1][l] for l in range(12)] != [rec.dac[2][l] for l in range(12)]


def _model():
    import types
    return types.SimpleNamespace(A=loophelpers.A, B=loophelpers.B, C=loophelpers.C)


def _plant():
    from plant_sim.plant import LinearPlant, PlantIO
    return PlantIO(LinearPlant(loophelpers.A, loophelpers.B, loophelpers.C), loophelpers.ADC, loophelpers.DAC)


def _filled_recorder(gs, steps):
    """A recorder holding the DAC and ADC counts the integer simulation says the bus must carry."""
    from supervisor.intsim import simulate_integer
    sim = simulate_integer(gs, loophelpers.A, loophelpers.B, loophelpers.C, loophelpers.ADC, loophelpers.DAC, steps)
    rec = rig.Recorder(None, [gs.node], steps)
    rec.dac[gs.node] = {l: (int(d), False) for l, d in enumerate(sim["dac"])}
    rec.dac_version[gs.node] = {l: gs.version & 0xFFFF for l in range(steps)}
    rec.adc[gs.node] = {l: int(a) for l, a in enumerate(sim["adc"])}
    return rec


def test_compare_finds_a_count_off_and_a_missing_sample():
    gs = loophelpers.paper_gainset("r1")
    args = (1, gs, _model(), loophelpers.ADC, loophelpers.DAC, 8, 1.0)
    rec = _filled_recorder(gs, 8)
    assert rig.compare(rec, *args)["exact"] is True
    value, _ = rec.dac[1][5]
    rec.dac[1][5] = (value + 1, True)
    out = rig.compare(rec, *args)
    assert out["exact"] is False and out["max_du_counts"] == 1 and out["faulty_samples"][4:6] == [0, 1]
    del rec.dac[1][3]
    out = rig.compare(rec, *args)
    assert out["samples_recorded"] == 7 and out["u"][3] is None and out["exact"] is False


def test_the_child_commands_parse_with_the_childrens_own_parsers(tmp_path):
    from local_unit.cli import build_parser as unit_parser
    from plant_sim.cli import build_parser as plant_parser
    from plant_sim.cli import build_plants
    paths = {}
    for n, design in ((3, "r1"), (4, "r02")):
        paths[n] = tmp_path / f"gs-{n}.json"
        paths[n].write_text(loophelpers.gainset.dumps(loophelpers.paper_doc(design, node=n)))
    cfg = rig.RigConfig(steps=7, bus=("socketcan", "vcan0"), setpoint=0.5, period_s=0.2, zenoh=(None, 7999))
    units, plant = rig_nodes._commands(paths, cfg)
    for n, cmd in units.items():
        a = unit_parser().parse_args(cmd[3:])
        assert (a.node, a.max_samples, a.setpoint, a.interface, a.channel) == (n, 7, 0.5, "socketcan", "vcan0")
        assert (a.zenoh_port, a.no_zenoh) == (7999, False)
    a = plant_parser().parse_args(plant[3:])
    assert (a.steps, a.period, a.interface) == (7, 0.2, "socketcan")
    assert sorted(build_plants(a)) == [3, 4]
    assert rig_nodes.zenoh_flags(None) == ["--no-zenoh"]


def test_stop_terminates_then_kills_a_child(monkeypatch):
    monkeypatch.setattr(rig_nodes, "STOP_TIMEOUT_S", 0.5)
    stubborn = subprocess.Popen([sys.executable, "-c", "import signal, time; signal.signal(signal.SIGTERM, "
                                 "signal.SIG_IGN); print('up', flush=True); time.sleep(60)"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert stubborn.stdout.readline().strip() == "up"
    rig_nodes._stop(stubborn)
    assert stubborn.returncode == -9


def test_run_processes_leaves_no_child_when_the_unit_never_shows_up(monkeypatch, tmp_path):
    # a local-unit child on python-can's virtual bus is invisible to this process: its heartbeat never comes
    started = []
    real_popen = subprocess.Popen

    def popen(*a, **kw):
        started.append(real_popen(*a, **kw))
        return started[-1]

    monkeypatch.setattr(rig_nodes, "START_TIMEOUT_S", 1.0)
    monkeypatch.setattr(rig_nodes.subprocess, "Popen", popen)
    path = tmp_path / "gs.json"
    path.write_text(loophelpers.gainset.dumps(loophelpers.paper_doc("r1")))
    with pytest.raises(RuntimeError, match=r"local-unit did not start \(node 1\)"):
        rig.run_processes({1: path}, rig.RigConfig(steps=5, bus=("virtual", "invisible"), zenoh=None))
    assert len(started) == 1 and started[0].poll() is not None


def _msg(frame, t):
    import can
    from contract import frames as fr
    i, d = fr.encode(frame)
    return can.Message(arbitration_id=i, data=d, is_extended_id=False, timestamp=t)


def test_the_recorder_extends_sample_numbers_past_16_bits_and_keeps_the_first_frame():
    from contract import frames as fr
    rec = rig.Recorder(None, [1], 3)
    for k, l in enumerate([65534, 65535, 65536, 65537]):
        rec.frames.append(_msg(fr.Dac(node=1, value=100 + k, sample=l & 0xFFFF, version=7), float(k)))
    rec.frames.append(_msg(fr.Dac(node=1, value=999, sample=65536 & 0xFFFF, version=7), 9.0))   # a repeat
    rec.frames.append(_msg(fr.Dac(node=2, value=5, sample=0), 0.5))                             # not recorded
    rec.finish()
    assert rec.dac[1] == {65534: (100, False), 65535: (101, False), 65536: (102, False), 65537: (103, False)}
    assert rec.dac_t[1][65536] == 2.0 and rec.dac_version[1][65537] == 7 and 2 not in rec.dac


def test_timing_from_bus_timestamps_counts_late_and_missing_dac_frames():
    # SYNC every 1 s; DAC(0) 0.2 s after its SYNC, DAC(1) 0.5 s after, DAC(2) after the nominal end
    # of its period (no SYNC(3)), DAC(3) never: 2 misses by the next SYNC, 3 with a 0.4 s deadline
    from supervisor.rig_check import timing
    rec = rig.Recorder(None, [1], 4)
    rec.sync_t = {0: 10.0, 1: 11.0, 2: 12.0, 3: 13.0}
    rec.dac_t[1] = {0: 10.2, 1: 11.5, 2: 13.1}
    t = timing(rec, [1], 3, period_s=1.0)
    assert t["deadline_misses"] == 1 and t["loop_samples"] == 3          # 13.1 comes after SYNC(3)
    assert t["sync_period_s"] == {"p50": pytest.approx(1.0), "p99": pytest.approx(1.0), "max": pytest.approx(1.0)}
    assert t["response_s"]["max"] == pytest.approx(1.1) and t["response_s"]["p50"] == pytest.approx(0.5)
    assert timing(rec, [1], 4, period_s=1.0)["deadline_misses"] == 2      # DAC(3) never came
    assert timing(rec, [1], 4, period_s=1.0, deadline_s=0.4)["deadline_misses"] == 3


def test_widen_finds_the_full_version_from_the_acked_schedule():
    from supervisor.rig_check import widen
    timeline = [(0, 1), (10, 70000)]
    assert widen(70000 & 0xFFFF, 12, timeline) == 70000 and widen(1, 12, timeline) == 1
    assert widen(1, 5, timeline) == 1 and widen(70000 & 0xFFFF, 5, timeline) == 70000
    assert widen(99, 5, timeline) is None and widen(None, 5, timeline) is None


def test_compare_names_a_version_the_acked_schedule_does_not_explain():
    gs = loophelpers.paper_gainset("r1")
    rec = _filled_recorder(gs, 8)
    rec.dac_version[1][5] = 2
    out = rig.compare(rec, 1, gs, _model(), loophelpers.ADC, loophelpers.DAC, 8, 1.0)
    assert out["exact"] is False and out["max_du_counts"] == 0 and out["version"][5] is None
    assert out["first_difference"] == "node 1 sample 5: the unit ran version unknown, the acked schedule says 1"


def test_retarget_keeps_a_set_for_its_node_and_reseals_one_for_another(paper_disk):
    doc = paper_disk.doc
    assert rig.retarget(doc, doc["node"]) is doc
    other = loophelpers.gainset.parse(rig.retarget(doc, 9))
    assert other.node == 9 and other.version == doc["version"]


def test_loops_past_node_127_are_refused(paper_disk):
    with pytest.raises(ValueError, match="rig: loops: 2 loops from node 127: expected node ids up to 127, found 128"):
        rig.nodes_of(dataclasses.replace(paper_disk, gainset=dataclasses.replace(paper_disk.gainset, node=127)),
                     _virtual(loops=2))


def test_three_loops_share_the_bus_and_each_is_checked_against_its_own_simulation(paper_disk):
    report = rig.run(paper_disk, rig.RigConfig(steps=20, bus=("vbus", f"test-rig-{uuid.uuid4().hex}"), loops=3))
    assert [lp["node"] for lp in report["loops"]] == [1, 2, 3]
    assert all(lp["exact"] and lp["max_du_counts"] == 0 and lp["samples_recorded"] == 20 for lp in report["loops"])
    assert report["exact"] is True and report["processes"] == 1 and report["plant"]["samples"] == 20
    assert report["aggregate"]["loops"] == 3 and report["aggregate"]["loop_samples_per_s"] > 0
    t = report["timing"]
    assert t["deadline_misses"] == 0 and t["loop_samples"] == 60 and t["threads"] == 4 and t["gc_frozen"]
    assert set(t["response_s"]) == {"p50", "p99", "max"} and t["response_s"]["p50"] > 0


def test_a_failure_before_the_plant_starts_propagates_as_itself_not_as_a_join_error():
    sets = {1: loophelpers.paper_gainset("r1", node=1)}

    def before():
        raise ValueError("staging refused")
    with pytest.raises(ValueError, match="staging refused"):
        rig.run_inprocess(sets, {1: _plant()}, _virtual(steps=5), before_plant=before)
