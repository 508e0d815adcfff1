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


def row(name: str, value: float, baseline: float, baseline_name: str, unit: str = "s") -> dict:
    """One table row: a measurement, its same-run baseline and their ratio."""
    return {"name": name, "value": value, "baseline": baseline, "baseline_name": baseline_name,
            "unit": unit, "ratio": value / baseline if baseline else float("nan")}


def machine() -> str:
    import os
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def print_table(rows, file=None) -> None:
    print(f"machine: {machine()}", file=file)
    print(f"{'measurement':52s} {'ratio':>10s}  baseline (same run)", file=file)
    for r in rows:
        print(f"{r['name']:52s} {r['ratio']:10.2f}  x {r['baseline_name']}", file=file)
