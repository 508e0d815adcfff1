"""The Zenoh link's refusals at the edge (local_unit.zenoh_link, local_unit.admission): acked with a reason.

Each refused push leaves the active version, is counted, and leaves nothing pending; the
admission rules between staged sets, the clock and the staging horizon; a bounded pending.
"""
import copy

import pytest

from contract import gainset, keys
from contract.scaling import Converter
from linkhelpers import KEY, OTHER_KEY, Acks, envelope, raw_push, setpoint_push
from local_unit.rings import AckQueue
from zenoh_helpers import DAC, A, B, C, F, K_R1, make_doc, step, wait_until


def _mutate(path_value, key=KEY):
    def build():
        doc = copy.deepcopy(make_doc(6, key=key))
        target = doc
        *path, last = path_value[0]
        for p in path:
            target = target[p]
        target[last] = path_value[1]
        return gainset.seal(doc, key)
    return build


def _tampered():
    doc = make_doc(6, key=KEY)
    doc["K"]["q"][0] += 1          # not resealed: the checksum no longer matches
    return doc


def _other_io():
    from supervisor.quantise import quantise
    return quantise(A, B, C, K_R1, F, adc=Converter.from_range(10, -2.0, 4.0), dac=DAC, u_min=-2.0, u_max=2.0,
                    node=1, version=6, key=KEY)


REJECTIONS = {
    "truncated payload": (lambda: envelope(make_doc(6, key=KEY))[:300], "malformed"),
    "envelope not an object": (lambda: b'["req-1", 6]', "malformed"),
    "gainset not an object": (lambda: envelope("not a gain set"), "malformed"),
    "unknown schema": (lambda: envelope(_mutate((["schema"], "modal-pid/gainset/9"))()), "schema"),
    "bad checksum": (lambda: envelope(_tampered()), "checksum"),
    "missing signature": (lambda: envelope(make_doc(6)), "signature"),
    "wrong signature": (lambda: envelope(make_doc(6, key=OTHER_KEY)), "signature"),
    "another node's set": (lambda: envelope(make_doc(6, node=2, key=KEY)), "node"),
    "wrong dimensions": (lambda: envelope(_mutate((["n"], 2))()), "dimensions"),
    "int32 overflow": (lambda: envelope(_mutate((["K", "q", 0], 1 << 31))()), "overflow"),
    "Q-format without headroom": (lambda: envelope(_mutate((["q_format", "x"], 24))()), "overflow"),
    "shift beyond 30": (lambda: envelope(_mutate((["A", "shift"], 31))()), "overflow"),
    "replay of the active version": (lambda: envelope(make_doc(5, key=KEY)), "replay"),
    "replay of an older version": (lambda: envelope(make_doc(3, key=KEY)), "replay"),
    "other converter scaling": (lambda: envelope(_other_io()), "io"),
    "nested 20,000 deep": (lambda: b'{"request": "req-1", "gainset": ' + b"[" * 20_000 + b"]" * 20_000 + b"}",
                           "malformed"),
    "a valid 100 KB gain set": (lambda: envelope(gainset.seal(dict(make_doc(6), notes="x" * 100_000), KEY)),
                                "malformed"),
    "a version no clock reaches": (lambda: envelope(make_doc((1 << 63) - 1, key=KEY)), "ahead"),
    "apply_at beyond the horizon": (lambda: envelope(make_doc(6, key=KEY), apply_at=1 << 40), "ahead"),
}


@pytest.mark.parametrize("case", list(REJECTIONS))
def test_rejected_gainset_leaves_the_active_version_and_acks_its_reason(env, case):
    build, reason = REJECTIONS[case]
    acks = Acks(env.sup)
    before = env.unit.faults["rejected_gainset"]
    raw_push(env.sup, build())
    ack = acks.get("req-1" if case != "envelope not an object" else None)
    assert (ack["ok"], ack["reason"], ack["kind"]) == (False, reason, "gainset")
    assert ack["message"]
    for l in range(3):
        step(env.unit, env.io, l)
    assert env.unit.gs.version == 5 and env.unit.records[-1].version == 5
    assert env.unit.faults["rejected_gainset"] == before + 1
    assert not env.link.pending


def _push_over_a_staged_v8(env, version, request, apply_at, refused):
    """Stage version 8 due at sample 1000 (request "far"), then push ``version`` due at ``apply_at`` as ``request``.

    Returns the :class:`Acks` listener (opened before the first push) and the ack of the request ``refused``.
    """
    acks = Acks(env.sup)
    raw_push(env.sup, envelope(make_doc(8, key=KEY), "far", apply_at=1000))
    wait_until(lambda: env.link.pending, 5, "v8 to be staged")
    raw_push(env.sup, envelope(make_doc(version, key=KEY), request, apply_at=apply_at))
    return acks, acks.get(refused)


