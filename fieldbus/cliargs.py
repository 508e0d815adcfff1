"""The command-line toolkit of the three CLIs (``supervisor``, ``local-unit``, ``plant-sim``).

One ``error()`` line, the one JSON form of ``--json`` (:func:`json_text`), the one Zenoh flag group and the
python-can bus flags. These
functions add arguments and print; they never read parsed flags: each CLI maps its
own ``argparse.Namespace`` to plain values.
"""
from __future__ import annotations

import io
import json
import math
import os
import sys

#: The exit status after stdout's reader went away (``... --json | head``): 128 + SIGPIPE, as a shell reports it.
BROKEN_PIPE_EXIT = 141

ZENOH_CONFIG_HELP = "Zenoh's own JSON5 config (default: peer on tcp/127.0.0.1:PORT, multicast off)"
ZENOH_PORT_HELP = "well-known loopback port of the default config (default 7447; the same on every process)"
NO_ZENOH_HELP = "run the unit without its supervisor link"


def error(message, code: int = 2) -> int:
    """Print ``error: <first line of message>`` on stderr and return ``code`` (the exit status).

    Parameters
    ----------
    message : str or Exception
    code : int
        2 for input that cannot be used (the default), 1 for an outcome that failed.
    """
    text = str(message).strip()
    print(f"error: {text.splitlines()[0] if text else 'failed'}", file=sys.stderr)
    return code


def finite_or_null(value):
    """``value`` with every non-finite float (NaN, +-inf) as None, through dicts, lists and tuples."""
    if isinstance(value, dict):
        return {k: finite_or_null(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_null(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def json_text(value, **kw) -> str:
    """``value`` as strict JSON (RFC 8259: no ``NaN`` or ``Infinity``): non-finite numbers are ``null``.

    Every ``--json`` output of the CLIs is made here, so a metric that is infinite (a settling
    time the step never reaches) reads as ``null`` wherever it is printed.
    """
    return json.dumps(finite_or_null(value), allow_nan=False, **kw)


def stdout_gone(code: int = BROKEN_PIPE_EXIT) -> int:
    """After a ``BrokenPipeError`` on stdout: point stdout at the null device and return ``code``, quietly.

    As the Python documentation of ``signal`` recommends for a pipe whose reader closed early
    (``supervisor design --json | head -c 1``): nothing is printed, and the interpreter's last
    flush of stdout at exit finds the null device instead of raising once more.
    """
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, io.UnsupportedOperation):     # no file descriptor (a test's capture): nothing to do
        pass
    return code


def add_zenoh_args(parser, *, no_zenoh: bool = False) -> None:
    """``--zenoh-config FILE``, ``--zenoh-port N`` (and ``--no-zenoh``) on a parser or argument group.

    The flags mean the same on every command: see :func:`fieldbus.zenoh_session.open_session`.
    """
    if no_zenoh:
        parser.add_argument("--no-zenoh", action="store_true", help=NO_ZENOH_HELP)
    parser.add_argument("--zenoh-config", metavar="FILE", default=None, help=ZENOH_CONFIG_HELP)
    parser.add_argument("--zenoh-port", metavar="N", type=int, default=None, help=ZENOH_PORT_HELP)


def add_bus_args(parser, *, interface_default: str = "python-can's config",
                 channel_default: str = "python-can's config") -> None:
    """``-i/--interface`` and ``-c/--channel`` (both default None) on a parser or argument group.

    ``interface_default`` and ``channel_default`` say in the help what None means to this command.
    """
    parser.add_argument("-i", "--interface", default=None, help=f"python-can interface (default: {interface_default})")
    parser.add_argument("-c", "--channel", default=None, help=f"python-can channel (default: {channel_default})")
