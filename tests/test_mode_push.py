"""Control pushes (set-points and modes) at the unit's edge (local_unit.mode_push): one signing scheme, a replay floor.

The pure rules first (``check`` and ``item`` on decoded pushes, the clock passed in), then the
same over Zenoh against the ``env`` unit (key ``linkhelpers.KEY``) and a unit that allows
unsigned pushes. The signatures are checked against an HMAC the test computes itself.
"""
import hashlib
import hmac
import io
import json

import pytest

from contract import keys
from contract.messages import (CONTROL_MAX_AGE_MS, MessageError, Reason, decode_push, encode_push, mode_body,
                               setpoint_body, sign_push)
from fieldbus.zenoh_session import open_session
from linkhelpers import KEY, OTHER_KEY, Acks, raw_push, setpoint_push
from local_unit import mode_push
from local_unit.staged import StageKind
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from supervisor import link as sl
from unithelpers import Bench
from zenoh_helpers import free_port, make_gs, plant_io, step, wait_until

NOW = 1_800_000_000_000          # the unit's clock in the pure tests, ms


def _decoded(body, apply_at=None, request="r", kind="setpoint"):
    return decode_push(encode_push(request, apply_at, body).encode(), kind)[1]


def _check(env, kind="setpoint", key=KEY, allow_unsigned=False, floor_ms=0, node=1):
    mode_push.check(env, kind, node=node, key=key, allow_unsigned=allow_unsigned, floor_ms=floor_ms, now_ms=NOW)


def _refused(env, **kw) -> MessageError:
    with pytest.raises(MessageError) as info:
        _check(env, **kw)
    return info.value


def test_the_signature_is_hmac_sha256_over_the_canonical_push_without_its_request_id():
    body = sign_push(setpoint_body(3, 1.5, NOW), 40, KEY)
    canonical = json.dumps({"apply_at": 40, "issued_ms": NOW, "node": 3, "y0": 1.5}, sort_keys=True,
                           separators=(",", ":")).encode()
    assert body["signature"] == "hmac-sha256:" + hmac.new(KEY, canonical, hashlib.sha256).hexdigest()


def test_a_signed_setpoint_passes_and_stages_its_value_and_apply_at():
    env = _decoded(sign_push(setpoint_body(1, 0.5, NOW), 12, KEY), apply_at=12)
    _check(env, floor_ms=NOW - 1)
    item = mode_push.item(env, "setpoint", "r", Bench().gs)
    assert (item.kind, item.value, item.apply_at, item.token) == (StageKind.SETPOINT, 0.5, 12, "r")


def test_an_unsigned_or_otherwise_signed_or_tampered_setpoint_is_refused_as_signature():
    unsigned = _decoded(setpoint_body(1, 0.5, NOW))
    other = _decoded(sign_push(setpoint_body(1, 0.5, NOW), None, OTHER_KEY))
    tampered = dict(_decoded(sign_push(setpoint_body(1, 0.5, NOW), None, KEY)), y0=0.6)
    moved = _decoded(sign_push(setpoint_body(1, 0.5, NOW), None, KEY), apply_at=7)     # apply_at is covered too
    for env, found in ((unsigned, "none"), (other, "another key's"), (tampered, "another key's"),
                       (moved, "another key's")):
        err = _refused(env)
        assert err.reason is Reason.SIGNATURE and str(err) == f"setpoint: expected the signature of this unit's " \
                                                              f"key, found {found}"


def test_a_replayed_setpoint_is_refused_at_or_below_the_floor_and_one_above_passes():
    env = _decoded(sign_push(setpoint_body(1, 0.5, NOW), None, KEY))
    for floor in (NOW, NOW + 5):
        err = _refused(env, floor_ms=floor)
        assert err.reason is Reason.REPLAY and f"issued_ms {NOW} is not newer than the last set-point push" in str(err)
    _check(env, floor_ms=NOW - 1)


def test_a_setpoint_for_another_node_or_outside_the_clock_bounds_is_refused():
    def signed(node=1, issued=NOW):
        return _decoded(sign_push(setpoint_body(node, 0.5, issued), None, KEY))
    assert _refused(signed(node=2)).reason is Reason.NODE
    assert _refused(signed(issued=NOW - CONTROL_MAX_AGE_MS - 1)).reason is Reason.LATE
    assert _refused(signed(issued=NOW + 86_400_001)).reason is Reason.AHEAD
    _check(signed(issued=NOW - CONTROL_MAX_AGE_MS))


def test_without_a_key_every_setpoint_is_refused_unless_unsigned_pushes_are_allowed():
    err = _refused(_decoded(setpoint_body(1, 0.5, NOW)), key=None)
    assert err.reason is Reason.SIGNATURE and "no key and refuses every set-point push" in str(err)
    assert "--allow-unsigned" in str(err)
    _check(_decoded(setpoint_body(1, 0.5, NOW)), key=None, allow_unsigned=True)
    _check(_decoded({"y0": 0.5}), key=None, allow_unsigned=True)        # the set-point push before signing
    assert _refused(_decoded(setpoint_body(1, 0.5, NOW)), key=None, allow_unsigned=True,
                    floor_ms=NOW).reason is Reason.REPLAY               # the floor holds unsigned too


