"""The plant's I/O node (plant_sim.node) with units on python-can's virtual bus.

Lockstep and real time against the integer reference, follow mode, a restarted unit;
plant_sim never imports the supervisor.
"""
import ast
import pathlib
import threading
import time
import uuid

import can
import pytest

from contract import frames as fr
from local_unit.node import run as run_unit
from local_unit.unit import Unit
from loophelpers import ADC, DAC, A, B, C, paper_gainset
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO
from planthelpers import integer_reference, virtual_bus

ROOT = pathlib.Path(__file__).resolve().parents[1]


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
    buses = {n: virtual_bus(channel) for n in units}
    clock = FakeTime()
    pbus = QuietBus(virtual_bus(channel), clock, units) if period else virtual_bus(channel)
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


@pytest.mark.parametrize("design", ["r1", "r02"])
def test_lockstep_trace_equals_simulate_integer_for_the_papers_designs(design):
    pn, _ = run_loops({1: design}, 60)
    ref = integer_reference(design, 60)
    assert [dac for _, _, dac in pn.trace[1]] == ref["dac"].tolist()
    assert [adc for _, adc, _ in pn.trace[1]] == ref["adc"].tolist()
    assert pn.stats["missing"] == pn.stats["late"] == 0


def test_four_loops_on_one_bus_are_each_exact():
    designs = {1: "r1", 2: "r02", 3: "r1", 4: "r02"}
    pn, units = run_loops(designs, 40)
    for n, d in designs.items():
        assert [dac for _, _, dac in pn.trace[n]] == integer_reference(d, 40, node=n)["dac"].tolist()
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
    assert [dac for _, _, dac in rt.trace[1]] == integer_reference("r1", 10)["dac"].tolist()


def test_noise_and_disturbance_match_simulate_integer():
    pn, _ = run_loops({1: "r1"}, 30, noise_std=0.02, seed=5, disturbance=[(10, 0.3)])
    ref = integer_reference("r1", 30, noise_std=0.02, seed=5, disturbance=[(10, 0.3)])
    assert [dac for _, _, dac in pn.trace[1]] == ref["dac"].tolist()


def test_a_unit_restarted_mid_run_resumes_from_the_dac_the_plant_applies():
    channel = f"plant-{uuid.uuid4().hex}"
    pbus = virtual_bus(channel)
    pn = PlantNode(pbus, {1: PlantIO(LinearPlant(A, B, C), ADC, DAC)})
    try:
        for first, steps in ((0, 40), (40, 20)):            # the unit is killed after 40 samples, then restarted
            stop, ubus = threading.Event(), virtual_bus(channel)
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
    ubus, pbus, sbus = virtual_bus(channel), virtual_bus(channel), virtual_bus(channel)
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
    assert [dac for _, _, dac in pn.trace[1]] == integer_reference("r1", 25)["dac"].tolist()


def test_plant_sim_never_imports_the_supervisor():
    for path in (ROOT / "plant_sim").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n.split(".")[0] == "supervisor" for n in names), f"{path.name} imports {names}"
