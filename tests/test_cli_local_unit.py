"""``local-unit`` (local_unit.cli): flags, one-line errors, a run on the virtual bus, its summary line, its key."""
import contextlib
import json
import os
import threading
import time
import uuid

import can
import pytest

from clihelpers import check_refused
from contract import gainset
from fieldbus import keyfile
from fieldbus.zenoh_session import open_session
from local_unit import cli
from loophelpers import ADC, DAC, A, B, C, paper_doc, paper_gainset
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO
from supervisor import link as sl
from supervisor.intsim import simulate_integer
from zenoh_helpers import free_port, make_doc


@pytest.fixture
def gs_file(tmp_path):
    path = tmp_path / "gs.json"
    path.write_text(gainset.dumps(paper_doc("r02")))
    return str(path)


def _one_error_line(capsys):
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


def _run_with_plant(argv, steps, channel, **plant_kw):
    """main(argv) in a thread (as the unit) against a lockstep plant node; returns (rc, plant node)."""
    result = {}
    t = threading.Thread(target=lambda: result.setdefault("rc", cli.main(argv)))
    with can.Bus(interface="virtual", channel=channel) as pbus:
        t.start()
        while not (m := pbus.recv(5.0)) or m.arbitration_id != 0x701:   # the unit's boot-up heartbeat
            assert t.is_alive()
        pn = PlantNode(pbus, {1: PlantIO(LinearPlant(A, B, C), ADC, DAC, **plant_kw)})
        pn.lockstep(steps)
        t.join(10)
    return result.get("rc"), pn


def test_local_unit_runs_the_loop_and_prints_a_json_summary(gs_file, capsys, tmp_path):
    channel = f"cli-{uuid.uuid4().hex}"
    log = tmp_path / "unit.asc"
    rc, pn = _run_with_plant(["--gainset", gs_file, "--setpoint", "1", "-i", "virtual", "-c", channel,
                              "--max-samples", "25", "--log", str(log)], 25, channel)
    assert rc == 0
    ref = simulate_integer(paper_gainset("r02"), A, B, C, ADC, DAC, 25, setpoint=1.0)
    assert [dac for _, _, dac in pn.trace[1]] == ref["dac"].tolist()
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["local_unit"]
    assert summary["samples"] == 25 and summary["node"] == 1 and summary["last_sample"] == 24
    assert sum(summary["faults"].values()) == 0
    text = log.read_text()
    assert " 281 " in text and " 301 " in text            # ADC received and DAC sent, in the ASC log


def test_node_flag_refuses_a_gain_set_made_for_another_node(gs_file, capsys):
    assert cli.main(["--gainset", gs_file, "--node", "7", "-i", "virtual", "--no-zenoh"]) == 2
    err = _one_error_line(capsys)
    assert "gain set: for node 1, this unit is node 7" in err


def test_footprint_flag_prints_the_table(capsys):
    assert cli.main(["--footprint"]) == 0
    out = capsys.readouterr().out
    assert "loop.coef.A" in out and "within 1024 B" in out


def test_missing_gainset_is_a_one_line_error(capsys):
    assert cli.main(["-i", "virtual"]) == 2
    assert "expected --gainset FILE, found none" in _one_error_line(capsys)


def test_bad_gain_file_names_the_file_and_the_fault(tmp_path, capsys):
    doc = paper_doc("r1")
    doc["K"]["q"][0] += 1                      # checksum no longer matches
    path = tmp_path / "tampered.json"
    path.write_text(gainset.dumps(doc))
    assert cli.main(["--gainset", str(path), "-i", "virtual"]) == 2
    err = _one_error_line(capsys)
    assert str(path) in err and "checksum mismatch" in err


def test_unreadable_gain_file_is_named(tmp_path, capsys):
    assert cli.main(["--gainset", str(tmp_path / "nope.json")]) == 2
    assert "nope.json: cannot be read" in _one_error_line(capsys)


def test_udp_multicast_is_refused(gs_file, capsys):
    assert cli.main(["--gainset", gs_file, "-i", "udp_multicast", "-c", "239.74.163.2"]) == 2
    assert "interface 'udp_multicast' is refused" in _one_error_line(capsys)


def test_bad_node_is_refused(gs_file, capsys):
    assert cli.main(["--gainset", gs_file, "--node", "200", "-i", "virtual"]) == 2
    assert "node id: expected an integer 1..127, found 200" in _one_error_line(capsys)


@pytest.mark.parametrize("flags, text", [
    (["--fault-limit", "0"], "fault_limit: expected an integer >= 1, found 0"),
    (["--adc-timeout", "0"], "--adc-timeout: expected seconds in (0, 3600], found 0"),
    (["--max-samples", "0"], "--max-samples: expected an integer 1..2147483647, found 0")])
def test_bad_numbers_are_one_line_errors(gs_file, capsys, flags, text):
    assert cli.main(["--gainset", gs_file, "-i", "virtual", *flags]) == 2
    assert text in _one_error_line(capsys)


