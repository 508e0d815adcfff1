"""Manual mode on the unit (issue 11, part 1): bumpless both ways, clamping, the lease, ADC loss, signing.

The unit is stepped frame by frame on the paper's plant (``unithelpers.Bench``); the
expected outputs come from the test's own converter and the paper's printed K1, not from
the loop under test.
"""
import io
import threading

import pytest

from contract import frames as fr
from contract import gainset, keys
from contract.messages import Reason, encode_push, mode_body, sign_mode
from fieldbus.zenoh_session import open_session
from linkhelpers import KEY, OTHER_KEY, Acks, raw_push
from local_unit import payloads
from local_unit.staged import Control, Staged, StageKind
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from loophelpers import DAC, F, K_R1, A, B, C, ADC, model_dict
from supervisor import link as sl
from supervisor.cli import main
from supervisor.manual import issue_ms, set_mode
from supervisor.quantise import quantise
from unithelpers import Bench, emcy_codes
from zenoh_helpers import free_port, step, wait_until


def manual(unit, u, lease=1000, token="m"):
    unit.stage(Staged(StageKind.MODE, u, None, token, lease=lease))


def auto(unit, token="a"):
    unit.stage(Staged(StageKind.MODE, None, None, token))


def settle(b, n=200):
    for _ in range(n):
        dac, _ = b.good_sample()
    return dac


def test_auto_to_manual_the_output_jumps_only_to_the_asked_u_and_stays():
    b = Bench()
    before = settle(b, 60).value
    manual(b.unit, 0.3)
    dacs = [b.good_sample()[0].value for _ in range(30)]
    assert before != DAC.to_counts(0.3)
    assert dacs == [DAC.to_counts(0.3)] * 30
    assert b.unit.control is Control.MANUAL and b.unit.records[-1].control == Control.MANUAL
    rec = b.unit.acks.pop()
    assert (rec.token, rec.ok, rec.value, rec.sample) == ("m", True, DAC.to_counts(0.3), 60)


def test_manual_to_auto_moves_the_output_by_one_velocity_step_from_the_manual_output():
    # the plant settles at y = G(1) u under the manual output, so the observer's estimate stands
    # still and the first automatic increment is K1 (y0 - y) of (2.12), in DAC counts
    b = Bench(setpoint=1.0)
    manual(b.unit, 0.3)
    held = settle(b, 200).value
    y = ADC.to_value(b.io.sample(b.l))
    auto(b.unit)
    first = b.good_sample()[0].value
    expected = K_R1[0] * (1.0 - y) / DAC.lsb
    assert abs((first - held) - expected) <= 2, (first - held, expected)
    assert b.unit.control is Control.AUTO


def test_return_to_auto_at_the_steady_output_continues_like_a_unit_that_was_in_auto_all_along():
    ref = Bench(setpoint=1.0)
    steady = settle(ref, 300).value
    b = Bench(setpoint=1.0)
    manual(b.unit, DAC.to_value(steady))
    settle(b, 300)
    auto(b.unit)
    after = [b.good_sample()[0].value for _ in range(20)]
    assert max(abs(d - steady) for d in after) <= 2, (steady, after)


def test_a_manual_output_is_clamped_to_the_gain_sets_limits():
    doc = quantise(A, B, C, K_R1, F, adc=ADC, dac=DAC, u_min=-1.0, u_max=1.0, node=1, version=1,
                   design={"model": model_dict()})
    b = Bench()
    b.unit = Unit(gainset.parse(doc), setpoint=1.0)
    manual(b.unit, 1.7)
    assert b.good_sample()[0].value == DAC.to_counts(1.0)
    assert b.unit.acks.pop().value == DAC.to_counts(1.0)
    manual(b.unit, -50.0, token="low")
    assert b.good_sample()[0].value == DAC.to_counts(-1.0)


def test_the_lease_runs_out_into_hold_which_keeps_the_output_and_counts_the_lapse():
    b = Bench()
    settle(b, 20)
    manual(b.unit, 0.5, lease=5)
    dacs = [b.good_sample()[0].value for _ in range(12)]
    assert dacs == [DAC.to_counts(0.5)] * 12
    assert [r.control for r in list(b.unit.records)[-12:]] == [Control.MANUAL] * 5 + [Control.HOLD] * 7
    assert b.unit.control is Control.HOLD and b.unit.faults["lease"] == 1
    assert b.unit.fault_counts() == {"lease": 1}                  # one lapse, counted once, nothing else
    assert b.unit.records[-1].faults["lease"] == 1                # and carried by the records (telemetry)


def test_a_new_manual_request_renews_the_lease():
    b = Bench()
    manual(b.unit, 0.5, lease=5)
    for _ in range(4):
        b.good_sample()
    manual(b.unit, 0.5, lease=5, token="again")
    for _ in range(4):
        b.good_sample()
    assert b.unit.control is Control.MANUAL and b.unit.faults["lease"] == 0
    b.good_sample()
    assert b.unit.control is Control.HOLD and b.unit.faults["lease"] == 1


