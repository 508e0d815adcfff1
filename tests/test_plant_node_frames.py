"""The plant node's frames (plant_sim.node) on a bare peer bus: SYNC and ADC out, DAC in, missing, late, bad."""
import uuid

import can
import pytest

from contract import frames as fr
from loophelpers import ADC, DAC, A, B, C
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO
from planthelpers import virtual_bus


@pytest.fixture
def pair():
    channel = f"plant-{uuid.uuid4().hex}"
    a, b = virtual_bus(channel), virtual_bus(channel)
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
