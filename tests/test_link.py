"""The supervisor's end of the link (supervisor.link) against a fake Zenoh session, no sockets.

The fake unit answers a push by calling the ack subscriber with JSON written by hand
(the contract's ack shape), so what ``push`` returns is checked against that text.
"""
import json

import pytest

from contract import keys
from contract.messages import decode_push
from supervisor import link as sl


class Sample:
    def __init__(self, text, key=""):
        self.payload, self.key_expr = self, key
        self._raw = text.encode() if isinstance(text, str) else text

    def to_bytes(self):
        return self._raw


class Reply:
    def __init__(self, text):
        self.ok = Sample(text)


class Entity:
    def __init__(self, session, key, matching=True):
        self.session, self.key, self.undeclared = session, key, False
        self.matching_status = type("Matching", (), {"matching": matching})()

    def put(self, payload):
        self.session.sent.append((self.key, payload))
        for text in self.session.answer(payload):
            self.session.subs[keys.ack(1)](Sample(text))

    def undeclare(self):
        self.undeclared = True


class Session:
    """Records puts; ``answer(payload)`` gives the ack texts a fake unit sends back; ``states`` answer queries."""

    def __init__(self, answer=lambda payload: [], states=(), matching=True):
        self.answer, self.states, self.matching = answer, list(states), matching
        self.sent, self.subs, self.entities = [], {}, []

    def declare_subscriber(self, key, cb):
        self.subs[key] = cb
        return self._entity(key)

    def declare_publisher(self, key):
        return self._entity(key)

    def _entity(self, key):
        e = Entity(self, key, self.matching)
        self.entities.append(e)
        return e

    def get(self, key, timeout):
        return [Reply(json.dumps(st)) for st in self.states]


def _request(payload):
    return json.loads(payload)["request"]


def test_push_sends_a_contract_envelope_and_returns_the_matching_ack_with_its_latency():
    def unit(payload):
        req = _request(payload)
        return ['{"request": "someone-else", "kind": "gainset", "ok": false, "reason": "replay"}', "not json",
                '{"request": "%s", "kind": "gainset", "ok": true, "version": 6, "reason": null, "message": null,'
                ' "sample": 12, "stored": true}' % req]
    s = Session(unit)
    ack = sl.push(s, 1, {"version": 6}, apply_at=12, timeout_s=1.0)
    (key, payload), = s.sent
    request, env = decode_push(payload.encode(), "gainset")
    assert key == keys.gainset(1) and env == {"request": request, "apply_at": 12, "gainset": {"version": 6}}
    latency = ack.pop("latency_s")
    assert latency >= 0
    assert ack == {"request": request, "kind": "gainset", "ok": True, "version": 6, "reason": None, "message": None,
                   "sample": 12, "stored": True}
    assert all(e.undeclared for e in s.entities)


def test_a_refused_setpoint_comes_back_with_its_wire_reason():
    s = Session(lambda p: ['{"request": "%s", "kind": "setpoint", "ok": false, "version": null, "reason": "range",'
                           ' "message": "setpoint: expected y0 in the ADC span [-2, 4], found 9.0", "sample": null}'
                           % _request(p)])
    ack = sl.set_setpoint(s, 1, 9.0, timeout_s=1.0)
    assert (ack["ok"], ack["reason"], ack["kind"]) == (False, "range", "setpoint") and "y0" not in ack
    assert json.loads(s.sent[0][1])["y0"] == 9.0


def test_a_setpoint_is_sent_signed_with_the_key_over_node_value_issue_time_and_apply_at():
    from contract.messages import push_signed
    s = Session(lambda p: [])
    with sl.send_setpoint(s, 3, 0.5, apply_at=40, key=bytes(16)):
        pass
    key, raw = s.sent[0]
    env = json.loads(raw)
    assert key == keys.setpoint(3) and (env["node"], env["y0"], env["apply_at"]) == (3, 0.5, 40)
    assert push_signed(env, bytes(16)) and not push_signed(dict(env, apply_at=41), bytes(16))
    assert not push_signed(env, bytes(range(16)))


def test_issued_ms_is_the_clock_in_ms_and_strictly_increasing_even_when_the_clock_steps_back(monkeypatch):
    monkeypatch.setattr(sl, "_issued", [0])          # this process's later pushes keep the real clock
    first = sl.issue_ms(lambda: 4_000_000_000.0)
    assert first == 4_000_000_000_000
    assert sl.issue_ms(lambda: 3_000_000_000.0) == first + 1 and sl.issue_ms(lambda: 3_000_000_000.0) == first + 2
    assert sl.issue_ms(lambda: 5_000_000_000.5) == 5_000_000_000_500


def test_a_lost_ack_is_confirmed_by_the_state_query_when_the_unit_runs_the_pushed_version():
    s = Session(states=[{"node": 1, "version": 7}])
    ack = sl.push(s, 1, {"version": 7}, timeout_s=0.05)
    assert (ack["ok"], ack["version"], ack["sample"]) == (True, 7, None)
    assert ack["message"] == "ack lost; confirmed by the state query"
    assert ack["request"] == _request(s.sent[0][1]) and ack["latency_s"] >= 0 and ack["reason"] is None


def test_a_lost_ack_is_a_link_error_when_the_unit_runs_another_version():
    s = Session(states=[{"node": 1, "version": 6}])
    with pytest.raises(sl.LinkError, match=r"no unit answered on node 1: no ack for request [0-9a-f]{32}"):
        sl.push(s, 1, {"version": 7}, timeout_s=0.05)


def test_a_node_nobody_subscribes_to_is_a_one_line_link_error():
    s = Session(matching=False)
    with pytest.raises(sl.LinkError, match=r"nothing subscribes to modal-pid/v1/node/1/gainset .*--node 1") as exc:
        sl.push(s, 1, {"version": 7}, timeout_s=0.02)
    assert "\n" not in str(exc.value) and not s.sent and all(e.undeclared for e in s.entities)


def test_a_push_the_unit_would_refuse_is_not_sent_at_all():
    s = Session()
    with pytest.raises(ValueError, match="'apply_at' a sample number >= 0"):
        sl.push(s, 1, {"version": 7}, apply_at=-1, timeout_s=0.05)
    assert not s.sent and not s.entities


def test_the_no_unit_hint_names_the_port_the_environment_sets(monkeypatch):
    monkeypatch.setenv("MODAL_PID_ZENOH_PORT", "7511")
    with pytest.raises(sl.LinkError, match=r"default tcp/127\.0\.0\.1:7511 from \$MODAL_PID_ZENOH_PORT\)$"):
        sl.push(Session(matching=False), 1, {"version": 7}, timeout_s=0.02)
    with pytest.raises(sl.LinkError, match=r"no ack .*default tcp/127\.0\.0\.1:7511 from \$MODAL_PID_ZENOH_PORT\)$"):
        sl.push(Session(), 1, {"version": 7}, timeout_s=0.02)
    monkeypatch.delenv("MODAL_PID_ZENOH_PORT")
    assert sl.no_unit_hint(3).endswith("--node 3 and the same Zenoh settings (--zenoh-port / --zenoh-config; "
                                       "default tcp/127.0.0.1:7447)")