def test_auto_from_hold_is_bumpless_too():
    b = Bench(setpoint=1.0)
    manual(b.unit, 0.3, lease=3)
    held = settle(b, 200).value
    assert b.unit.control is Control.HOLD
    y = ADC.to_value(b.io.sample(b.l))
    auto(b.unit)
    assert abs((b.good_sample()[0].value - held) - K_R1[0] * (1.0 - y) / DAC.lsb) <= 2


def test_adc_loss_in_manual_holds_then_drives_the_safe_output_and_stays_there_in_hold():
    b = Bench(fault_limit=3)
    manual(b.unit, 0.5)
    settle(b, 10)
    outs = []
    for _ in range(3):
        b.sync()
        outs.append(b.finish(b.unit.expire()))
    assert [d.value for d, _ in outs[:2]] == [DAC.to_counts(0.5)] * 2 and outs[0][0].held
    safe, frames = outs[2]
    assert safe.safe and safe.value == DAC.to_counts(0.0) and fr.EMCY_SAFE_OUTPUT in emcy_codes(frames)
    dac, frames = b.good_sample()
    assert fr.EMCY_NO_ERROR in emcy_codes(frames)
    assert dac.value == DAC.to_counts(0.0) and b.unit.control is Control.HOLD and b.unit.mode == fr.MODE_NORMAL


def test_telemetry_and_state_name_the_control_state():
    b = Bench()
    manual(b.unit, 0.5, lease=2)
    b.good_sample()
    tel = payloads.telemetry(1, b.unit.latest(), b.unit.gs, 0.0)
    assert (tel["control"], tel["mode"]) == ("manual", 0)
    b.good_sample()
    st = payloads.state(b.unit, 0, None, 0.0)
    assert (st["control"], st["lease_samples"], st["lease_expired"]) == ("hold", 0, 1)
    assert st["faults"] == {"lease": 1}


def test_status_and_watch_show_manual_and_m_hold_in_the_mode_column_and_faults_first():
    from supervisor.cli.status import row
    from supervisor.cli.watch import table
    from supervisor.link import TelemetryCache
    rows = {c: row(1, True, {"mode": m, "control": c, "sample": 5}, 0.1, None, 1.0)
            for c, m in (("auto", 0), ("manual", 0), ("hold", 0))}
    assert [rows[c]["mode"] for c in ("auto", "manual", "hold")] == ["normal", "manual", "m-hold"]
    assert rows["manual"]["control"] == "manual"
    assert row(1, True, {"mode": 2, "control": "manual"}, 0.1, None, 1.0)["mode"] == "safe"
    cache = TelemetryCache(None)
    cache.add({"node": 1, "sample": 3, "mode": 0, "control": "manual", "y": 0.1, "u": 0.2, "y0": 1.0})
    assert " manual " in table(cache, [1], 10, 1.0, "_.-")[1]


# -- over Zenoh -----------------------------------------------------------------------------

def _pushed(env, body, apply_at=None, request="r1"):
    raw_push(env.sup, encode_push(request, apply_at, body).encode(), keys.mode(1))


def test_an_unsigned_or_otherwise_signed_mode_push_is_refused_and_changes_nothing(env):
    acks = Acks(env.sup)
    _pushed(env, mode_body(1, "manual", issue_ms(), u=0.5, lease_s=5.0), request="unsigned")
    _pushed(env, sign_mode(mode_body(1, "manual", issue_ms(), u=0.5, lease_s=5.0), None, OTHER_KEY),
            request="other")
    for req in ("unsigned", "other"):
        ack = acks.get(req)
        assert (ack["ok"], ack["reason"]) == (False, "signature"), ack
    assert "expected the signature of this unit's key" in acks.get("other")["message"]
    assert env.unit.inbox.qsize() == 0 and env.unit.control is Control.AUTO


def test_a_replayed_or_misaddressed_mode_push_is_refused(env):
    acks = Acks(env.sup)
    body = sign_mode(mode_body(1, "auto", issue_ms()), None, KEY)
    _pushed(env, body, request="first")
    wait_until(lambda: env.unit.inbox.qsize(), 5, "the first push to be staged")
    _pushed(env, body, request="again")
    _pushed(env, sign_mode(mode_body(2, "auto", issue_ms()), None, KEY), request="node2")
    assert acks.get("again")["reason"] == "replay" and acks.get("node2")["reason"] == "node"
    _pushed(env, sign_mode(mode_body(1, "auto", issue_ms()), 3, KEY) | {"apply_at": None}, request="tampered")
    assert acks.get("tampered")["reason"] == "signature"


def test_a_unit_without_a_key_refuses_mode_pushes_unless_it_allows_unsigned():
    port = free_port()
    unit = Unit(Bench().gs, setpoint=1.0)
    with open_session(port=port) as us, ZenohLink(unit, us, log=io.StringIO()), open_session(port=port) as sup:
        ack = set_mode(sup, 1, "auto", timeout_s=5.0)
    assert (ack["ok"], ack["reason"]) == (False, "signature") and "--allow-unsigned" in ack["message"]


