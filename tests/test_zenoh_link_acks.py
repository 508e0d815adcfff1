"""The Zenoh link's acks (local_unit.zenoh_link): the unit's coded ack records become acks and log lines."""
import io

import pytest

from contract.messages import Reason
from linkhelpers import KEY
from local_unit.rings import AckQueue
from local_unit.staged import AckRecord
from supervisor import link as sl
from zenoh_helpers import make_doc, wait_until


@pytest.fixture
def coded(env):
    """The env with the unit's acks in a fresh AckQueue the test fills by hand (the loop is never stepped)."""
    env.unit.acks, env.link.log = AckQueue(8), io.StringIO()
    return env


def _staged(env, kind, body):
    pend = sl.send_gainset(env.sup, 1, body["gainset"]) if kind == "gainset" else \
        sl.send_setpoint(env.sup, 1, body["y0"], key=KEY)
    wait_until(lambda: pend.request in env.link.pending, 5, f"the {kind} to be staged")
    return pend


@pytest.mark.parametrize("reason, value, line", [
    (Reason.REPLAY, 6, "gain set: version 6 is not newer than the active version 5"),
    (Reason.NODE, 2, "gain set: for node 2, this unit is node 1"),
    (Reason.IO, 6, "gain set: converter scaling differs from the running set (expected adc 12 bits zero"),
])
def test_a_refusal_the_loop_returns_as_a_code_is_acked_with_a_line_made_at_the_edge(coded, reason, value, line):
    before = coded.unit.faults["rejected_gainset"]
    with _staged(coded, "gainset", {"gainset": make_doc(6, key=KEY)}) as pend:
        coded.unit.acks.push(AckRecord(pend.request, False, reason, value, 7))
        ack = pend.wait(5.0)
    assert (ack["ok"], ack["reason"], ack["sample"], ack["version"]) == (False, reason.wire, 7, None)
    assert ack["message"].startswith(line) and "stored" not in ack
    log = coded.link.log.getvalue()
    assert f"rejected gainset (request {pend.request}) at sample 7: {reason.wire}: {line}" in log
    assert log.count("\n") == 1 and not coded.link.pending
    assert coded.unit.faults["rejected_gainset"] == before          # the loop counts its own refusals


def test_an_applied_gainset_record_is_acked_with_its_version_and_sample(coded):
    with _staged(coded, "gainset", {"gainset": make_doc(6, key=KEY)}) as pend:
        coded.unit.acks.push(AckRecord(pend.request, True, Reason.NONE, 6, 4))
        ack = pend.wait(5.0)
    assert (ack["ok"], ack["version"], ack["sample"], ack["reason"], ack["stored"]) == (True, 6, 4, None, None)


def test_an_applied_setpoint_is_acked_with_the_staged_value_not_its_integer_form(coded):
    with _staged(coded, "setpoint", {"y0": 0.75}) as pend:
        coded.unit.acks.push(AckRecord(pend.request, True, Reason.NONE, 49152, 2))
        ack = pend.wait(5.0)
    assert (ack["ok"], ack["y0"], ack["sample"], ack["version"]) == (True, 0.75, 2, 5)


def test_acks_the_unit_dropped_are_reported_in_one_line(coded):
    coded.unit.acks.dropped = 3
    wait_until(lambda: "dropped" in coded.link.log.getvalue(), 5, "the report")
    assert coded.link.log.getvalue() == "local-unit: node 1: the unit's ack queue dropped 3 acks\n"
