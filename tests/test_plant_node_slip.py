"""The plant node's real-time schedule after a stall (plant_sim.node.PlantNode.realtime, ``slip``).

A fake clock and a bus double that answers nothing: time passes only by the plant's own
waits (steps of 0.05 s, its longest wait), plus one stall during sample 2, at 2.25 s, so
the SYNC times are known by hand.
"""
import pytest

from contract import frames as fr
from loophelpers import ADC, DAC, A, B, C
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO

PERIOD = 1.0
STALL_AT = 2.225                 # between two of the plant's waits: the stall starts at 2.25


class StallingBus:
    """No frames; ``recv(timeout)`` moves the clock by ``timeout``, and once past STALL_AT by ``stall`` more."""

    def __init__(self, stall):
        self.t, self.stall, self.stalled, self.syncs = 0.0, stall, False, []

    def clock(self):
        return self.t

    def send(self, msg, timeout=None):
        if msg.arbitration_id == fr.SYNC_ID:
            self.syncs.append(self.t)

    def recv(self, timeout):
        self.t += timeout
        if not self.stalled and self.t >= STALL_AT:
            self.stalled, self.t = True, self.t + self.stall
        return None


def _run(stall, **kw):
    bus = StallingBus(stall)
    pn = PlantNode(bus, {1: PlantIO(LinearPlant(A, B, C), ADC, DAC)}, clock=bus.clock, filters=False)
    pn.realtime(8, PERIOD, **kw)
    return bus.syncs, pn.stats


def test_without_slip_the_syncs_owed_after_a_stall_go_out_back_to_back():
    syncs, stats = _run(3.5)
    # the clock is at 5.75 when sample 2 ends; samples 3 and 4 ended (at 4 and 5) before that
    assert syncs == pytest.approx([0, 1, 2, 5.75, 5.75, 5.75, 6, 7])
    assert stats["slipped"] == 0 and stats["samples"] == 8


def test_with_slip_a_stall_moves_the_grid_once_and_every_later_sample_gets_a_full_period():
    syncs, stats = _run(3.5, slip=True)
    assert syncs == pytest.approx([0, 1, 2, 5.75, 6.75, 7.75, 8.75, 9.75])
    assert stats["slipped"] == 1 and stats["samples"] == 8


@pytest.mark.parametrize("slip", [False, True])
def test_a_sample_opened_less_than_a_period_late_keeps_the_grid(slip):
    syncs, stats = _run(1.7, slip=slip)     # sample 3 opens at 3.95, 0.95 of a period late
    assert syncs == pytest.approx([0, 1, 2, 3.95, 4, 5, 6, 7])
    assert stats["slipped"] == 0
