"""Acceptance filters: a unit sees only SYNC and its own ADC frame, the plant node only its DAC frames and SYNC.

Checked through the real entry points (``local_unit.node.run``, ``plant_sim.node.PlantNode``)
on python-can's ``virtual`` bus, on the project's ``vbus`` and, where it is up, on vcan0.
"""
import os
import threading
import uuid

import can
import pytest

from contract import frames as fr
from fieldbus.can_bus import open_bus
from local_unit.node import run, unit_filters
from local_unit.unit import Unit
from loophelpers import ADC, DAC, A, B, C, paper_gainset
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO

BUSES = ["virtual", "vbus"] + (["socketcan"] if os.path.exists("/sys/class/net/vcan0") else [])


def _cfg(iface):
    return (iface, "vcan0" if iface == "socketcan" else f"test-filters-{uuid.uuid4().hex}")


def _every_frame(nodes=(1, 2, 3), last_adc=None, sample=0):
    """One frame of every kind for every node (three loops' traffic); ADC(``last_adc``) comes last."""
    out = [fr.encode(fr.Sync(sample=sample))]
    for n in nodes:
        out += [fr.encode(fr.Dac(node=n, value=2000, sample=sample)), fr.encode(fr.Heartbeat(node=n)),
                fr.encode(fr.Emergency(node=n, code=fr.EMCY_SAFE_OUTPUT))]
        out += [] if n == last_adc else [fr.encode(fr.Adc(node=n, value=2000, sample=sample))]
    return out + ([fr.encode(fr.Adc(node=last_adc, value=2000, sample=sample))] if last_adc else [])


def _send_all(bus, frames):
    for arbitration_id, data in frames:
        bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))


class Received:
    """A bus as the node has it, noting the id of every frame its ``recv`` returns."""

    def __init__(self, bus):
        self.bus, self.ids = bus, []

    def recv(self, timeout=None):
        msg = self.bus.recv(timeout)
        if msg is not None:
            self.ids.append(msg.arbitration_id)
        return msg

    def __getattr__(self, name):
        return getattr(self.bus, name)


def test_unit_filters_name_sync_and_the_units_own_adc_id_only():
    assert unit_filters(5) == [{"can_id": 0x080, "can_mask": 0x7FF, "extended": False},
                               {"can_id": 0x285, "can_mask": 0x7FF, "extended": False}]


@pytest.mark.parametrize("iface", BUSES)
def test_a_unit_never_sees_another_nodes_frames(iface):
    cfg, stop = _cfg(iface), threading.Event()
    with open_bus(*cfg) as peer, open_bus(*cfg) as ubus:
        unit, seen = Unit(paper_gainset("r1", node=2), setpoint=1.0), Received(ubus)
        t = threading.Thread(target=run, args=(seen, unit), kwargs=dict(stop=stop, max_samples=1))
        t.start()
        try:
            _send_all(peer, _every_frame(last_adc=2))       # its own ADC last: the unit reads until then
            t.join(10)
        finally:
            stop.set()
            t.join(10)
    # the unit stepped its own sample (one DAC out) and received SYNC and ADC(2), nothing else
    assert unit.last_sample == 0 and sum(unit.faults.values()) == 0
    assert sorted(set(seen.ids)) == [fr.SYNC_ID, fr.ADC_BASE + 2]


@pytest.mark.parametrize("iface", BUSES)
def test_the_plant_node_sees_only_its_dac_frames_and_sync(iface):
    cfg = _cfg(iface)
    with open_bus(*cfg) as peer, open_bus(*cfg) as pbus:
        plants = {n: PlantIO(LinearPlant(A, B, C), ADC, DAC) for n in (1, 3)}
        seen = Received(pbus)
        pn = PlantNode(seen, plants)
        _send_all(peer, _every_frame(nodes=(1, 2, 3, 4)))
        while pn._recv(0.5) is not None:
            pass
    assert sorted(set(seen.ids)) == [fr.SYNC_ID, fr.DAC_BASE + 1, fr.DAC_BASE + 3]


def test_filters_can_be_left_off_for_a_node_that_must_see_everything():
    cfg, stop = _cfg("vbus"), threading.Event()
    with open_bus(*cfg) as peer, open_bus(*cfg) as ubus:
        unit, seen = Unit(paper_gainset("r1", node=2), setpoint=1.0), Received(ubus)
        t = threading.Thread(target=run, args=(seen, unit), kwargs=dict(stop=stop, max_samples=1, filters=False))
        t.start()
        _send_all(peer, _every_frame(last_adc=2))
        t.join(10)
        stop.set()
        t.join(10)
    assert {fr.ADC_BASE + 1, fr.DAC_BASE + 3, fr.HEARTBEAT_BASE + 1} <= set(seen.ids)
