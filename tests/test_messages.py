"""The Zenoh messages (contract.messages): push envelopes, acks, request ids and reason codes."""
import json
import pathlib
import re

import pytest

from contract import messages as m
from contract.messages import Ack, MessageError, Reason, decode_push, describe, encode_push, new_request

# the wire names as the docs (README, the reason table) spell them, written out by hand
WIRE_NAMES = ["malformed", "schema", "checksum", "signature", "node", "dimensions", "overflow", "replay", "io",
              "late", "range", "missing", "rejected", "ahead"]
DOC = {"schema": "modal-pid/gainset/1", "node": 1, "version": 6}


def test_every_reason_code_has_its_lower_case_wire_name_and_back():
    assert [r.wire for r in Reason if r is not Reason.NONE] == WIRE_NAMES
    assert Reason.NONE == 0 and Reason.NONE.wire is None and Reason.from_wire(None) is Reason.NONE
    assert all(Reason.from_wire(name).wire == name for name in WIRE_NAMES)
    assert Reason.from_wire("REPLAY") is Reason.REPLAY


def test_a_wire_name_this_version_does_not_know_is_rejected():
    assert Reason.from_wire("brownout") is Reason.REJECTED


def test_the_reason_table_in_the_docstring_lists_exactly_the_codes():
    rows = re.findall(r"^\s{4}([a-z]+)\s{2,}(?:all|gainset|setpoint|mode|file)\s", Reason.__doc__, re.M)
    assert rows == ["null"] + WIRE_NAMES


def test_every_gainset_error_reason_is_a_known_code():
    source = (pathlib.Path(__file__).resolve().parents[1] / "contract" / "gainset.py").read_text()
    codes = set(re.findall(r"reason=Reason\.([A-Z_]+)", source))
    assert {"SCHEMA", "CHECKSUM", "REPLAY", "MISSING"} <= codes
    assert all(c in Reason.__members__ for c in codes), codes


def test_new_request_ids_are_fresh_and_valid():
    a, b = new_request(), new_request()
    assert a != b and m.REQUEST_RE.match(a) and m.REQUEST_RE.match(b)


def test_a_gainset_push_round_trips():
    text = encode_push("r-1", 42, {"gainset": DOC})
    assert json.loads(text) == {"request": "r-1", "apply_at": 42, "gainset": DOC}
    request, env = decode_push(text.encode(), "gainset")
    assert request == "r-1" and env["apply_at"] == 42 and env["gainset"] == DOC


def test_a_setpoint_push_round_trips_with_apply_at_null():
    request, env = decode_push(encode_push("sp.7", None, {"y0": 1.5}).encode(), "setpoint")
    assert (request, env) == ("sp.7", {"request": "sp.7", "apply_at": None, "y0": 1.5})


def test_a_truncated_payload_is_malformed_with_the_request_id_salvaged():
    raw = encode_push("abc123", None, {"gainset": DOC}).encode()[:40]
    with pytest.raises(MessageError, match="gainset: expected a JSON envelope, found invalid JSON") as exc:
        decode_push(raw, "gainset")
    assert (exc.value.reason, exc.value.request) == (Reason.MALFORMED, "abc123")


def test_a_payload_that_is_not_an_object_is_malformed_with_no_request():
    with pytest.raises(MessageError, match="expected a JSON object envelope, found list") as exc:
        decode_push(b'["req-1", 6]', "gainset")
    assert exc.value.request is None


@pytest.mark.parametrize("raw, found", [(b'{"request": "", "gainset": {}}', "''"),
                                        (b'{"request": "a b", "gainset": {}}', "'a b'"),
                                        (b'{"request": 7, "gainset": {}}', "7"),
                                        (b'{"gainset": {}}', "None")])
def test_a_bad_request_id_is_malformed_and_names_no_request(raw, found):
    expected = re.escape(f"expected a 'request' id (1-64 of [A-Za-z0-9_.:-]), found {found}")
    with pytest.raises(MessageError, match=expected) as exc:
        decode_push(raw, "gainset")
    assert exc.value.reason is Reason.MALFORMED and exc.value.request is None


@pytest.mark.parametrize("at", ["-1", "true", "1.5", '"3"'])
def test_a_bad_apply_at_is_malformed_but_keeps_the_request(at):
    with pytest.raises(MessageError, match="expected 'apply_at' a sample number >= 0 or null") as exc:
        decode_push(b'{"request": "ok", "apply_at": %s}' % at.encode(), "setpoint")
    assert exc.value.request == "ok"


