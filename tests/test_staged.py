"""What the unit stages and answers (local_unit.staged): staged kinds, ack records, the old ack form."""
import pytest

from contract.messages import Reason
from local_unit.staged import AckRecord, Staged, StageKind, legacy_ack


def test_staged_kind_is_a_closed_set():
    assert Staged(StageKind.SETPOINT, 1.0).kind is StageKind.SETPOINT
    assert Staged("gainset", None).kind is StageKind.GAINSET      # the names still map (the link's old form)
    with pytest.raises(ValueError, match="staged kind: expected StageKind.GAINSET or StageKind.SETPOINT, "
                                         "found 'offset'"):
        Staged("offset", 1.0)
    with pytest.raises(ValueError, match="found 7"):
        Staged(7, 1.0)


def test_ack_record_fields_are_the_documented_interface():
    assert AckRecord._fields == ("token", "ok", "reason", "value", "sample")


def test_legacy_ack_makes_the_prose_at_the_edge_from_the_codes():
    assert legacy_ack(AckRecord("g", True, Reason.NONE, 7, 3), None) == ("g", True, 7, 3)
    assert legacy_ack(AckRecord("s", True, Reason.NONE, 22364160, 4), 0.5) == ("s", True, 0.5, 4)
    token, ok, text, sample = legacy_ack(AckRecord("n", False, Reason.NODE, 2, 5), 1)
    assert (token, ok, sample) == ("n", False, 5) and text == "gain set: for node 2, this unit is node 1"
