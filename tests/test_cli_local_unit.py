"""``local-unit`` (local_unit.cli): flags, one-line errors, a run on the virtual bus, its summary line."""
import json
import threading
import uuid

import can
import pytest

from contract import gainset
from local_unit import cli
from loophelpers import ADC, DAC, A, B, C, paper_doc, paper_gainset
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO
from supervisor.intsim import simulate_integer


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


@pytest.mark.parametrize("flags, text", [(["--fault-limit", "0"], "fault_limit: expected an integer >= 1, found 0"),
                                         (["--adc-timeout", "0"], "--adc-timeout: expected seconds in (0, 3600], found 0"),
                                         (["--max-samples", "0"], "--max-samples: expected an integer 1..2147483647, "
                                                                  "found 0")])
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
