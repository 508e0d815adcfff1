"""Nonsense flags to the rig and link commands: a non-zero exit, one ``error:`` line, no traceback, no hang."""
import threading

import pytest

from supervisor.cli import main

LIMIT_S = 60.0          # far more than any refusal takes; a hang fails here instead of blocking the run

CASES = {
    "bench": [["--period", "-1"], ["--period", "nan"], ["--period", "inf"], ["--timeout", "-1"], ["--timeout", "nan"],
              ["--steps", "-5"], ["--loops", "0"], ["--loops", "500"], ["--node", "127", "--loops", "2"],
              ["--deadline", "-1"], ["--deadline", "nan"], ["--bitrate", "0"], ["--bitrate", "1000000000"],
              ["--rt-priority", "0"], ["--setpoint", "nan"], ["--setpoint", "1e300"], ["--setpoint", "inf"],
              ["--push-at", "x", "g.json"], ["--push-at", "3", "/nonexistent/g.json"], ["--setpoint-at", "-1", "1"],
              ["--setpoint-at", "3", "nan"], ["--zenoh-port", "0"], ["--zenoh-port", "99999"], ["--node", "0"],
              ["-i", "nosuch"], ["--trace", "/nonexistent/dir/t.csv", "--steps", "3"],
              ["--log", "/nonexistent/dir/bus.asc", "--steps", "3"], ["--steps", "x"]],
    "demo": [["--steps", "0"], ["--real-time", "--period", "-1"], ["--real-time", "--period", "nan"],
             ["--setpoints", "nan", "1"], ["--setpoints", "1", "1e300"], ["--push-at", "-5"],
             ["--out", "/proc/no-such-dir/x"], ["--zenoh-port", "-3"]],
    "status": [["--stale", "-1"], ["--stale", "nan"], ["--wait", "-1"], ["--wait", "nan"], ["--wait", "inf"],
               ["--node", "0"], ["--node", "200"], ["--zenoh-port", "0"], ["--zenoh-config", "/nonexistent.json5"]],
    "watch": [["--period", "0"], ["--period", "nan"], ["--duration", "-1"], ["--duration", "nan"], ["--width", "1"],
              ["--width", "1000000000"], ["--stale", "-1"], ["--node", "0"], ["--zenoh-port", "70000"]],
    "push": [["g.json", "--node", "0"], ["g.json", "--node", "abc"], ["g.json", "--node", "1", "--timeout", "nan"],
             ["g.json", "--node", "1", "--timeout", "-1"], ["g.json", "--node", "1", "--apply-at", "-1"],
             ["/nonexistent/g.json", "--node", "1"], ["g.json", "--node", "1,2", "--canary", "-1"],
             ["g.json", "--node", "1,2", "--canary", "1", "--soak", "nan"], ["notjson.txt", "--node", "1"],
             ["emptydir", "--node", "1"]],
    "setpoint": [["nan", "--node", "1"], ["inf", "--node", "1"], ["1", "--node", "0"], ["1", "--node", "1", "--timeout", "nan"],
                 ["1", "--node", "1", "--timeout", "0"], ["1", "--node", "1", "--apply-at", "-1"]],
}


def _argv(tmp_path, command, flags):
    (tmp_path / "notjson.txt").write_text("this is not a gain set")
    (tmp_path / "emptydir").mkdir(exist_ok=True)
    fixed = [str(tmp_path / f) if f in ("g.json", "notjson.txt", "emptydir") else f for f in flags]
    return [command, *fixed]


@pytest.mark.parametrize("command, flags", [(c, f) for c, fs in CASES.items() for f in fs],
                         ids=[f"{c} {' '.join(f)}" for c, fs in CASES.items() for f in fs])
def test_nonsense_flags_exit_non_zero_with_one_error_line(tmp_path, capsys, command, flags):
    from zenoh_helpers import make_doc
    from contract import gainset
    (tmp_path / "g.json").write_text(gainset.dumps(make_doc(2)))
    result = {}

    def call():
        try:
            result["rc"] = main(_argv(tmp_path, command, flags))
        except SystemExit as exc:          # argparse's own refusals (a value that is not a number)
            result["rc"] = exc.code
        except BaseException as exc:       # noqa: B036 - any escape is the failure under test
            result["exc"] = exc
    t = threading.Thread(target=call, daemon=True)
    t.start()
    t.join(LIMIT_S)
    assert not t.is_alive(), f"still running after {LIMIT_S:g} s"
    err = capsys.readouterr().err
    assert "exc" not in result, repr(result.get("exc"))
    assert result["rc"] not in (0, None) and "Traceback" not in err, err
    errors = [line for line in err.splitlines() if line.startswith("error:") or ": error:" in line]
    assert len(errors) == 1, err
