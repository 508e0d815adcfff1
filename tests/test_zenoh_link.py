"""The unit's Zenoh link (local_unit.zenoh_link) against the supervisor's (supervisor.link), over loopback TCP.

The Unit is fed by hand from the test thread, frame by frame, so every "applied at a
sample boundary" claim is checked against the exact sample it was applied at.
"""
import contextlib
import copy
import io
import json
import math
import threading

import pytest

from contract import gainset, keys
from contract.messages import Reason
from contract.scaling import Converter
from fieldbus.keyfile import KeyFileError, read_key_file
from fieldbus.zenoh_session import ZenohLinkError, default_config, open_session
from local_unit.rings import AckQueue
from local_unit.staged import AckRecord
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from supervisor import link as sl
from supervisor.intsim import simulate_integer
from zenoh_helpers import ADC, DAC, A, B, C, F, K_R1, free_port, make_doc, make_gs, plant_io, step, wait_until

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


@pytest.fixture
def env():
    """A unit (active version 5, HMAC key set) with its link, and a supervisor session; one free port."""
    port = free_port()
    with contextlib.ExitStack() as stack:
        unit = Unit(make_gs(5, key=KEY), setpoint=1.0)
        us = stack.enter_context(open_session(port=port))
        lk = stack.enter_context(ZenohLink(unit, us, key=KEY, telemetry_period_s=0.05))
        sup = stack.enter_context(open_session(port=port))
        yield type("Env", (), {"unit": unit, "link": lk, "sup": sup, "io": plant_io(), "port": port})


class Acks:
    """Every ack on node 1's ack key."""

    def __init__(self, session):
        self.items = []
        self.sub = session.declare_subscriber(keys.ack(1), lambda s: self.items.append(json.loads(s.payload.to_bytes())))

    def get(self, request, timeout_s=5.0):
        return wait_until(lambda: next((a for a in self.items if a["request"] == request), None), timeout_s,
                          f"ack of {request}")


def raw_push(session, payload: bytes, key=None):
    pub = session.declare_publisher(key or keys.gainset(1))
    wait_until(lambda: pub.matching_status.matching, 5, "the unit's subscriber")
    pub.put(payload)
    pub.undeclare()


def envelope(doc, request="req-1", apply_at=None) -> bytes:
    return json.dumps({"request": request, "apply_at": apply_at, "gainset": doc}).encode()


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


def test_valid_push_is_acked_only_after_the_loop_applied_it_at_a_sample_boundary(env):
    for l in range(5):
        step(env.unit, env.io, l)
    with sl.send_gainset(env.sup, 1, make_doc(6, key=KEY)) as pend:
        wait_until(lambda: env.unit.inbox.qsize(), 5, "the set to be staged")
        assert pend.wait(0.2) is None             # staged, not applied: no ack yet
        assert env.unit.gs.version == 5
        step(env.unit, env.io, 5)                 # the boundary of sample 5 applies it
        ack = pend.wait(5.0)
    assert (ack["ok"], ack["version"], ack["sample"]) == (True, 6, 5)
    assert env.unit.gs.version == 6 and env.unit.records[-1].version == 6


def test_push_mid_run_with_apply_at_switches_at_exactly_one_boundary_without_a_bump():
    port, switch_at, steps = free_port(), 25, 60
    gs1, doc2 = make_gs(1), make_doc(2, design="r02")
    unit, io = Unit(gs1, setpoint=1.0), plant_io()
    with open_session(port=port) as us, ZenohLink(unit, us, allow_unsigned=True), open_session(port=port) as sup:
        dacs = [step(unit, io, l) for l in range(10)]
        with sl.send_gainset(sup, 1, doc2, apply_at=switch_at) as pend:
            wait_until(lambda: len(unit.inbox), 5, "the set to be staged")
            dacs += [step(unit, io, l) for l in range(10, steps)]
            ack = pend.wait(5.0)
    ref = simulate_integer(gs1, A, B, C, ADC, DAC, steps, setpoint=1.0, switches=[(switch_at, gainset.parse(doc2))])
    assert dacs == ref["dac"].tolist()
    assert (ack["ok"], ack["sample"], ack["version"]) == (True, switch_at, 2)
    versions = [r.version for r in unit.records]
    assert versions.index(2) == switch_at and set(versions[switch_at:]) == {2}
    assert abs(dacs[switch_at] - dacs[switch_at - 1]) <= 3


