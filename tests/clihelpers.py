"""Test support for the command-line sweeps: run a CLI's ``main(argv)`` with a time bound.

Imported by ``test_cli_local_unit.py`` and ``test_cli_plant_sim.py``.
"""
from __future__ import annotations

import re
import threading
import traceback

SWEEP_TIMEOUT_S = 20.0                                    # a refused flag returns at once; a hang never does
ERROR_LINE = re.compile(r"^(?:[\w-]+: )?error: \S")       # ours, or argparse's "prog: error: ..."


def run_bounded(main, argv, timeout_s: float = SWEEP_TIMEOUT_S) -> dict:
    """``main(argv)`` in a daemon thread: ``{"rc", "raised", "finished"}``.

    ``rc`` is the return value (or ``SystemExit`` code, as argparse exits); ``raised`` the
    traceback text of any other exception; ``finished`` False when it was still running after
    ``timeout_s`` (the thread is left behind: the case hangs).
    """
    out = {"rc": None, "raised": None}

    def target():
        try:
            out["rc"] = main(list(argv))
        except SystemExit as exc:
            out["rc"] = exc.code
        except BaseException:                       # the sweep reports it instead of crashing
            out["raised"] = traceback.format_exc()

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(timeout_s)
    out["finished"] = not t.is_alive()
    return out


def check_refused(main, argv, capsys) -> str:
    """Assert ``main(argv)`` ends in time, non-zero, no traceback, exactly one error line; return that line."""
    got = run_bounded(main, argv)
    err = capsys.readouterr().err
    assert got["finished"], f"{argv}: still running after {SWEEP_TIMEOUT_S} s"
    assert got["raised"] is None, f"{argv}: raised\n{got['raised']}"
    assert got["rc"] not in (0, None), f"{argv}: exit {got['rc']!r}\n{err}"
    lines = [line for line in err.splitlines() if ERROR_LINE.match(line)]
    assert len(lines) == 1 and "Traceback" not in err, f"{argv}: stderr:\n{err}"
    return lines[0]