@pytest.mark.parametrize("y0", ["NaN", "Infinity", '"1.0"', "true", "null"])
def test_a_setpoint_that_is_not_a_finite_number_is_malformed(y0):
    with pytest.raises(MessageError, match="setpoint: expected a finite number 'y0'") as exc:
        decode_push(b'{"request": "sp", "y0": %s}' % y0.encode(), "setpoint")
    assert (exc.value.reason, exc.value.request) == (Reason.MALFORMED, "sp")


def test_encode_refuses_what_decode_would_refuse():
    with pytest.raises(MessageError, match="'request' id"):
        encode_push("not valid!", None, {"gainset": DOC})
    with pytest.raises(MessageError, match="'apply_at'"):
        encode_push("r", -3, {"gainset": DOC})
    with pytest.raises(MessageError, match="finite number 'y0', found nan"):
        encode_push("r", None, {"y0": float("nan")})


def test_an_unknown_push_kind_is_a_programming_error():
    with pytest.raises(ValueError, match="push kind: expected one of"):
        decode_push(b'{"request": "r"}', "telemetry")


# hand-written acks, as the payload table of contract/messages.py describes them
ACK_EXAMPLES = [
    ('{"request": "r1", "kind": "gainset", "ok": true, "version": 6, "reason": null, "message": null,'
     ' "sample": 25, "stored": true}',
     Ack("r1", "gainset", True, 6, sample=25, stored=True)),
    ('{"request": "r2", "kind": "gainset", "ok": true, "version": 6, "reason": null, "message": null,'
     ' "sample": 3, "stored": null}',
     Ack("r2", "gainset", True, 6, sample=3)),
    ('{"request": "r3", "kind": "gainset", "ok": false, "version": null, "reason": "replay",'
     ' "message": "gain set: version 5 is not newer", "sample": null}',
     Ack("r3", "gainset", False, reason=Reason.REPLAY, message="gain set: version 5 is not newer")),
    ('{"request": null, "kind": "gainset", "ok": false, "version": null, "reason": "malformed",'
     ' "message": "gainset: expected a JSON object envelope, found list", "sample": null}',
     Ack(None, "gainset", False, reason=Reason.MALFORMED,
         message="gainset: expected a JSON object envelope, found list")),
    ('{"request": "s1", "kind": "setpoint", "ok": true, "version": 5, "reason": null, "message": null,'
     ' "sample": 1, "y0": 0.5}',
     Ack("s1", "setpoint", True, 5, sample=1, y0=0.5)),
    ('{"request": "s2", "kind": "setpoint", "ok": false, "version": null, "reason": "range",'
     ' "message": "setpoint: expected y0 in the ADC span [-2, 4], found 100.0", "sample": null}',
     Ack("s2", "setpoint", False, reason=Reason.RANGE,
         message="setpoint: expected y0 in the ADC span [-2, 4], found 100.0")),
]


@pytest.mark.parametrize("text, ack", ACK_EXAMPLES, ids=lambda v: v.request if isinstance(v, Ack) else None)
def test_hand_written_acks_parse_and_encode_back_to_the_same_object(text, ack):
    assert Ack.from_json(text) == ack and Ack.from_json(text.encode()) == ack
    assert ack.to_dict() == json.loads(text)
    assert Ack.from_json(ack.to_json()) == ack


def test_stored_travels_only_in_a_gainset_ok_ack_and_y0_only_in_a_setpoint_ok_ack():
    keys = {"request", "kind", "ok", "version", "reason", "message", "sample"}
    assert set(Ack("a", "gainset", True, 2, stored=False).to_dict()) == keys | {"stored"}
    assert set(Ack("a", "setpoint", True, 2, y0=1.0).to_dict()) == keys | {"y0"}
    assert set(Ack("a", "gainset", False, reason=Reason.IO, stored=True).to_dict()) == keys
    assert set(Ack("a", "setpoint", False, reason=Reason.LATE, y0=1.0).to_dict()) == keys


def test_an_ack_with_a_reason_this_version_does_not_know_reads_as_rejected():
    ack = Ack.from_json('{"request": "x", "kind": "gainset", "ok": false, "reason": "brownout", "message": "m"}')
    assert ack.reason is Reason.REJECTED and ack.message == "m" and ack.version is None