def test_unknown_log_suffix_is_an_error(gs_file, capsys, tmp_path):
    assert cli.main(["--gainset", gs_file, "-i", "virtual", "-c", "x", "--log", str(tmp_path / "x.nope")]) == 2
    _one_error_line(capsys)


def test_sigterm_ends_the_process_cleanly_with_its_summary(gs_file, tmp_path):
    import subprocess
    import sys
    import time
    log = tmp_path / "unit.log"
    proc = subprocess.Popen([sys.executable, "-m", "local_unit.cli", "--gainset", gs_file, "-i", "virtual",
                             "-c", "alone", "--log", str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.monotonic() + 60
        while not log.exists():               # the log opens after the SIGTERM handler is in place
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.05)
        proc.terminate()
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert json.loads(out.splitlines()[-1])["local_unit"]["samples"] == 0


# -- nonsense on the command line: one error line, a non-zero exit, never a traceback or a hang --------------

@pytest.fixture(scope="module")
def sweep_files(tmp_path_factory):
    """Files a flag may be given instead of a good one (names -> paths).

    Not /dev/zero: a reader that regressed would fill the memory instead of failing the test.
    """
    d = tmp_path_factory.mktemp("sweep")
    files = {"dir": d, "missing": d / "none.json", "under_file": d / "good.json" / "x.json",
             "fifo": d / "fifo.json", "dev_null": "/dev/null",
             "not_utf8": d / "latin1.json", "empty": d / "empty.json", "list": d / "list.json",
             "deep": d / "deep.json", "unreadable": d / "unreadable.json", "short_key": d / "short.key",
             "huge_key": d / "huge.key", "good": d / "good.json", "no_dir": d / "none" / "x.asc"}
    files["good"].write_text(gainset.dumps(paper_doc("r02")))
    os.mkfifo(files["fifo"])
    files["not_utf8"].write_bytes(b'{"schema": "\xe9"}')
    files["empty"].write_text("")
    files["list"].write_text("[1, 2]")
    files["deep"].write_text("[" * 100_000)
    files["unreadable"].write_text(gainset.dumps(paper_doc("r02")))
    files["unreadable"].chmod(0)
    files["short_key"].write_text("abcd")
    files["huge_key"].write_bytes(b"k" * 100_000)
    return {k: str(v) for k, v in files.items()}


AS_ROOT = os.geteuid() == 0
UNIT_NONSENSE = [
    *[["--adc-timeout", v] for v in ("nan", "inf", "1e300", "0", "-1", "")],
    *[["--heartbeat", v] for v in ("nan", "inf", "0", "-1")],
    *[["--telemetry-period", v] for v in ("nan", "inf", "0", "x")],
    *[["--setpoint", v] for v in ("nan", "inf", "1e300", "-1e300", "4.5", "abc")],
    *[["--node", v] for v in ("0", "-1", "128", "99999999999999999999", "1.5", "")],
    *[["--fault-limit", v] for v in ("0", "-1", "100000", "x")],
    *[["--max-samples", v] for v in ("0", "-5", "99999999999999999999", "inf")],
    ["-i", "nope"], ["-i", ""], ["-c", ""], ["--bogus"], ["--gainset"],
    *[["--gainset", "{%s}" % f] for f in ("dir", "missing", "under_file", "fifo", "dev_null",
                                          "not_utf8", "empty", "list", "deep")],
    *[["--key-file", "{%s}" % f] for f in ("dir", "missing", "fifo", "dev_null", "empty", "short_key", "huge_key")],
    *[["--store", "{%s}" % f] for f in ("dir", "fifo", "dev_null", "no_dir", "under_file")],
    *[["--log", "{%s}" % f] for f in ("dir", "fifo", "no_dir", "good")],
    ["--allow-unsigned", "--key-file", "{short_key}"],
    *[["--zenoh-port", v] for v in ("0", "70000", "x")],                    # these run with the link on
    *[["--zenoh-config", "{%s}" % f] for f in ("dir", "fifo", "missing", "empty", "list")],
    pytest.param(["--gainset", "{unreadable}"], marks=pytest.mark.skipif(AS_ROOT, reason="root reads every file")),
]


@pytest.mark.parametrize("flags", UNIT_NONSENSE, ids=lambda f: " ".join(f) or "''")
def test_nonsense_flags_get_one_error_line_and_a_non_zero_exit_in_bounded_time(flags, sweep_files, capsys):
    flags = [f.format(**sweep_files) for f in flags]
    base = [] if "--gainset" in flags else ["--gainset", sweep_files["good"]]
    link = [] if {"--zenoh-port", "--zenoh-config"} & set(flags) else ["--no-zenoh"]
    check_refused(cli.main, [*base, "-i", "virtual", "-c", f"sweep-{uuid.uuid4().hex}", *link,
                             "--max-samples", "1", *flags], capsys)


@pytest.mark.parametrize("flags, text", [
    (["--adc-timeout", "inf"], "--adc-timeout: expected seconds in (0, 3600], found inf"),
    (["--setpoint", "1e300"], "--setpoint: expected a value in the gain set's ADC span [-2, 4], found 1e+300"),
    (["--node", "0"], "node id: expected an integer 1..127, found 0"),
    (["--gainset", "{fifo}"], "fifo.json: expected a regular file, found a FIFO"),
])
def test_the_values_the_outside_test_found_accepted_are_refused_by_name(flags, text, sweep_files, capsys):
    flags = [f.format(**sweep_files) for f in flags]
    base = [] if "--gainset" in flags else ["--gainset", sweep_files["good"]]
    assert text in check_refused(cli.main, [*base, "-i", "virtual", "--no-zenoh", *flags], capsys)


def test_nonsense_in_a_real_process_exits_2_with_one_line(sweep_files):
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "local_unit.cli", "--gainset", sweep_files["good"], "-i", "virtual",
                          "--no-zenoh", "--adc-timeout", "inf"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr == "error: --adc-timeout: expected seconds in (0, 3600], found inf\n"


# -- the key: a unit without one refuses every pushed set unless --allow-unsigned ----------------------------

@contextlib.contextmanager
def _unit_on_zenoh(argv, steps):
    """main(argv + Zenoh on a free port) in a thread, up to its boot heartbeat; yields (port, plant node, out)."""
    port, channel, out = free_port(), f"key-{uuid.uuid4().hex}", {}
    t = threading.Thread(target=lambda: out.setdefault("rc", cli.main(
        [*argv, "-i", "virtual", "-c", channel, "--zenoh-port", str(port), "--max-samples", str(steps)])))
    with can.Bus(interface="virtual", channel=channel) as pbus:
        t.start()
        while not (m := pbus.recv(5.0)) or m.arbitration_id != 0x701:
            assert t.is_alive()
        pn = PlantNode(pbus, {1: PlantIO(LinearPlant(A, B, C), ADC, DAC)})
        yield port, pn, out
        done = pn.stats["samples"]
        pn.lockstep(steps - done, first=done)          # the unit exits after its last sample
        t.join(20)


def _push_during(port, pn, doc):
    """Push ``doc`` from a supervisor session and run one sample once it is refused or staged; the ack."""
    with open_session(port=port) as sup, sl.send_gainset(sup, 1, doc) as pend:
        deadline = time.monotonic() + 10.0
        while (ack := pend.poll()) is None and sl.query_state(sup, 1).get(1, {}).get("pending", 0) < 1:
            assert time.monotonic() < deadline, "the push was neither refused nor staged"
        pn.lockstep(1, first=pn.stats["samples"])
        return ack or pend.wait(10.0)


def test_a_unit_without_a_key_refuses_an_unsigned_push_and_says_what_to_do(gs_file, capsys):
    with _unit_on_zenoh(["--gainset", gs_file], 5) as (port, pn, out):
        ack = _push_during(port, pn, make_doc(2))
    assert ack["ok"] is False and ack["reason"] == "signature"
    assert "has no key" in ack["message"] and "--allow-unsigned" in ack["message"]
    assert out["rc"] == 0 and json.loads(capsys.readouterr().out.splitlines()[-1])["local_unit"]["version"] == 1


def test_allow_unsigned_takes_an_unsigned_push_as_before(gs_file, capsys):
    with _unit_on_zenoh(["--gainset", gs_file, "--allow-unsigned"], 5) as (port, pn, out):
        ack = _push_during(port, pn, make_doc(2))
    assert ack["ok"] is True and ack["version"] == 2
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["local_unit"]["version"] == 2


def test_a_unit_uses_the_default_key_when_it_is_there(gs_file, capsys):
    key = bytes.fromhex(keyfile.generate().read_text())
    with _unit_on_zenoh(["--gainset", gs_file], 8) as (port, pn, out):
        refused = _push_during(port, pn, make_doc(2))
        applied = _push_during(port, pn, make_doc(3, key=key))
    assert refused["ok"] is False and refused["reason"] == "signature" and "signature" in refused["message"]
    assert applied["ok"] is True and applied["version"] == 3


def test_the_key_flags_resolve_to_the_key_the_unit_uses(tmp_path, capsys):
    default = keyfile.generate()
    mine = tmp_path / "mine.key"
    mine.write_bytes(b"\x07" * 16)
    parse = cli.build_parser().parse_args
    assert cli.unit_key(parse([])) == bytes.fromhex(default.read_text())
    assert cli.unit_key(parse(["--key-file", str(mine)])) == b"\x07" * 16
    assert cli.unit_key(parse(["--allow-unsigned"])) is None
    assert f"the default key {default} is not used" in capsys.readouterr().err
