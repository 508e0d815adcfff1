"""Checks of command-line values before a process uses them (``local-unit``, ``plant-sim``).

Each check returns the value or raises ``ValueError`` with one line naming the flag, what
was expected and what was found; the CLI prints it with :func:`fieldbus.cliargs.error`.
They refuse what would otherwise hang or traceback later: NaN or infinite seconds (a
wait that never ends), numbers outside what the chip's fixed-size state holds, empty
names, and files that are not regular files (a FIFO blocks ``open``, ``/dev/zero``
never ends).
"""
from __future__ import annotations

import math
import numbers
import os
import stat

MAX_SECONDS = 3600.0        # the longest timeout or period any flag takes
INT32_MAX = 2**31 - 1       # sample counts: the chip counts in int32


def seconds(value, flag: str, max_s: float = MAX_SECONDS) -> float:
    """``value`` if it is a finite number of seconds in (0, ``max_s``]."""
    if not _real(value) or not 0 < value <= max_s:
        raise ValueError(f"{flag}: expected seconds in (0, {max_s:g}], found {value!r}")
    return float(value)


def integer(value, flag: str, lo: int, hi: int = INT32_MAX) -> int:
    """``value`` if it is an integer in [``lo``, ``hi``]."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not lo <= value <= hi:
        raise ValueError(f"{flag}: expected an integer {lo}..{hi}, found {value!r}")
    return int(value)


def number(value, flag: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    """``value`` if it is a finite number in [``lo``, ``hi``]."""
    if not _real(value) or not lo <= value <= hi:
        span = "a finite number" if (lo, hi) == (-math.inf, math.inf) else f"a number in [{lo:.6g}, {hi:.6g}]"
        raise ValueError(f"{flag}: expected {span}, found {value!r}")
    return float(value)


def name(value, flag: str):
    """``value`` if it is None (not given) or a non-empty string."""
    if value is not None and not str(value).strip():
        raise ValueError(f"{flag}: expected a name, found {value!r}")
    return value


def input_file(path, flag: str):
    """``path`` if it is None, missing (the reader says so) or a regular file; never a FIFO or device."""
    if path is None:
        return None
    _regular_or_absent(path, flag)
    return path


def output_file(path, flag: str):
    """``path`` if it is None, or a regular file or a new name in an existing directory."""
    if path is None:
        return None
    if not str(path).strip():
        raise ValueError(f"{flag}: expected a file path, found {str(path)!r}")
    _regular_or_absent(path, flag)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"{flag} {path}: expected a file in an existing directory, found no directory {folder}")
    return path


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _regular_or_absent(path, flag: str) -> None:
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ValueError(f"{flag} {path}: cannot be used ({exc.strerror})") from None
    if not stat.S_ISREG(mode):
        raise ValueError(f"{flag} {path}: expected a regular file, found {file_kind(mode)}")


def file_kind(mode: int) -> str:
    """What a ``st_mode`` that is not a regular file is, for an error message."""
    return "a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a special file"