def _stepping(env, until, start=0):
    """Step the env's unit (a sample each 2 ms) in a thread until ``until()``; returns the thread."""
    def run():
        l = start
        while not until() and l < start + 5000:
            step(env.unit, env.io, l)
            l += 1
            threading.Event().wait(0.002)
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_manual_then_auto_over_zenoh_end_to_end_with_the_lease_in_samples(env):
    done, result = threading.Event(), {}
    t = _stepping(env, done.is_set)
    try:
        result["manual"] = set_mode(env.sup, 1, "manual", u=0.5, lease_s=3.0, key=KEY)
        tel = sl.TelemetryCache(env.sup, 1)
        wait_until(lambda: (tel.latest.get(1) or {}).get("control") == "hold", 5, "the lease to run out")
        tel.close()
        state = sl.query_state(env.sup, 1, timeout_s=2.0)[1]
        result["auto"] = set_mode(env.sup, 1, "auto", key=KEY)
    finally:
        done.set()
        t.join(5)
    ack = result["manual"]
    assert (ack["ok"], ack["kind"], ack["control"]) == (True, "mode", "manual")
    assert ack["u"] == pytest.approx(DAC.to_value(DAC.to_counts(0.5)))
    applied = ack["sample"]                      # the design's dt is 1 s: a 3 s lease is 3 samples
    controls = {r.sample: r.control for r in env.unit.records}
    assert [controls[applied + k] for k in range(4)] == [Control.MANUAL] * 3 + [Control.HOLD]
    assert (state["control"], state["lease_expired"]) == ("hold", 1)
    assert (result["auto"]["ok"], result["auto"]["control"]) == (True, "auto")
    assert env.unit.control is Control.AUTO


def test_cli_manual_and_auto_exit_0_once_applied_and_1_when_refused(env, tmp_path, capsys):
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    key_file.chmod(0o600)
    done = threading.Event()
    t = _stepping(env, done.is_set)
    zenoh = ["--zenoh-port", str(env.port)]
    try:
        assert main(["manual", "--node", "1", "--u", "0.25", "--key-file", str(key_file), *zenoh]) == 0
        assert "node 1 applied manual, u = " in capsys.readouterr().out
        assert env.unit.control is Control.MANUAL
        assert main(["auto", "--node", "1", "--key-file", str(key_file), *zenoh]) == 0
        assert main(["auto", "--node", "1", *zenoh]) == 1          # no key file: unsigned
    finally:
        done.set()
        t.join(5)
    err = capsys.readouterr().err
    assert "error: node 1 rejected auto: signature" in err and env.unit.control is Control.AUTO


@pytest.mark.parametrize("argv, found", [(["--u", "nan"], "--u: expected a finite number, found nan"),
                                         (["--u", "1", "--lease", "0"], "--lease: expected seconds in (0, 3600]"),
                                         (["--u", "1", "--node", "0"], "--node: expected 1..127, found 0")])
def test_cli_manual_refuses_bad_flags_with_one_line(argv, found, capsys):
    argv = ["manual", *(["--node", "1"] if "--node" not in argv else []), *argv]
    assert main(argv) == 2
    assert found in capsys.readouterr().err


def test_a_mode_push_is_a_reason_coded_refusal_not_a_crash_when_malformed(env):
    acks = Acks(env.sup)
    raw_push(env.sup, b'{"request": "bad", "apply_at": null, "node": 1, "mode": "manual", "issued_ms": 1, '
                      b'"u": 0.5, "lease_s": -1}', keys.mode(1))
    ack = acks.get("bad")
    assert (ack["ok"], ack["reason"]) == (False, Reason.MALFORMED.wire) and "lease_s" in ack["message"]


def test_a_mode_push_and_its_ack_round_trip_through_the_contract():
    from contract.messages import Ack, MessageError, decode_push, mode_signed
    body = sign_mode(mode_body(4, "manual", 1234, u=0.5, lease_s=2.0), 9, KEY)
    request, env = decode_push(encode_push("m-1", 9, body).encode(), "mode")
    assert request == "m-1" and mode_signed(env, KEY) and not mode_signed(env, OTHER_KEY)
    assert not mode_signed(dict(env, u=0.6), KEY)                     # the signature covers u
    ack = Ack("m-1", "mode", True, 3, sample=10, control="manual", u=0.5)
    assert Ack.from_json(ack.to_json()) == ack and ack.to_dict()["control"] == "manual"
    with pytest.raises(MessageError, match="mode: expected no 'u' or 'lease_s' with 'auto'"):
        decode_push(encode_push("m-2", None, {"node": 4, "mode": "auto", "issued_ms": 1}).encode()[:-1]
                    + b', "u": 1.0}', "mode")
    with pytest.raises(MessageError, match="mode: expected 'manual' or 'auto' as 'mode', found 'cruise'"):
        encode_push("m-3", None, {"node": 4, "mode": "cruise", "issued_ms": 1})
