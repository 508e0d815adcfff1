"""``supervisor push`` / ``setpoint`` / ``status`` / ``watch`` against units in threads and in other processes."""
import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import threading


from contract import gainset
from fieldbus.zenoh_session import open_session
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from supervisor import link as sl
from supervisor.cli import main
from supervisor.cli.status import collect
from supervisor.cli.watch import ASCII, BLOCKS, sparkline, watch
from zenoh_helpers import Driver, free_port, make_doc, make_gs, wait_until

HELPER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "zenoh_helpers.py")
KEY = bytes(range(32))


@contextlib.contextmanager
def running_unit(port, version=1, key=None, node=1):
    """A unit with its link, stepped every 5 ms by a fake driver thread."""
    unit = Unit(make_gs(version, node=node, key=key), setpoint=1.0)
    with open_session(port=port) as s, ZenohLink(unit, s, key=key, telemetry_period_s=0.05, log=io.StringIO(),
                                                 allow_unsigned=key is None) as lk, \
            Driver(unit, 0.005) as drv:
        yield unit, lk, drv


def write(tmp_path, doc, name="g.json"):
    p = tmp_path / name
    p.write_text(gainset.dumps(doc))
    return str(p)


def unit_process(port, gainset_path, node=1):
    p = subprocess.Popen([sys.executable, HELPER, "--port", str(port), "--node", str(node),
                          "--gainset", gainset_path, "--period", "0.01"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    assert line.startswith("ready"), line + p.stderr.read()
    return p


def stop(p):
    if p.poll() is None:
        p.send_signal(signal.SIGCONT)
        p.kill()
    p.wait(10)


def test_push_exits_0_once_the_unit_applied_the_set(tmp_path, capsys):
    port = free_port()
    with running_unit(port) as (unit, _, _):
        rc = main(["push", "--node", "1", write(tmp_path, make_doc(2)), "--zenoh-port", str(port)])
        out = capsys.readouterr().out
        assert rc == 0 and unit.gs.version == 2
        assert "node 1 applied gain set version 2 at sample" in out


def test_push_prints_the_units_reason_and_exits_1_when_rejected(tmp_path, capsys):
    port = free_port()
    with running_unit(port, version=3) as (unit, _, _):
        rc = main(["push", "--node", "1", write(tmp_path, make_doc(2)), "--zenoh-port", str(port)])
        err = capsys.readouterr().err
    assert rc == 1 and unit.gs.version == 3
    assert err.startswith("error: node 1 rejected gain set: replay (version 2 is not newer") and err.count("\n") == 1


def test_push_with_no_unit_on_the_node_says_so_in_one_line(tmp_path, capsys):
    port = free_port()
    with running_unit(port):
        rc = main(["push", "--node", "9", write(tmp_path, make_doc(2, node=9)), "--zenoh-port", str(port),
                   "--timeout", "0.5"])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1
    assert "no unit answered on node 9" in err and "--node 9" in err


def test_push_refuses_a_set_level1_verification_rejects_unless_forced(tmp_path, capsys):
    port = free_port()
    doc = make_doc(2)
    doc["design"] = dict(doc["design"], r=0.2, alpha=0.8)     # claims the disk its gains do not meet
    path = write(tmp_path, gainset.seal(doc))
    with running_unit(port) as (unit, _, _):
        rc = main(["push", "--node", "1", path, "--zenoh-port", str(port)])
        assert rc == 1 and unit.gs.version == 1
        assert "level-1 verification refused" in capsys.readouterr().err
        assert main(["push", "--node", "1", path, "--zenoh-port", str(port), "--force"]) == 0
        assert unit.gs.version == 2


def test_push_refuses_another_nodes_file_unless_forced(tmp_path, capsys):
    rc = main(["push", "--node", "1", write(tmp_path, make_doc(2, node=2)), "--zenoh-port", str(free_port())])
    assert rc == 1 and "is for node 2, not node 1" in capsys.readouterr().err


def test_push_key_file_signs_the_set_for_a_unit_that_requires_signatures(tmp_path, capsys):
    port, keyfile = free_port(), tmp_path / "key"
    keyfile.write_text(KEY.hex())
    keyfile.chmod(0o600)
    path = write(tmp_path, make_doc(2))                      # unsigned on disk
    with running_unit(port, key=KEY) as (unit, _, _):
        assert main(["push", "--node", "1", path, "--zenoh-port", str(port)]) == 1
        assert "rejected gain set: signature" in capsys.readouterr().err
        assert main(["push", "--node", "1", path, "--zenoh-port", str(port), "--key-file", str(keyfile)]) == 0
        assert unit.gs.version == 2 and unit.gs.doc["signature"].startswith("hmac-sha256:")


def test_push_apply_at_is_acked_at_exactly_that_sample(tmp_path, capsys):
    port, result = free_port(), {}
    with running_unit(port) as (unit, _, drv):
        drv.running.clear()                              # hold the loop so the sample cannot pass meanwhile
        wait_until(lambda: unit.last_sample >= 0, 5, "a first sample")
        at = unit.last_sample + 20
        t = threading.Thread(target=lambda: result.update(rc=main(
            ["push", "--node", "1", write(tmp_path, make_doc(2)), "--zenoh-port", str(port), "--apply-at", str(at)])))
        t.start()
        wait_until(lambda: len(unit.inbox), 10, "the set to be staged")
        drv.running.set()
        t.join(10)
    assert result["rc"] == 0 and f"at sample {at}" in capsys.readouterr().out
    assert [r.version for r in unit.records if r.sample in (at - 1, at)] == [1, 2]


def test_setpoint_exits_0_once_applied_and_1_when_out_of_range(capsys):
    port = free_port()
    with running_unit(port) as (unit, _, _):
        assert main(["setpoint", "--node", "1", "-0.5", "--zenoh-port", str(port)]) == 0
        assert unit.y0 == -0.5 and "applied set-point y0 = -0.5" in capsys.readouterr().out
        assert main(["setpoint", "--node", "1", "99", "--zenoh-port", str(port)]) == 1
        assert "rejected set-point: range" in capsys.readouterr().err and unit.y0 == -0.5


def test_setpoint_signs_with_the_key_file_for_a_unit_with_a_key_and_is_refused_unsigned(tmp_path, capsys):
    port, keyfile = free_port(), tmp_path / "key"
    keyfile.write_text(KEY.hex())
    keyfile.chmod(0o600)
    with running_unit(port, key=KEY) as (unit, lk, _):
        assert main(["setpoint", "--node", "1", "0.25", "--zenoh-port", str(port)]) == 1     # no key file here
        assert "rejected set-point: signature" in capsys.readouterr().err and unit.y0 == 1.0
        assert main(["setpoint", "--node", "1", "0.25", "--zenoh-port", str(port), "--key-file", str(keyfile)]) == 0
        assert unit.y0 == 0.25 and lk.counts["rejected"] == 1


def test_setpoint_signs_with_the_default_key_file_when_there_is_one(capsys):
    from fieldbus import keyfile
    key = keyfile.read_key_file(keyfile.generate())          # the test's own default path (conftest)
    port = free_port()
    with running_unit(port, key=key) as (unit, _, _):
        assert main(["setpoint", "--node", "1", "0.5", "--zenoh-port", str(port)]) == 0
    assert unit.y0 == 0.5 and "applied set-point y0 = 0.5" in capsys.readouterr().out


def test_setpoint_refuses_a_key_file_that_is_not_a_key_with_one_line(tmp_path, capsys):
    bad = tmp_path / "short"
    bad.write_text("abcd")
    assert main(["setpoint", "--node", "1", "0.5", "--key-file", str(bad), "--zenoh-port", str(free_port())]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: key file") and "at least 16 bytes" in err and err.count("\n") == 1


def test_status_json_lists_alive_units_versions_and_fresh_telemetry(tmp_path, capsys):
    port = free_port()
    with running_unit(port, version=4), running_unit(port, version=2, node=2):
        rc = main(["status", "--json", "--zenoh-port", str(port)])
    rows = {r["node"]: r for r in json.loads(capsys.readouterr().out)["units"]}
    assert rc == 0 and set(rows) == {1, 2}
    assert (rows[1]["version"], rows[2]["version"]) == (4, 2)
    assert all(r["alive"] and r["status"] == "ok" and r["telemetry_age_s"] < 1.0 and r["mode"] == "normal"
               for r in rows.values())


def test_status_reflects_a_unit_that_freezes_then_dies(tmp_path, capsys):
    port = free_port()
    holder = unit_process(port, write(tmp_path, make_doc(1, node=2), "h.json"), node=2)    # holds the port
    p = unit_process(port, write(tmp_path, make_doc(1)))
    argv = ["status", "--json", "--node", "1", "--zenoh-port", str(port), "--wait", "1", "--stale", "0.5"]
    try:
        with open_session(port=port) as s:
            watcher, cache = sl.AliveWatcher(s), sl.TelemetryCache(s)       # a long-running supervisor
            assert collect(s, 1.0, 1, 0.5, watcher, cache)[0]["status"] == "ok"
            assert main(argv) == 0 and json.loads(capsys.readouterr().out)["units"][0]["status"] == "ok"
            p.send_signal(signal.SIGSTOP)   # frozen: its lease (3 s) keeps the token, its telemetry ages
            wait_until(lambda: cache.age_s(1) > 0.6, 3, "the telemetry to age")
            row = collect(s, 0.2, 1, 0.5, watcher, cache)[0]
            assert (row["alive"], row["status"]) == (True, "stale") and row["telemetry_age_s"] > 0.5
            assert main(argv) == 1          # a fresh status sees it through the port holder: alive, silent
            fresh = json.loads(capsys.readouterr().out)["units"][0]
            assert (fresh["alive"], fresh["status"], fresh["answered_query"]) == (True, "stale", False)
            p.kill()                        # dead: its socket closes, the token goes at once
            p.wait(10)
            wait_until(lambda: 1 not in watcher.alive, 2, "the token to go")
            row = collect(s, 0.2, 1, 0.5, watcher, cache)[0]
            assert (row["alive"], row["status"]) == (False, "gone") and row["telemetry_age_s"] > 0.5
            watcher.close()
            cache.close()
        assert main(argv) == 1
        row = json.loads(capsys.readouterr().out)["units"][0]
        assert (row["alive"], row["status"], row["telemetry_age_s"]) == (False, "gone", None)
        holder.send_signal(signal.SIGSTOP)  # a frozen port holder: nobody new can join through it
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "does not answer Zenoh" in err and "stopped process" in err
    finally:
        stop(p)
        stop(holder)


def test_watch_without_a_tty_prints_the_table_again_with_ascii_sparklines(capsys):
    port = free_port()
    with running_unit(port), open_session(port=port) as s:
        out = io.StringIO()
        seen = watch(s, node=1, duration=0.8, period=0.2, width=10, out=out, tty=False)
    text = out.getvalue()
    blocks = [b.splitlines() for b in text.split("t=")[1:]]
    assert seen == 1 and len(blocks) >= 2 and "\x1b" not in text
    for block in blocks:
        head, row = block[1], block[2]
        assert head.split()[:4] == ["node", "sample", "version", "mode"] and row.split()[0] == "1"
        assert row.split()[2] == "1" and row.split()[3] == "normal"          # version 1, normal mode
        assert set(row.split("[")[1].split("]")[0]) <= set(ASCII + " ")


def test_watch_on_a_tty_redraws_in_place_with_block_sparklines():
    port = free_port()
    with running_unit(port), open_session(port=port) as s:
        out = io.StringIO()
        assert watch(s, node=1, duration=0.5, period=0.2, width=10, out=out, tty=True) == 1
    frames = out.getvalue().split("\x1b[H\x1b[2J")[1:]
    assert len(frames) >= 2 and frames[-1].splitlines()[1].split()[0] == "1"
    assert set(frames[-1].split("[")[2].split("]")[0]) <= set(BLOCKS + " ")


def test_watch_with_no_telemetry_exits_1_with_one_line(capsys):
    rc = main(["watch", "--node", "5", "--duration", "0.3", "--period", "0.1", "--zenoh-port", str(free_port())])
    assert rc == 1 and "no telemetry from node 5 within 0.3 s" in capsys.readouterr().err


def test_sparkline_scales_min_to_max_and_blanks_missing_points():
    assert sparkline([0, 1, 2, None, 2], 10, "abc") == "abc c"
    assert sparkline([5, 5], 10, "abc") == "aa" and sparkline([], 10) == ""


def test_telemetry_age_is_measured_by_the_supervisor_clock():
    now = [100.0]
    cache = sl.TelemetryCache(None, clock=lambda: now[0])
    cache.add({"node": 3, "sample": 7, "y": 1.0, "u": 0.5})
    now[0] = 102.5
    assert cache.age_s(3) == 2.5 and cache.age_s(4) is None and cache.series(3) == [(7, 1.0, 0.5)]


def test_the_loop_keeps_running_when_the_supervisor_process_is_killed(tmp_path):
    port = free_port()
    script = ("import sys, time; from fieldbus.zenoh_session import open_session; from supervisor import link; "
              "from contract import gainset; doc = gainset.parse(open(sys.argv[2]).read()).doc; "
              "s = open_session(port=int(sys.argv[1])); print('open', flush=True); "
              "print(link.push(s, 1, doc, timeout_s=10)['ok'], flush=True); time.sleep(60)")
    sup = subprocess.Popen([sys.executable, "-c", script, str(port), write(tmp_path, make_doc(2))],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert sup.stdout.readline().strip() == "open"      # the supervisor holds the well-known port
        with running_unit(port) as (unit, _, drv):
            assert sup.stdout.readline().strip() == "True"
            assert unit.gs.version == 2
            sup.kill()
            sup.wait(10)
            before = drv.samples
            wait_until(lambda: drv.samples > before + 100, 10, "100 more samples after the kill")
            assert drv.max_step_s < 0.5             # never blocked on Zenoh
            assert main(["push", "--node", "1", write(tmp_path, make_doc(3), "g3.json"),
                         "--zenoh-port", str(port)]) == 0     # a new supervisor takes the port; the unit re-dials
            assert unit.gs.version == 3
    finally:
        stop(sup)


def test_units_in_two_processes_survive_the_port_holder_being_killed(tmp_path, capsys):
    port = free_port()
    a = unit_process(port, write(tmp_path, make_doc(1), "a.json"), node=1)        # takes the port
    b = unit_process(port, write(tmp_path, make_doc(1, node=2), "b.json"), node=2)
    try:
        assert main(["push", "--node", "2", write(tmp_path, make_doc(2, node=2), "b2.json"),
                     "--zenoh-port", str(port)]) == 0
        a.kill()
        a.wait(10)
        assert main(["push", "--node", "2", write(tmp_path, make_doc(3, node=2), "b3.json"),
                     "--zenoh-port", str(port)]) == 0
        capsys.readouterr()
        assert main(["status", "--json", "--zenoh-port", str(port)]) == 0
        rows = json.loads(capsys.readouterr().out)["units"]
        assert [(r["node"], r["version"], r["status"]) for r in rows] == [(2, 3, "ok")]
    finally:
        stop(a)
        stop(b)


def test_push_refuses_a_set_designed_for_another_model_unless_forced(tmp_path, capsys):
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec, ModelSpec
    port = free_port()
    path = write(tmp_path, build(DesignSpec(model=ModelSpec(kind="sopdt"), version=2)).doc)   # same converters
    with running_unit(port) as (unit, _, _):
        rc = main(["push", "--node", "1", path, "--zenoh-port", str(port)])
        err = capsys.readouterr().err
        assert rc == 1 and unit.gs.version == 1
        assert err.startswith("error: ") and err.count("\n") == 1
        assert "designed for model 'sopdt" in err and "but node 1 runs a set designed for model" in err
        assert main(["push", "--node", "1", path, "--zenoh-port", str(port), "--force"]) == 0
        assert unit.gs.version == 2