def test_a_staged_set_blocks_only_the_lower_versions_due_after_it_and_says_it_is_staged(env):
    acks, ack = _push_over_a_staged_v8(env, 7, "later", apply_at=1001, refused="later")
    assert (ack["ok"], ack["reason"]) == (False, "replay")
    assert ack["message"] == "gain set: version 7 is not newer than the staged version 8 (due at sample 1000)"
    raw_push(env.sup, envelope(make_doc(7, key=KEY), "sooner"))    # due first: v8 still follows it
    wait_until(lambda: "sooner" in env.link.pending, 5, "v7 to be staged")
    step(env.unit, env.io, 0)
    assert acks.get("sooner")["ok"] and env.unit.gs.version == 7 and "far" in env.link.pending


def test_a_newer_set_due_sooner_supersedes_a_staged_one_which_is_refused_at_once(env):
    _, ack = _push_over_a_staged_v8(env, 9, "newer", apply_at=10, refused="far")
    assert (ack["ok"], ack["reason"]) == (False, "replay")
    assert ack["message"] == "gain set: staged version 8 (due at sample 1000) superseded by version 9 (due at sample 10)"
    assert list(env.link.pending) == ["newer"] and len(env.unit.inbox) == 1


def test_a_version_more_than_a_day_ahead_of_the_units_clock_is_refused(env):
    now_ms = 1_700_000_000_000
    env.link.wall_clock_s = lambda: now_ms / 1000
    acks = Acks(env.sup)
    limit = now_ms + gainset.VERSION_AHEAD_MS
    raw_push(env.sup, envelope(make_doc(limit + 1, key=KEY), "ahead"))
    ack = acks.get("ahead")
    assert (ack["ok"], ack["reason"]) == (False, "ahead")
    assert ack["message"] == (f"gain set: expected a version <= {limit} (a day past this unit's clock in ms), "
                              f"found {limit + 1}")
    raw_push(env.sup, envelope(make_doc(limit, key=KEY), "at-limit"))
    wait_until(lambda: "at-limit" in env.link.pending, 5, "the set at the limit to be staged")


def test_apply_at_is_refused_beyond_the_staging_horizon_and_accepted_at_it(env):
    from contract.messages import APPLY_AT_HORIZON
    step(env.unit, env.io, 0)
    acks = Acks(env.sup)
    raw_push(env.sup, envelope(make_doc(6, key=KEY), "far", apply_at=APPLY_AT_HORIZON + 1))
    assert acks.get("far")["message"] == (f"apply_at {APPLY_AT_HORIZON + 1} is beyond the staging horizon "
                                          f"(expected <= {APPLY_AT_HORIZON}: last sample 0 + {APPLY_AT_HORIZON})")
    raw_push(env.sup, setpoint_push(0.5, "sp", APPLY_AT_HORIZON + 1), keys.setpoint(1))
    assert acks.get("sp")["reason"] == "ahead"
    raw_push(env.sup, envelope(make_doc(6, key=KEY), "edge", apply_at=APPLY_AT_HORIZON))
    wait_until(lambda: "edge" in env.link.pending, 5, "the set at the horizon to be staged")


class StuckAcks(AckQueue):
    """An ack queue the link never gets anything out of (records pile up until it is full)."""

    def pop(self):
        return None


def test_pushes_beyond_the_stage_box_are_refused_at_the_edge_so_pending_stays_bounded(env):
    env.unit.acks = StuckAcks(8)
    acks = Acks(env.sup)
    for i in range(12):
        raw_push(env.sup, envelope(make_doc(6 + i, key=KEY), f"r{i}", apply_at=100 + i))
    for i in range(8, 12):
        ack = acks.get(f"r{i}")
        assert (ack["ok"], ack["reason"]) == (False, "rejected") and "8 staged items" in ack["message"]
    assert len(env.link.pending) == 8 == len(env.unit.inbox)


def test_an_unexpected_error_in_the_callback_is_still_acked_and_counted(env, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("disk on fire")
    payload = envelope(make_doc(6, key=KEY))
    monkeypatch.setattr(gainset, "parse", boom)
    acks = Acks(env.sup)
    before = env.unit.faults["rejected_gainset"]
    raw_push(env.sup, payload)
    ack = acks.get("req-1")
    assert (ack["ok"], ack["reason"]) == (False, "rejected") and ack["message"] == "gainset: not handled (RuntimeError: disk on fire)"
    assert env.unit.faults["rejected_gainset"] == before + 1


def test_apply_at_in_the_past_is_rejected_as_late(env):
    for l in range(10):
        step(env.unit, env.io, l)
    acks = Acks(env.sup)
    raw_push(env.sup, envelope(make_doc(6, key=KEY), apply_at=4))
    assert acks.get("req-1")["reason"] == "late"
    assert env.unit.gs.version == 5