def test_an_integer_y0_on_the_wire_reads_as_a_float():
    y0 = Ack.from_json({"request": "x", "kind": "setpoint", "ok": True, "y0": 2}).y0
    assert y0 == 2.0 and isinstance(y0, float)


@pytest.mark.parametrize("raw", [b"\xff", "not json", "[1, 2]", '{"request": "x", "ok": true}',
                                 '{"request": "x", "kind": "telemetry", "ok": true}',
                                 '{"request": "x", "kind": "gainset", "ok": 1}',
                                 '{"request": "x", "kind": "gainset", "ok": true, "version": "6"}',
                                 '{"request": "x", "kind": "gainset", "ok": true, "sample": true}',
                                 '{"request": 5, "kind": "gainset", "ok": false}',
                                 '{"request": "x", "kind": "gainset", "ok": true, "stored": "yes"}',
                                 '{"request": "x", "kind": "setpoint", "ok": true, "y0": "1.0"}'])
def test_what_is_not_an_ack_reads_as_none(raw):
    assert Ack.from_json(raw) is None


def test_describe_names_what_was_expected_and_what_was_found():
    assert describe(Reason.NODE, 1, 2) == "gain set: for node 2, this unit is node 1"
    assert describe(Reason.LATE, 9, 4) == "apply_at 4 has passed (last sample 9)"
    line = describe(Reason.IO, "adc 12 bits zero 0", "adc 10 bits zero 0")
    assert "expected adc 12 bits" in line and "found adc 10 bits" in line
    assert describe(Reason.SCHEMA) == "schema"
    assert describe(Reason.OVERFLOW, "int32", 1 << 31) == f"overflow: expected int32, found {1 << 31}"
    assert all("\n" not in describe(r, 1, 2) for r in Reason)


# -- the push envelope's bounds, checked before json.loads (issue 9, defect 4) -----------------------

def test_the_push_bounds_are_one_level_and_1_kib_above_the_gain_sets():
    from contract import gainset
    assert m.MAX_PUSH_BYTES == gainset.MAX_DOC_BYTES + 1024 and m.MAX_PUSH_DEPTH == gainset.MAX_DEPTH + 1


@pytest.mark.parametrize("kind", ["gainset", "setpoint"])
def test_a_deeply_nested_push_is_malformed_with_the_request_id_salvaged(kind):
    raw = b'{"request": "deep-1", "apply_at": null, "gainset": ' + b"[" * 20_000 + b"]" * 20_000 + b"}"
    with pytest.raises(MessageError, match=rf"{kind}: expected JSON nested at most {m.MAX_PUSH_DEPTH} deep") as exc:
        decode_push(raw, kind)
    assert (exc.value.reason, exc.value.request) == (Reason.MALFORMED, "deep-1")


def test_a_push_larger_than_its_bound_is_malformed_with_the_request_id_salvaged():
    raw = encode_push("big-1", None, {"gainset": dict(DOC, notes="x" * (10 << 20))}).encode()
    with pytest.raises(MessageError, match=rf"expected at most {m.MAX_PUSH_BYTES} bytes, found {len(raw)}") as exc:
        decode_push(raw, "gainset")
    assert (exc.value.reason, exc.value.request) == (Reason.MALFORMED, "big-1")


def test_a_push_at_the_depth_bound_decodes():
    from contract import gainset
    inner = "[" * (gainset.MAX_DEPTH - 1) + "]" * (gainset.MAX_DEPTH - 1)
    request, env = decode_push(('{"request": "ok-1", "gainset": {"x": %s}}' % inner).encode(), "gainset")
    assert request == "ok-1" and isinstance(env["gainset"]["x"], list)


def test_a_deeply_nested_ack_is_not_an_ack():
    assert Ack.from_json(b'{"request": "r", "kind": "gainset", "ok": false, "message": ' + b"[" * 50_000
                         + b"]" * 50_000 + b"}") is None


def test_the_ahead_code_reads_as_its_own_line():
    line = describe(Reason.AHEAD, "apply_at <= 100", 5000)
    assert line == "ahead: expected apply_at <= 100, found 5000" and Reason.AHEAD == 14


def test_the_push_bounds_table_in_the_docstring_shows_the_constants():
    rows = dict(re.findall(r"^``([A-Z_]+)``\s+(\d+)\s", m.__doc__, re.M))
    assert rows == {name: str(getattr(m, name)) for name in ("MAX_PUSH_BYTES", "MAX_PUSH_DEPTH", "APPLY_AT_HORIZON")}
