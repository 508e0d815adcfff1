"""The plant's I/O node and plant-sim (plant_sim.node, plant_sim.cli) on python-can's virtual bus."""
import ast
import json
import pathlib
import threading
import time
import uuid

import can
import pytest

from contract import frames as fr
from contract import gainset
from local_unit.node import run as run_unit
from local_unit.unit import Unit
from loophelpers import ADC, DAC, A, B, C, paper_doc, paper_gainset
from plant_sim import cli
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO
from supervisor.intsim import simulate_integer

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _bus(channel):
    return can.Bus(interface="virtual", channel=channel)


class FakeTime:
    """A clock that moves only when told to."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class QuietBus:
    """The plant's bus under a fake clock: time passes only while the plant has nothing to wait for.

    While a DAC of the open sample is still due from a node that answers, ``recv`` waits (really, up to 5 s) for a frame;
    otherwise, and whenever no frame came, the fake clock advances by the requested timeout.
    So the real-time schedule is exact and independent of the machine's load.
    """

    def __init__(self, bus, clock, answering):
        self.bus, self.clock, self.answering, self.pn = bus, clock, set(answering), None

    def send(self, msg, timeout=None):
        self.bus.send(msg, timeout)

    def recv(self, timeout):
        busy = self.pn.sample is not None and not self.answering <= set(self.pn._got)
        msg = self.bus.recv(5.0 if busy else 0.0)
        if msg is None:
            self.clock.t += timeout
        return msg

    def shutdown(self):
        self.bus.shutdown()


def run_loops(designs: dict, steps: int, setpoint=1.0, period=None, extra_plants=(), **plant_kw):
    """Units (threads) for {node: design} and one plant node on one virtual bus; returns (plant node, units).

    With ``period`` the plant runs in real time by a :class:`FakeTime` clock; ``extra_plants``
    are node ids with a plant but no unit.
    """
    channel = f"plant-{uuid.uuid4().hex}"
    stop = threading.Event()
    units = {n: Unit(paper_gainset(d, node=n), setpoint=setpoint) for n, d in designs.items()}
    buses = {n: _bus(channel) for n in units}
    clock = FakeTime()
    pbus = QuietBus(_bus(channel), clock, units) if period else _bus(channel)
    plants = {n: PlantIO(LinearPlant(A, B, C), ADC, DAC, **plant_kw) for n in [*units, *extra_plants]}
    pn = PlantNode(pbus, plants, clock=clock if period else time.monotonic)
    pbus.pn = pn
    threads = [threading.Thread(target=run_unit, args=(buses[n], u), kwargs=dict(stop=stop, max_samples=steps))
               for n, u in units.items()]
    for t in threads:
        t.start()
    try:
        if period:
            pn.realtime(steps, period)
        else:
            pn.lockstep(steps)
    finally:
        stop.set()
        for t in threads:
            t.join(5)
        for b in [pbus, *buses.values()]:
            b.shutdown()
    return pn, units


def _reference(design, steps, node=1, **kw):
    return simulate_integer(paper_gainset(design, node=node), A, B, C, ADC, DAC, steps, setpoint=1.0, **kw)


@pytest.mark.parametrize("design", ["r1", "r02"])
def test_lockstep_trace_equals_simulate_integer_for_the_papers_designs(design):
    pn, _ = run_loops({1: design}, 60)
    ref = _reference(design, 60)
    assert [dac for _, _, dac in pn.trace[1]] == ref["dac"].tolist()
    assert [adc for _, adc, _ in pn.trace[1]] == ref["adc"].tolist()
    assert pn.stats["missing"] == pn.stats["late"] == 0


def test_four_loops_on_one_bus_are_each_exact():
    designs = {1: "r1", 2: "r02", 3: "r1", 4: "r02"}
    pn, units = run_loops(designs, 40)
    for n, d in designs.items():
        assert [dac for _, _, dac in pn.trace[n]] == _reference(d, 40, node=n)["dac"].tolist()
        assert sum(units[n].faults.values()) == 0
    assert pn.stats["missing"] == 0


def test_real_time_equals_lockstep_when_no_frame_is_late():
    rt, _ = run_loops({1: "r1", 2: "r02"}, 30, period=0.5)
    ls, _ = run_loops({1: "r1", 2: "r02"}, 30)
    assert rt.stats["late"] == rt.stats["missing"] == 0 and rt.stats["samples"] == 30
    assert rt.clock() == pytest.approx(30 * 0.5)
    assert rt.trace == ls.trace


def test_real_time_holds_and_counts_a_node_whose_dac_never_comes():
    rt, _ = run_loops({1: "r1"}, 10, period=0.5, extra_plants=(2,))
    assert rt.stats["missing"] == 10
    assert [dac for _, _, dac in rt.trace[2]] == [DAC.zero] * 10
    assert [dac for _, _, dac in rt.trace[1]] == _reference("r1", 10)["dac"].tolist()


def test_noise_and_disturbance_match_simulate_integer():
    pn, _ = run_loops({1: "r1"}, 30, noise_std=0.02, seed=5, disturbance=[(10, 0.3)])
    ref = _reference("r1", 30, noise_std=0.02, seed=5, disturbance=[(10, 0.3)])
    assert [dac for _, _, dac in pn.trace[1]] == ref["dac"].tolist()


@pytest.fixture
def pair():
    channel = f"plant-{uuid.uuid4().hex}"
    a, b = _bus(channel), _bus(channel)
    pn = PlantNode(a, {1: PlantIO(LinearPlant(A, B, C), ADC, DAC)})
    yield pn, b
    a.shutdown()
    b.shutdown()


def _dac_msg(value, sample, counter):
    i, d = fr.encode(fr.Dac(node=1, value=value, sample=sample, counter=counter))
    return can.Message(arbitration_id=i, data=d, is_extended_id=False)


def test_missing_dac_holds_the_previous_value_and_is_counted(pair):
    pn, _ = pair
    pn.open(0)
    pn.on_message(_dac_msg(2500, 0, 0))
    pn.close()
    pn.open(1)
    pn.close()
    assert [dac for _, _, dac in pn.trace[1]] == [2500, 2500]
    assert pn.stats["missing"] == 1


def test_a_dac_after_its_sample_closed_is_late(pair):
    pn, _ = pair
    pn.open(0)
    pn.close()
    pn.open(1)
    pn.on_message(_dac_msg(2500, 0, 0))
    assert pn.stats["late"] == 1 and not pn.complete


def test_a_dac_with_a_bad_crc_is_counted_not_applied(pair):
    pn, _ = pair
    pn.open(0)
    msg = _dac_msg(2500, 0, 0)
    msg.data[0] ^= 0xFF
    pn.on_message(msg)
    pn.close()
    assert pn.stats["bad_frame"] == 1 and pn.trace[1][0][2] == DAC.zero


def test_sync_first_then_adc_counters_increment_mod_16(pair):
    pn, peer = pair
    for l in range(20):
        pn.open(l)
        pn.close()
    msgs = []
    while (m := peer.recv(0)) is not None:
        msgs.append(m)
    assert [m.arbitration_id for m in msgs[:2]] == [fr.SYNC_ID, fr.ADC_BASE + 1]
    adcs = [fr.decode(m.arbitration_id, m.data) for m in msgs if m.arbitration_id == fr.ADC_BASE + 1]
    assert [a.counter for a in adcs] == [l & 0x0F for l in range(20)]
    assert [a.sample for a in adcs] == list(range(20))


def test_each_adc_frame_reports_the_dac_the_plant_applies_from_the_zero_count_on(pair):
    pn, peer = pair
    for l, value in enumerate([2500, None, 1800]):     # DAC(1) never comes: 2500 stays applied
        pn.open(l)
        if value is not None:
            pn.on_message(_dac_msg(value, l, l))
        pn.close()
    pn.open(3)
    adcs = [fr.decode(m.arbitration_id, m.data) for m in iter(lambda: peer.recv(0), None)
            if m.arbitration_id == fr.ADC_BASE + 1]
    assert [a.applied for a in adcs] == [DAC.zero, 2500, 2500, 1800]


def test_a_unit_restarted_mid_run_resumes_from_the_dac_the_plant_applies():
    channel = f"plant-{uuid.uuid4().hex}"
    pbus = _bus(channel)
    pn = PlantNode(pbus, {1: PlantIO(LinearPlant(A, B, C), ADC, DAC)})
    try:
        for first, steps in ((0, 40), (40, 20)):            # the unit is killed after 40 samples, then restarted
            stop, ubus = threading.Event(), _bus(channel)
            unit = Unit(paper_gainset("r1"), setpoint=1.0)
            t = threading.Thread(target=run_unit, args=(ubus, unit), kwargs=dict(stop=stop, max_samples=steps))
            t.start()
            pn.lockstep(steps, first=first)
            stop.set()
            t.join(5)
            ubus.shutdown()
    finally:
        pbus.shutdown()
    dacs = [dac for _, _, dac in pn.trace[1]]
    # the restarted unit's DAC counter starts over: the plant's E2E check refuses its first frame once (held)
    assert (pn.stats["bad_frame"], pn.stats["missing"], unit.last_sample) == (1, 1, 59) and dacs[40] == dacs[39]
    assert max(abs(d - dacs[39]) for d in dacs[40:]) <= 2      # settled before: no bump after the restart


def test_follow_mode_takes_sync_from_another_producer():
    channel = f"plant-{uuid.uuid4().hex}"
    stop = threading.Event()
    unit = Unit(paper_gainset("r1"), setpoint=1.0)
    ubus, pbus, sbus = _bus(channel), _bus(channel), _bus(channel)
    pn = PlantNode(pbus, {1: PlantIO(LinearPlant(A, B, C), ADC, DAC)})
    threads = [threading.Thread(target=run_unit, args=(ubus, unit), kwargs=dict(stop=stop)),
               threading.Thread(target=pn.follow, args=(25,), kwargs=dict(stop=stop))]
    for t in threads:
        t.start()
    try:
        for l in range(25):
            i, d = fr.encode(fr.Sync(sample=l))
            sbus.send(can.Message(arbitration_id=i, data=d, is_extended_id=False))
            while not ((m := sbus.recv(2.0)) is not None and m.arbitration_id == 0x301):
                assert m is not None, f"no DAC for sample {l}"
    finally:
        threads[1].join(5)
        stop.set()
        threads[0].join(5)
        for b in (ubus, pbus, sbus):
            b.shutdown()
    assert [dac for _, _, dac in pn.trace[1]] == _reference("r1", 25)["dac"].tolist()


def _write(tmp_path, doc, name="gs.json"):
    path = tmp_path / name
    path.write_text(gainset.dumps(doc))
    return str(path)


def test_plant_sim_cli_runs_lockstep_against_a_unit_and_prints_a_summary(tmp_path, capsys):
    channel = f"plant-{uuid.uuid4().hex}"
    stop = threading.Event()
    units = {n: Unit(paper_gainset("r1", node=n), setpoint=1.0) for n in (1, 2)}
    buses = {n: _bus(channel) for n in units}
    threads = [threading.Thread(target=run_unit, args=(buses[n], u), kwargs=dict(stop=stop, max_samples=30))
               for n, u in units.items()]
    for t in threads:
        t.start()
    try:
        rc = cli.main(["--gainset", _write(tmp_path, paper_doc("r1")), "--nodes", "1,2", "--steps", "30",
                       "--noise", "0.01", "--seed", "2", "--disturbance", "12:0.25", "-i", "virtual", "-c", channel])
    finally:
        stop.set()
        for t in threads:
            t.join(5)
        for b in buses.values():
            b.shutdown()
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["plant_sim"]
    assert summary["mode"] == "lockstep" and summary["nodes"] == [1, 2] and summary["stats"]["missing"] == 0
    ref = _reference("r1", 30, noise_std=0.01, seed=2, disturbance=[(12, 0.25)])
    for u in units.values():
        assert [r.dac for r in u.records] == ref["dac"].tolist()


def test_plant_sim_cli_names_a_gain_set_without_a_model(tmp_path, capsys):
    doc = paper_doc("r1")
    doc["design"] = {}
    path = _write(tmp_path, gainset.seal(doc))
    assert cli.main(["--gainset", path, "-i", "virtual", "-c", "x"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and path in err and "expected design.plant_model or design.model" in err
    assert err.count("\n") == 1


def test_plant_sim_cli_rejects_a_bad_disturbance(tmp_path, capsys):
    assert cli.main(["--gainset", _write(tmp_path, paper_doc("r1")), "--disturbance", "ten"]) == 2
    assert "expected SAMPLE:VALUE (e.g. 20:0.5), found 'ten'" in capsys.readouterr().err


def test_plant_sim_cli_rejects_a_corrupt_gain_file(tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    assert cli.main(["--gainset", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "expected a JSON object" in err


def test_plant_sim_cli_needs_one_node_per_gain_set(tmp_path, capsys):
    a, b = _write(tmp_path, paper_doc("r1", node=1), "a.json"), _write(tmp_path, paper_doc("r1", node=2), "b.json")
    assert cli.main(["--gainset", a, "--gainset", b, "--nodes", "1,2,3"]) == 2
    assert "--nodes: expected 2 ids (one per --gainset), found 3" in capsys.readouterr().err


def test_plant_sim_never_imports_the_supervisor():
    for path in (ROOT / "plant_sim").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n.split(".")[0] == "supervisor" for n in names), f"{path.name} imports {names}"
