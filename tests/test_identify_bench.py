"""bench.bench_identify: whole identifications against one bare least_squares call, as same-run ratios."""
import math

from bench import __main__ as runner
from bench import bench_identify


def test_the_rows_are_finite_positive_ratios_to_one_bare_least_squares_call():
    rows = bench_identify.rows(repeat=1)
    assert [r["name"] for r in rows] == ["identify --structure fopdt (120 samples, 4 starts)",
                                         "identify --structure auto (120 samples, 4 starts)"]
    for r in rows:
        assert r["baseline_name"] == "one bare least_squares (FOPDT)"
        assert all(math.isfinite(r[k]) and r[k] > 0 for k in ("value", "baseline", "ratio"))


def test_python_m_bench_runs_it():
    assert bench_identify in [module for module, _, _ in runner.PLAN]