def test_a_staged_set_blocks_only_the_lower_versions_due_after_it_and_says_it_is_staged(env):
    acks = Acks(env.sup)
    raw_push(env.sup, envelope(make_doc(8, key=KEY), "far", apply_at=1000))
    wait_until(lambda: env.link.pending, 5, "v8 to be staged")
    raw_push(env.sup, envelope(make_doc(7, key=KEY), "later", apply_at=1001))
    ack = acks.get("later")
    assert (ack["ok"], ack["reason"]) == (False, "replay")
    assert ack["message"] == "gain set: version 7 is not newer than the staged version 8 (due at sample 1000)"
    raw_push(env.sup, envelope(make_doc(7, key=KEY), "sooner"))    # due first: v8 still follows it
    wait_until(lambda: "sooner" in env.link.pending, 5, "v7 to be staged")
    step(env.unit, env.io, 0)
    assert acks.get("sooner")["ok"] and env.unit.gs.version == 7 and "far" in env.link.pending


def test_a_newer_set_due_sooner_supersedes_a_staged_one_which_is_refused_at_once(env):
    acks = Acks(env.sup)
    raw_push(env.sup, envelope(make_doc(8, key=KEY), "far", apply_at=1000))
    wait_until(lambda: env.link.pending, 5, "v8 to be staged")
    raw_push(env.sup, envelope(make_doc(9, key=KEY), "newer", apply_at=10))
    ack = acks.get("far")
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
    raw_push(env.sup, b'{"request": "sp", "apply_at": %d, "y0": 0.5}' % (APPLY_AT_HORIZON + 1), keys.setpoint(1))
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


def test_setpoint_is_applied_at_a_boundary_and_bad_values_are_rejected(env):
    step(env.unit, env.io, 0)
    result = {}
    t = threading.Thread(target=lambda: result.update(ack=sl.set_setpoint(env.sup, 1, 0.5)))
    t.start()
    wait_until(lambda: env.unit.inbox.qsize(), 5, "the set-point to be staged")
    step(env.unit, env.io, 1)
    t.join(5)
    assert (result["ack"]["ok"], result["ack"]["sample"], result["ack"]["y0"]) == (True, 1, 0.5)
    assert env.unit.y0 == 0.5
    acks = Acks(env.sup)
    for req, body, reason in (("nan", b'{"request": "nan", "y0": NaN}', "malformed"),
                              ("str", b'{"request": "str", "y0": "1.0"}', "malformed"),
                              ("far", b'{"request": "far", "y0": 100.0}', "range")):
        raw_push(env.sup, body, keys.setpoint(1))
        assert acks.get(req)["reason"] == reason
    assert env.unit.y0 == 0.5


@pytest.fixture
def coded(env):
    """The env with the unit's acks in a fresh AckQueue the test fills by hand (the loop is never stepped)."""
    env.unit.acks, env.link.log = AckQueue(8), io.StringIO()
    return env


def _staged(env, kind, body):
    pend = sl.Pending(env.sup, 1, kind, keys.gainset(1) if kind == "gainset" else keys.setpoint(1), body)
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


def test_state_queryable_answers_the_active_gain_set_and_mode(env):
    for l in range(3):
        step(env.unit, env.io, l)
    st = sl.query_state(env.sup, 1, timeout_s=2.0)[1]
    assert (st["version"], st["mode"], st["sample"], st["gainset"]["version"]) == (5, 0, 2, 5)
    assert st["gainset"]["checksum"] == env.unit.gs.checksum


def test_telemetry_carries_engineering_values_and_is_rate_limited(env):
    cache = sl.TelemetryCache(env.sup, 1)
    try:
        for l in range(200):
            step(env.unit, env.io, l)
        wait_until(lambda: cache.latest.get(1, {}).get("sample") == 199, 5, "telemetry of the last sample")
        tel = cache.latest[1]
        assert tel["y"] == pytest.approx(ADC.to_value(tel["adc"])) and tel["y"] == pytest.approx(1.0, abs=0.01)
        assert tel["u"] == pytest.approx(DAC.to_value(tel["dac"]))
        assert env.link.counts["telemetry"] < 200 and cache.age_s(1) < 5
    finally:
        cache.close()


def test_liveliness_token_lives_as_long_as_the_link(env):
    assert sl.units_alive(env.sup) == {1}
    watcher = sl.AliveWatcher(env.sup)
    try:
        wait_until(lambda: 1 in watcher.alive, 5, "the token")
        env.link.close()
        env.link.close()                           # safe twice
        wait_until(lambda: 1 not in watcher.alive, 5, "the token to go")
    finally:
        watcher.close()


