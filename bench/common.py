"""Timing helpers for the benchmarks: medians of repeated runs, ratios measured in one run."""
from __future__ import annotations

import platform
import statistics
import time


def median_time_s(fn, repeat: int = 20, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` over ``repeat`` runs (after ``warmup`` runs)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def interleaved_median_times(fns, repeat: int = 20, warmup: int = 2) -> list[float]:
    """Median wall time of each ``fn()`` in ``fns``, timed in turn (round robin) so that a change of
    machine load during the run affects every one of them alike."""
    for _ in range(warmup):
        for fn in fns:
            fn()
    times = [[] for _ in fns]
    for _ in range(repeat):
        for fn, ts in zip(fns, times):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
    return [statistics.median(ts) for ts in times]


def row(name: str, value: float, baseline: float, baseline_name: str, unit: str = "s") -> dict:
    """One table row: a measurement, its same-run baseline and their ratio."""
    return {"name": name, "value": value, "baseline": baseline, "baseline_name": baseline_name,
            "unit": unit, "ratio": value / baseline if baseline else float("nan")}


def machine() -> str:
    import os
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def fmt_ratio(x: float) -> str:
    """A ratio with about three significant digits (0.00812, 0.96, 9.76, 68.4, 1234)."""
    if x != x or x in (float("inf"), float("-inf")):
        return str(x)
    if abs(x) >= 100:
        return f"{x:.0f}"
    if abs(x) >= 10:
        return f"{x:.1f}"
    if abs(x) >= 0.1:
        return f"{x:.2f}"
    return f"{x:.3g}"


def print_table(rows, file=None) -> None:
    w = max([52] + [len(r["name"]) for r in rows])
    print(f"machine: {machine()}", file=file)
    print(f"{'measurement':{w}s} {'ratio':>10s}  baseline (same run)", file=file)
    for r in rows:
        print(f"{r['name']:{w}s} {fmt_ratio(r['ratio']):>10s}  x {r['baseline_name']}", file=file)


def markdown_table(rows) -> str:
    """The rows as a Markdown table (ratios only: absolute times depend on the machine), machine line first."""
    lines = [f"Machine: {machine()}. Each ratio is measured against its baseline in the same run.", "",
             "| measurement | ratio | baseline (same run) |", "|---|---:|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {fmt_ratio(r['ratio'])} | {r['baseline_name']} |")
    return "\n".join(lines) + "\n"
