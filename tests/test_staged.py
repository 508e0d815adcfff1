"""What the unit stages and answers (local_unit.staged): staged kinds and ack records."""
import pytest

from local_unit.staged import AckRecord, Staged, StageKind


def test_staged_kind_is_a_closed_set():
    assert Staged(StageKind.SETPOINT, 1.0).kind is StageKind.SETPOINT
    assert Staged(StageKind.MODE, None).kind is StageKind.MODE
    with pytest.raises(ValueError, match="staged kind: expected StageKind.GAINSET, SETPOINT or MODE, "
                                         "found 'offset'"):
        Staged("offset", 1.0)
    with pytest.raises(ValueError, match="found 7"):
        Staged(7, 1.0)


def test_ack_record_fields_are_the_documented_interface():
    assert AckRecord._fields == ("token", "ok", "reason", "value", "sample")


def test_refusal_names_the_first_reason_and_the_offending_value():
    from dataclasses import replace

    from contract.messages import Reason
    from local_unit.staged import refusal
    from loophelpers import paper_gainset
    active = paper_gainset(version=5)
    assert refusal(replace(active, version=6), 1, active) == (Reason.NONE, 0)
    assert refusal(replace(active, node=2, version=4), 1, active) == (Reason.NODE, 2)
    assert refusal(replace(active, version=5), 1, active) == (Reason.REPLAY, 5)
    assert refusal(replace(active, version=6, dac_zero=0), 1, active) == (Reason.IO, 0)