def test_default_config_is_peer_loopback_only_with_multicast_off():
    conf = default_config(7447)
    eps = conf["listen"]["endpoints"] + conf["connect"]["endpoints"]
    assert conf["mode"] == "peer" and conf["scouting"]["multicast"]["enabled"] is False
    assert all(e.startswith("tcp/127.0.0.1:") for e in eps)
    assert "tcp/127.0.0.1:7447#exit_on_failure=false" in conf["listen"]["endpoints"]
    assert "tcp/127.0.0.1:0" in conf["listen"]["endpoints"]
    assert default_config(7447, listen=False)["listen"]["endpoints"] == ["tcp/127.0.0.1:0"]


def test_a_user_config_that_leaves_multicast_on_is_warned_about(tmp_path, capsys):
    path = tmp_path / "z.json5"
    path.write_text('{mode: "peer", listen: {endpoints: ["tcp/127.0.0.1:%d"]}}' % free_port())
    with open_session(str(path)):
        pass
    assert "multicast" in capsys.readouterr().err


def test_a_port_held_by_a_program_that_is_not_zenoh_gives_a_one_line_error():
    import socket
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen()
        with pytest.raises(ZenohLinkError, match=r"does not answer Zenoh.*--zenoh-port") as exc:
            open_session(port=srv.getsockname()[1], strict=True)
    assert "\n" not in str(exc.value)


def test_unreadable_zenoh_config_and_bad_port_are_one_line_errors(tmp_path):
    with pytest.raises(ZenohLinkError, match="expected a JSON5 file, found none"):
        open_session(str(tmp_path / "missing.json5"))
    bad = tmp_path / "bad.json5"
    bad.write_text("{mode: 'peer', listen: {")
    with pytest.raises(ZenohLinkError, match="bad.json5"):
        open_session(str(bad))
    with pytest.raises(ZenohLinkError, match="expected an integer 1..65535, found 70000"):
        open_session(port=70000)


def test_key_file_is_hex_or_raw_bytes_and_at_least_16_bytes(tmp_path):
    hexfile, raw, short = tmp_path / "k.hex", tmp_path / "k.bin", tmp_path / "k.short"
    hexfile.write_text(KEY.hex() + "\n")
    raw.write_bytes(b"\xff" * 20)
    short.write_text("abcd")
    for p in (hexfile, raw, short):
        p.chmod(0o600)
    assert read_key_file(hexfile) == KEY and read_key_file(raw) == b"\xff" * 20
    with pytest.raises(KeyFileError, match="at least 16 bytes, found 2"):
        read_key_file(short)


def test_acl_example_parses_and_only_the_supervisor_may_write_gain_sets(tmp_path):
    import pathlib

    import zenoh
    ex = pathlib.Path(__file__).resolve().parent.parent / "examples"
    port = free_port()
    conf = zenoh.Config.from_file(str(ex / "zenoh-acl.json5"))
    assert json.loads(conf.get_json("access_control/enabled")) is True
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(ex / "zenoh-credentials.txt")))

    def client(user):
        c = zenoh.Config.from_file(str(ex / "zenoh-acl-supervisor.json5"))
        c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        c.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": f"{user}-example-password"}))
        return c
    unit = Unit(make_gs(1), setpoint=1.0)
    io = plant_io()
    with zenoh.open(conf) as us, ZenohLink(unit, us, allow_unsigned=True), zenoh.open(client("observer")) as obs, \
            zenoh.open(client("supervisor")) as sup:
        wait_until(lambda: len(us.info.peers_zid()) == 2, 5, "both clients to connect")
        with sl.send_gainset(obs, 1, make_doc(2)) as pend:       # the observer's put never reaches the unit
            for l in range(5):
                step(unit, io, l)
            assert pend.wait(0.5) is None
        assert unit.gs.version == 1 and not unit.inbox.qsize()
        result = {}
        t = threading.Thread(target=lambda: result.update(ack=sl.push(sup, 1, make_doc(3))))
        t.start()
        wait_until(lambda: unit.inbox.qsize(), 5, "the supervisor's set to be staged")
        step(unit, io, 5)
        t.join(5)
        assert result["ack"]["ok"] and unit.gs.version == 3
        assert sl.query_state(obs, 1)[1]["version"] == 3          # reading is allowed to everyone
    assert not math.isnan(unit.y0)
