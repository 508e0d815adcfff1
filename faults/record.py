"""One row's result record and the campaign's table (text, Markdown, JSON).

Every row returns a :class:`Result`: the row number, what it tried (``cases``), how many of
those went wrong (``failures``), what was lost (a short phrase with counts), a verdict and
notes (one line each: the defects found, the figures measured).
"""
from __future__ import annotations

import os
import platform
from dataclasses import asdict, dataclass, field

PASS, FAIL, SKIP, ERROR = "pass", "FAIL", "skip", "error"


@dataclass
class Result:
    """What one row measured.

    Parameters
    ----------
    row : int
        The row number of the issue's list (1..11), or 12: rows 1 and 2 against the C unit.
    name : str
        What the row does, in a few words.
    cases : int
        Cases tried (frames, outages, kills, pushes, samples: the notes say which).
    failures : int
        Cases that went wrong.
    lost : str
        What was lost (samples, pushes, sets), with counts; "nothing" when nothing was.
    verdict : str
        :data:`PASS` (0 failures), :data:`FAIL`, :data:`SKIP` (not run here) or :data:`ERROR`.
    notes : list of str
        One line each: figures, the failures grouped by cause.
    where : str
        "native" or "vm".
    seconds : float
        How long the row took.
    """

    row: int
    name: str
    cases: int = 0
    failures: int = 0
    lost: str = "nothing"
    verdict: str = ""
    notes: list = field(default_factory=list)
    where: str = "native"
    seconds: float = 0.0

    def __post_init__(self):
        if not self.verdict:
            self.verdict = PASS if self.failures == 0 and self.cases > 0 else FAIL

    @property
    def green(self) -> bool:
        return self.verdict == PASS

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Result":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})


class Tally:
    """Failures grouped by cause: ``tally.fail("bitflip counted field, expected crc")``; ``lines()``."""

    def __init__(self, limit: int = 8):
        self.causes: dict[str, int] = {}
        self.limit = limit

    def fail(self, cause: str, n: int = 1) -> None:
        self.causes[cause] = self.causes.get(cause, 0) + n

    @property
    def failures(self) -> int:
        return sum(self.causes.values())

    def lines(self) -> list[str]:
        top = sorted(self.causes.items(), key=lambda kv: -kv[1])
        out = [f"{n} x {cause}" for cause, n in top[:self.limit]]
        if len(top) > self.limit:
            out.append(f"... and {len(top) - self.limit} more causes")
        return out


def machine() -> str:
    """The machine, as the table names it (kernel, cores, Python)."""
    u = platform.uname()
    return f"{u.system} {u.release} {u.machine}, {os.cpu_count()} cores, Python {platform.python_version()}"


COLUMNS = ("row", "what", "cases", "failures", "lost", "verdict", "where")


def _cells(r: Result) -> list[str]:
    return [str(r.row), r.name, str(r.cases), str(r.failures), r.lost, r.verdict, r.where]


def text_table(results, notes: bool = True) -> str:
    """A plain-text table, one line per row (notes indented below it)."""
    rows = [list(COLUMNS)] + [_cells(r) for r in results]
    widths = [max(len(row[i]) for row in rows) for i in range(len(COLUMNS))]
    lines = []
    for k, row in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
        if notes and k:
            lines += [f"      {n}" for n in results[k - 1].notes]
    return "\n".join(lines)


def markdown_table(results, notes: bool = True) -> str:
    """The table as Markdown (with ``notes``, joined into a last column), for docs/reliability.md."""
    head = "| " + " | ".join(COLUMNS) + (" | notes |" if notes else " |")
    lines = [head, "|" + "---|" * (len(COLUMNS) + notes)]
    for r in results:
        note = " " + "<br>".join(n.replace("|", "\\|") for n in r.notes) + " |" if notes else ""
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in _cells(r)) + " |" + note)
    return "\n".join(lines)
