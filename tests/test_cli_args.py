"""fieldbus.cliargs: the one error line and the shared flag groups of the three CLIs."""
import argparse

import pytest

from fieldbus import cliargs


def _actions(parser) -> dict:
    return {a.dest: a for a in parser._actions}


@pytest.mark.parametrize("message, line", [
    ("bad thing\nsecond line", "error: bad thing\n"),
    (ValueError("from an exception"), "error: from an exception\n"),
    (ValueError(), "error: failed\n"),
    ("\n  leading blank line", "error: leading blank line\n"),
])
def test_error_prints_one_line_and_returns_the_code(capsys, message, line):
    assert cliargs.error(message) == 2
    assert cliargs.error(message, 1) == 1
    err = capsys.readouterr().err
    assert err == line * 2


def test_zenoh_flags_parse_to_plain_values_on_a_group():
    p = argparse.ArgumentParser()
    cliargs.add_zenoh_args(p.add_argument_group("g"), no_zenoh=True)
    a = p.parse_args([])
    assert (a.no_zenoh, a.zenoh_config, a.zenoh_port) == (False, None, None)
    a = p.parse_args(["--no-zenoh", "--zenoh-config", "z.json5", "--zenoh-port", "7500"])
    assert (a.no_zenoh, a.zenoh_config, a.zenoh_port) == (True, "z.json5", 7500)
    q = argparse.ArgumentParser()
    cliargs.add_zenoh_args(q)
    assert "no_zenoh" not in _actions(q)


def _zenoh_parsers():
    from local_unit.cli import build_parser as unit_parser
    from supervisor.cli import build_parser
    subs = build_parser()._subparsers._group_actions[0].choices
    return {"local-unit": unit_parser(), **{f"supervisor {n}": subs[n] for n in
                                              ("bench", "demo", "push", "setpoint", "status", "watch")}}


def test_every_command_gives_the_zenoh_flags_the_same_name_default_and_help():
    seen = {}
    for name, parser in _zenoh_parsers().items():
        acts = _actions(parser)
        for dest in ("zenoh_config", "zenoh_port"):
            a = acts[dest]
            seen.setdefault(dest, set()).add((tuple(a.option_strings), a.default, a.metavar, a.help))
    assert all(len(v) == 1 for v in seen.values()), seen


def test_the_bus_flags_say_what_their_default_means():
    p = argparse.ArgumentParser()
    cliargs.add_bus_args(p, interface_default="socketcan", channel_default="vcan0")
    acts = _actions(p)
    assert acts["interface"].option_strings == ["-i", "--interface"] and acts["interface"].default is None
    assert acts["channel"].help == "python-can channel (default: vcan0)"
    assert p.parse_args(["-i", "virtual", "-c", "x"]).channel == "x"


def _with_reader_gone(*argv) -> tuple[int, str]:
    """Run ``python *argv`` with its stdout a pipe whose read end is closed before it writes (``| head`` done)."""
    import os
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=root)
    p.stdout.close()
    err = p.stderr.read().decode()
    return p.wait(timeout=120), err


@pytest.mark.parametrize("argv", [
    ("-m", "supervisor", "design", "--json"),
    ("-m", "plant_sim.cli", "--model", "sopdt", "-i", "virtual", "--steps", "2", "--dac-timeout", "0.01"),
])
def test_a_reader_gone_from_stdout_is_a_quiet_exit_141_not_a_broken_pipe_traceback(argv):
    rc, err = _with_reader_gone(*argv)
    assert (rc, err) == (cliargs.BROKEN_PIPE_EXIT, "")


def test_stdout_gone_returns_its_code_without_a_file_descriptor(capsys):
    assert cliargs.stdout_gone() == 141 and cliargs.stdout_gone(1) == 1
    assert capsys.readouterr() == ("", "")


def test_json_text_is_strict_json_with_non_finite_numbers_as_null():
    import json
    import math
    value = {"a": math.inf, "b": [-math.inf, math.nan, 1.5], "c": (2, "inf"), "d": {"e": float("nan")}, "f": True}
    text = cliargs.json_text(value)
    assert json.loads(text) == {"a": None, "b": [None, None, 1.5], "c": [2, "inf"], "d": {"e": None}, "f": True}
    assert "Infinity" not in text and "NaN" not in text
