"""Field-log replay (supervisor.replay, ``supervisor replay``): the demo's log replays exactly; a change is found."""
import json
import pathlib

import can
import pytest

from contract import frames as fr
from supervisor import replay as rp
from supervisor.cli import main

FIXTURE = pathlib.Path(__file__).parent / "fixtures" / "demo-replay"
LOG = FIXTURE / "bus.asc"
SCHEDULE = ["--setpoint", "1", "--setpoint-at", "40", "1.5"]


def _replay(capsys, log, *extra):
    rc = main(["replay", str(log), "--gainset", str(FIXTURE), *SCHEDULE, "--json", *extra])
    out = capsys.readouterr().out
    return rc, json.loads(out) if out.strip() else None


def _messages():
    return rp.read_log(LOG)


def _write(tmp_path, messages, name="bus.asc"):
    path = tmp_path / name
    with can.Logger(str(path)) as logger:
        for m in messages:
            logger(m)
    return path


def _retyped(messages, kind: str, sample: int, change):
    """The log with the ``kind`` frame of ``sample`` rebuilt by ``change(frame) -> frame`` (CRC made anew)."""
    out = []
    for m in messages:
        if fr.kind_of(m.arbitration_id)[0] == kind:
            f = fr.decode(m.arbitration_id, bytes(m.data))
            if f.sample == sample:
                m = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=False,
                                data=fr.encode(change(f))[1])
        out.append(m)
    return out


def test_the_demo_log_replays_every_dac_frame_exactly_across_the_push_and_the_set_point_step(capsys):
    rc, report = _replay(capsys, LOG)
    assert rc == 0 and report["exact"] is True and report["first_difference"] is None
    assert report["dac_recorded"] == report["dac_replayed"] == report["matched"] == 60
    assert report["versions"] == [[0, 1], [30, 2]] and report["faults"] == {}


def test_without_the_set_point_step_the_replay_departs_at_sample_40(capsys):
    rc = main(["replay", str(LOG), "--gainset", str(FIXTURE), "--setpoint", "1"])
    out = capsys.readouterr().out
    assert rc == 1 and "first difference at sample 40 (DAC frame 40)" in out


def test_a_changed_dac_value_is_reported_at_its_sample(tmp_path, capsys):
    log = _write(tmp_path, _retyped(_messages(), "dac", 17, lambda f: fr.Dac(**{**f.__dict__, "value": f.value + 3})))
    rc, report = _replay(capsys, log)
    d = report["first_difference"]
    assert rc == 1 and d["sample"] == 17 and d["index"] == 17 and report["matched"] == 17
    assert d["recorded"]["value"] == d["replayed"]["value"] + 3


def test_a_dac_frame_with_a_broken_crc_is_a_difference_at_its_sample(tmp_path, capsys):
    msgs = _messages()
    i = next(i for i, m in enumerate(msgs) if fr.kind_of(m.arbitration_id)[0] == "dac" and m.data[4] == 9)
    data = bytearray(msgs[i].data)
    data[0] ^= 0xFF
    msgs[i] = can.Message(timestamp=msgs[i].timestamp, arbitration_id=msgs[i].arbitration_id, data=bytes(data),
                          is_extended_id=False)
    rc, report = _replay(capsys, _write(tmp_path, msgs))
    assert rc == 1 and report["first_difference"]["sample"] == 9
    assert report["first_difference"]["recorded"]["crc_ok"] is False


def test_a_changed_adc_value_changes_the_replayed_dac_from_that_sample_on(tmp_path, capsys):
    log = _write(tmp_path, _retyped(_messages(), "adc", 12, lambda f: fr.Adc(**{**f.__dict__, "value": f.value + 200})))
    rc, report = _replay(capsys, log)
    assert rc == 1 and report["first_difference"]["sample"] == 12


@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_the_same_log_as_blf_or_candump_replays_exactly(tmp_path, capsys, suffix):
    rc, report = _replay(capsys, _write(tmp_path, _messages(), "bus" + suffix))
    assert rc == 0 and report["matched"] == 60


def test_adc_frames_taken_out_of_the_log_make_the_replay_hold_where_the_unit_stepped():
    msgs = _messages()
    cut = next(i for i, m in enumerate(msgs) if fr.kind_of(m.arbitration_id)[0] == "adc" and m.data[4] == 50)
    sets = rp.load_gainsets([FIXTURE])
    report = rp.replay(msgs[:cut] + [m for m in msgs[cut:] if fr.kind_of(m.arbitration_id)[0] != "adc"], sets,
                       setpoint=1.0, setpoints=[(40, 1.5)])
    d = report["first_difference"]
    assert d["sample"] == 50 and d["replayed"]["held"] and not d["recorded"]["held"]


@pytest.mark.parametrize("argv, message", [
    (["nope.asc"], "expected a CAN log file, found no file nope.asc"),
    ([str(FIXTURE / "README.md")], 'unknown log format ".md"'),
    ([str(LOG), "--node", "2"], "holds no DAC frame of node 2"),
    ([str(LOG), "--setpoint-at", "x", "1"], "--setpoint-at: expected a sample number >= 0, found 'x'"),
    ([str(LOG), "--adc-timeout", "nan"], "--adc-timeout: expected finite seconds > 0"),
], ids=["no-file", "not-a-log", "other-node", "bad-sample", "bad-timeout"])
def test_bad_input_is_one_error_line_and_exit_2(capsys, argv, message):
    assert main(["replay", *argv, "--gainset", str(FIXTURE)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and len(err.strip().splitlines()) == 1


def test_a_version_the_log_ran_without_its_gain_set_is_named():
    with pytest.raises(rp.ReplayError, match="carry version 2 from sample 30 on: give its gain set"):
        rp.replay(_messages(), rp.load_gainsets([FIXTURE / "gainset-v1.json"]))


def test_two_sets_with_the_same_low_16_version_bits_are_refused():
    v1 = rp.load_gainsets([FIXTURE / "gainset-v1.json"])[0]
    clash = type(v1)(**{**v1.__dict__, "version": v1.version + (1 << 16)})
    with pytest.raises(rp.ReplayError, match="share version 1"):
        rp.replay(_messages(), [v1, clash])
