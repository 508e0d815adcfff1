"""The local unit's integer step (per sample) vs the float reference step, same inputs, same run.

Run: ``python -m bench.bench_step``.
"""
from __future__ import annotations

import statistics
import sys
import time

from bench.common import print_table, row
from contract.scaling import setpoint_q
from local_unit import loop
from supervisor.pipeline import build
from supervisor.simulate import FloatController
from supervisor.spec import DesignSpec


def rows(samples: int = 20000, blocks: int = 20) -> list[dict]:
    """Per-sample time of both steps over ``samples`` inputs, timed in ``blocks`` alternating blocks
    (integer block, float block, ...) so a change of machine load hits both alike; medians of the blocks."""
    res = build(DesignSpec(version=1))
    gs, adc = res.gainset, res.adc
    counts = [adc.to_counts(0.5 + 0.4 * ((l * 37) % 11 - 5) / 5) for l in range(samples)]
    ys = [adc.to_value(c) for c in counts]
    s = loop.LoopQ31()
    loop.init(s, gs)
    loop.load_setpoint(s, setpoint_q(1.0, gs.y_lsb))
    ctrl = FloatController(res.design.K, res.model.A, res.model.B, res.model.C, res.f, res.u_min, res.u_max)
    u = 0.0
    size = max(1, samples // blocks)
    t_int, t_float = [], []
    for b in range(0, samples, size):
        chunk_c, chunk_y = counts[b:b + size], ys[b:b + size]
        t0 = time.perf_counter()
        for c in chunk_c:
            loop.step(s, c)
        t_int.append((time.perf_counter() - t0) / len(chunk_c))
        t0 = time.perf_counter()
        for y in chunk_y:
            u = ctrl.step(y, 1.0, u)
        t_float.append((time.perf_counter() - t0) / len(chunk_y))
    return [row("local-unit integer step (per sample)", statistics.median(t_int), statistics.median(t_float),
                "float reference step (numpy)")]


def main(argv=None) -> int:
    print_table(rows())
    return 0


if __name__ == "__main__":
    sys.exit(main())