def test_a_signed_setpoint_must_name_its_node_and_issue_time_else_it_is_malformed():
    body = {"y0": 0.5, "signature": "hmac-sha256:00"}
    with pytest.raises(MessageError, match=r"setpoint: expected an integer >= 0 'node', found None") as info:
        encode_push("r", None, body)
    assert info.value.reason is Reason.MALFORMED
    with pytest.raises(MessageError, match=r"setpoint: expected an integer >= 0 'issued_ms', found -1"):
        encode_push("r", None, {"y0": 0.5, "issued_ms": -1})


def test_a_mode_push_and_a_setpoint_share_the_scheme_but_never_pass_as_each_other():
    mode = sign_push(mode_body(1, "auto", NOW), None, KEY)
    with pytest.raises(MessageError, match="setpoint: expected a finite number 'y0'"):
        decode_push(encode_push("r", None, mode).encode(), "setpoint")
    setpoint = sign_push(setpoint_body(1, 0.5, NOW), None, KEY)
    with pytest.raises(MessageError, match="mode: expected 'manual' or 'auto' as 'mode'"):
        decode_push(encode_push("r", None, setpoint).encode(), "mode")
    _check(_decoded(mode, kind="mode"), kind="mode")


def test_a_setpoint_outside_the_adc_span_stages_nothing_and_says_the_span():
    with pytest.raises(MessageError, match=r"setpoint: expected y0 in the ADC span \[") as info:
        mode_push.item(_decoded(setpoint_body(1, 99.0, NOW)), "setpoint", "r", Bench().gs)
    assert info.value.reason is Reason.RANGE


# -- over Zenoh -----------------------------------------------------------------------------

def test_over_zenoh_the_keyed_unit_refuses_unsigned_other_key_and_replayed_setpoints_and_counts_them(env):
    step(env.unit, env.io, 0)
    acks = Acks(env.sup)
    raw_push(env.sup, setpoint_push(0.5, "unsigned", key=None), keys.setpoint(1))
    raw_push(env.sup, setpoint_push(0.5, "other", key=OTHER_KEY), keys.setpoint(1))
    first = setpoint_push(0.5, "first")
    raw_push(env.sup, first, keys.setpoint(1))
    wait_until(lambda: "first" in env.link.pending, 5, "the signed set-point to be staged")
    raw_push(env.sup, first.replace(b'"first"', b'"again"'), keys.setpoint(1))     # the same push, a new id
    reasons = {r: acks.get(r)["reason"] for r in ("unsigned", "other", "again")}
    assert reasons == {"unsigned": "signature", "other": "signature", "again": "replay"}
    assert env.link.counts["rejected"] == 3 and list(env.link.pending) == ["first"]
    step(env.unit, env.io, 1)
    ack = acks.get("first")
    assert (ack["ok"], ack["y0"], ack["sample"]) == (True, 0.5, 1) and env.unit.y0 == 0.5


def test_over_zenoh_a_signed_setpoint_from_the_supervisor_is_applied_and_acked(env):
    step(env.unit, env.io, 0)
    with sl.send_setpoint(env.sup, 1, 0.75, key=KEY) as pend:
        wait_until(lambda: pend.request in env.link.pending, 5, "the set-point to be staged")
        step(env.unit, env.io, 1)
        ack = pend.wait(5.0)
    assert (ack["ok"], ack["y0"], ack["sample"]) == (True, 0.75, 1)
    assert env.link.floors["setpoint"] > 0 and env.link.floors["mode"] == 0     # one floor per kind


@pytest.mark.parametrize("allow", [True, False])
def test_a_unit_without_a_key_takes_unsigned_setpoints_only_when_it_allows_unsigned_pushes(allow):
    port, unit, io_ = free_port(), Unit(make_gs(5), setpoint=1.0), plant_io()
    with open_session(port=port) as us, ZenohLink(unit, us, log=io.StringIO(), allow_unsigned=allow), \
            open_session(port=port) as sup:
        step(unit, io_, 0)
        acks = Acks(sup)
        raw_push(sup, setpoint_push(0.25, "new", key=None), keys.setpoint(1))
        raw_push(sup, b'{"request": "old", "apply_at": null, "y0": 0.5}', keys.setpoint(1))   # before signing
        if allow:
            wait_until(lambda: unit.inbox.qsize() == 2, 5, "both set-points to be staged")
            step(unit, io_, 1)
        got = [(acks.get(r)["ok"], acks.get(r)["reason"]) for r in ("new", "old")]
    if allow:
        assert got == [(True, None), (True, None)] and unit.y0 == 0.5       # applied in arrival order
    else:
        assert got == [(False, "signature")] * 2 and unit.y0 == 1.0
        assert "no key and refuses every set-point push" in acks.get("new")["message"]
