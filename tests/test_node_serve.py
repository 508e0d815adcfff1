"""One thread serving several units on one bus (local_unit.node.serve, the rig's dispatcher mode).

Frames are queued on python-can's virtual bus before the call, so ``serve`` runs in the test's
thread and returns once every unit closed its samples; the clock is a fake that never moves
(no deadline, no heartbeat after the first).
"""
import threading
import uuid

import can
import pytest

from contract import frames as fr
from fieldbus.can_bus import open_bus
from local_unit.node import serve
from local_unit.unit import Unit
from loophelpers import ADC, DAC, A, B, C, paper_gainset
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO
from planthelpers import integer_reference


class SpyUnit(Unit):
    """A unit noting the identifier of every frame its node gives it."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.seen = []

    def on_frame(self, arbitration_id, data):
        self.seen.append(arbitration_id)
        return super().on_frame(arbitration_id, data)


def _units(*nodes):
    return [SpyUnit(paper_gainset("r1", node=n), setpoint=1.0) for n in nodes]


def _send(bus, *frames):
    for frame in frames:
        i, d = fr.encode(frame)
        bus.send(can.Message(arbitration_id=i, data=d, is_extended_id=False))


def _dacs(bus):
    out = []
    while (m := bus.recv(0)) is not None:
        if fr.DAC_BASE < m.arbitration_id <= fr.DAC_BASE + fr.NODE_MAX:
            out.append((m.arbitration_id - fr.DAC_BASE, fr.decode(m.arbitration_id, bytes(m.data)).sample))
    return out


def _clock():
    return 100.0


def test_sync_goes_to_every_unit_and_an_adc_only_to_its_own_node(buses):
    units_bus, peer = buses
    u1, u2 = _units(1, 2)
    _send(peer, fr.Sync(sample=0), fr.Adc(node=2, value=2000, sample=0), fr.Adc(node=1, value=2000, sample=0))
    nodes = serve(units_bus, [u1, u2], clock=_clock, stop=threading.Event(), max_samples=1, filters=False)
    assert u1.seen == [fr.SYNC_ID, fr.ADC_BASE + 1] and u2.seen == [fr.SYNC_ID, fr.ADC_BASE + 2]
    assert sorted(_dacs(peer)) == [(1, 0), (2, 0)]
    assert [n.samples for n in nodes] == [1, 1] and u1.fault_counts() == u2.fault_counts() == {}


def test_a_unit_that_closed_its_samples_takes_no_more_frames(buses):
    units_bus, peer = buses
    u1, u2 = _units(1, 2)
    repeat = fr.Adc(node=1, value=2000, sample=0)        # a repeat: a unit still taking frames counts it
    _send(peer, fr.Sync(sample=0), fr.Adc(node=1, value=2000, sample=0), repeat, fr.Adc(node=2, value=2000, sample=0))
    serve(units_bus, [u1, u2], clock=_clock, stop=threading.Event(), max_samples=1, filters=False)
    assert u1.seen == [fr.SYNC_ID, fr.ADC_BASE + 1] and u1.fault_counts() == {}
    assert _dacs(peer) == [(1, 0), (2, 0)]


def test_an_error_frame_is_counted_by_every_served_unit(buses):
    units_bus, peer = buses
    u1, u2 = _units(1, 2)
    peer.send(can.Message(is_error_frame=True, arbitration_id=0, data=b""))
    _send(peer, fr.Sync(sample=0), fr.Adc(node=1, value=2000, sample=0), fr.Adc(node=2, value=2000, sample=0))
    serve(units_bus, [u1, u2], clock=_clock, stop=threading.Event(), max_samples=1, filters=False)
    assert u1.fault_counts() == u2.fault_counts() == {"bus_error": 1}


def test_the_bus_gets_sync_and_the_adc_id_of_every_served_unit_as_filters(buses):
    units_bus, peer = buses
    _send(peer, fr.Sync(sample=0), fr.Adc(node=1, value=2000, sample=0), fr.Adc(node=3, value=2000, sample=0))
    serve(units_bus, _units(1, 3), clock=_clock, stop=threading.Event(), max_samples=1)
    assert sorted(f["can_id"] for f in units_bus.filters) == [fr.SYNC_ID, fr.ADC_BASE + 1, fr.ADC_BASE + 3]


def test_two_units_of_one_node_id_are_refused(buses):
    with pytest.raises(ValueError, match=r"serve: expected one unit per node id, found node ids \[2, 2\]"):
        serve(buses[0], _units(2, 2), clock=_clock, stop=threading.Event())


def test_three_loops_served_by_one_thread_each_equal_their_own_integer_simulation():
    channel, steps, designs = f"test-serve-{uuid.uuid4().hex}", 40, {1: "r1", 2: "r02", 3: "r1"}
    stop = threading.Event()
    with open_bus("vbus", channel) as ubus, open_bus("vbus", channel) as pbus:
        units = [Unit(paper_gainset(d, node=n), setpoint=1.0) for n, d in designs.items()]
        t = threading.Thread(target=serve, args=(ubus, units), kwargs=dict(stop=stop, max_samples=steps))
        t.start()
        try:
            pn = PlantNode(pbus, {n: PlantIO(LinearPlant(A, B, C), ADC, DAC) for n in designs})
            pn.lockstep(steps)
        finally:
            stop.set()
            t.join(5)
    for n, d in designs.items():
        assert [dac for _, _, dac in pn.trace[n]] == integer_reference(d, steps, node=n)["dac"].tolist()
    assert pn.stats["missing"] == 0 and all(u.fault_counts() == {} for u in units)
