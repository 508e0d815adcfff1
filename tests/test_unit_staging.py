"""The unit's staging (local_unit.unit): set-points and gain sets applied at a boundary, acks."""
import dataclasses

import pytest

from contract import frames as fr
from contract.messages import Reason
from local_unit.unit import STAGE_CAPACITY, AckRecord, Staged, StageKind
from loophelpers import ADC
from unithelpers import Bench, emcy_codes


def test_a_staged_setpoint_applies_at_the_next_boundary_and_acks_its_q16_form():
    b = Bench()
    b.good_sample()
    b.unit.stage(Staged(StageKind.SETPOINT, 0.5, token="sp"))
    assert b.unit.acks.pop() is None and b.unit.y0 == 1.0         # staged: nothing until a boundary
    b.good_sample()
    q16 = round(0.5 / ADC.lsb * 65536)           # 0.5 V / (6/4095 V per count) = 341.25 counts, Q16
    assert q16 == 22364160
    assert b.unit.acks.pop() == AckRecord("sp", True, Reason.NONE, q16, 1)
    assert b.unit.y0 == 0.5 and b.unit.latest().y0 == 0.5 and b.unit.s.y0_q == q16 >> (16 - b.gs.sX)


def test_a_staged_gain_set_applies_at_exactly_its_apply_at_sample():
    b = Bench()
    new = dataclasses.replace(b.gs, version=2)
    b.unit.stage(Staged(StageKind.GAINSET, new, apply_at=3, token="g2"))
    versions = [b.good_sample() and b.unit.latest().version for _ in range(5)]
    assert versions == [1, 1, 1, 2, 2]
    assert b.unit.acks.pop() == AckRecord("g2", True, Reason.NONE, 2, 3) and len(b.unit.acks) == 0


@pytest.mark.parametrize("change, reason, value", [
    (dict(node=2, version=2), Reason.NODE, 2),
    (dict(version=1), Reason.REPLAY, 1),
    (dict(version=2, adc_zero=0), Reason.IO, 0),
])
def test_a_gain_set_refused_at_the_boundary_acks_a_code_and_sends_emcy_ff20(change, reason, value):
    b = Bench()
    b.good_sample()
    b.unit.stage(Staged(StageKind.GAINSET, dataclasses.replace(b.gs, **change), token="bad"))
    _, out = b.good_sample()
    assert b.unit.acks.pop() == AckRecord("bad", False, reason, value, 1)
    assert emcy_codes(out) == [fr.EMCY_GAINSET_REJECTED] and b.unit.faults["rejected_gainset"] == 1
    assert b.unit.gs.version == 1
    _, out = b.good_sample()
    assert emcy_codes(out) == []                   # told once


def test_a_refusal_counted_by_the_link_is_told_in_emcy_ff20_at_the_next_boundary():
    b = Bench()
    b.good_sample()
    b.unit.count_rejected()                        # the link refused a push (e.g. a bad checksum)
    b.sync()
    _, out = b.finish(b.unit.expire())
    assert fr.EMCY_GAINSET_REJECTED in emcy_codes(out)


def test_a_full_stage_box_refuses_at_once_and_counts_a_gain_set():
    b = Bench()
    for k in range(STAGE_CAPACITY):
        b.unit.stage(Staged(StageKind.SETPOINT, 0.1, apply_at=100, token=k))
    b.unit.stage(Staged(StageKind.GAINSET, dataclasses.replace(b.gs, version=2), token="late"))
    assert b.unit.acks.pop() == AckRecord("late", False, Reason.REJECTED, 0, -1)
    assert len(b.unit.inbox) == STAGE_CAPACITY and b.unit.faults["rejected_gainset"] == 1
