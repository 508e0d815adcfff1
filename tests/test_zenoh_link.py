"""The unit's Zenoh link (local_unit.zenoh_link) against the supervisor's (supervisor.link), over loopback TCP.

The Unit is fed by hand from the test thread, frame by frame, so every "applied at a
sample boundary" claim is checked against the exact sample it was applied at. Here: pushes
and set-points applied and acked, the state queryable, telemetry, liveliness, the ACL example.
"""
import json
import math
import threading

import pytest

from contract import gainset, keys
from fieldbus.zenoh_session import open_session
from linkhelpers import KEY, Acks, raw_push, setpoint_push
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from supervisor import link as sl
from supervisor.intsim import simulate_integer
from zenoh_helpers import ADC, DAC, A, B, C, free_port, make_doc, make_gs, plant_io, step, wait_until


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


def test_setpoint_is_applied_at_a_boundary_and_bad_values_are_rejected(env):
    step(env.unit, env.io, 0)
    result = {}
    t = threading.Thread(target=lambda: result.update(ack=sl.set_setpoint(env.sup, 1, 0.5, key=KEY)))
    t.start()
    wait_until(lambda: env.unit.inbox.qsize(), 5, "the set-point to be staged")
    step(env.unit, env.io, 1)
    t.join(5)
    assert (result["ack"]["ok"], result["ack"]["sample"], result["ack"]["y0"]) == (True, 1, 0.5)
    assert env.unit.y0 == 0.5
    acks = Acks(env.sup)
    for req, body, reason in (("nan", b'{"request": "nan", "y0": NaN}', "malformed"),
                              ("str", b'{"request": "str", "y0": "1.0"}', "malformed"),
                              ("far", setpoint_push(100.0, "far"), "range")):
        raw_push(env.sup, body, keys.setpoint(1))
        assert acks.get(req)["reason"] == reason
    assert env.unit.y0 == 0.5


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
