"""System identification (``supervisor.identify``) vs one bare ``scipy.optimize.least_squares`` call.

The data: a seeded step test of an SOPDT plant (exact ZOH, fractional dead time) with noise.
The baseline is one ``least_squares`` call on the same data, the same residual and bounds, from
the 28 %/63 % start (FOPDT: what one fit costs); the measurements are whole identifications
(multi-start fits, the offset choice, the sigma Jacobian, the statistics). The two are timed in
turn (round robin), ``repeat`` times each; each ratio is of the medians.

Run: ``python -m bench.bench_identify``. Prints the ratios; no absolute times are asserted anywhere.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from scipy.optimize import least_squares

from bench.common import interleaved_median_times, print_table, row
from plant_sim.plant import LinearPlant
from supervisor.identify import bounds, identify, output_error, prepare, step_start
from supervisor.models import sopdt_model


def step_test(n: int = 120, seed: int = 0, plant=(1.5, 0.35, 2.0, 0.7, 0.25)):
    """(dt, u, y): a unit step of u at sample 10 into the plant at rest, Gaussian noise 0.01."""
    m = sopdt_model(*plant)
    sim = LinearPlant(m.A, m.B, m.C)
    u = np.where(np.arange(n) >= 10, 1.0, 0.0)
    y = np.zeros(n)
    for l in range(n):
        y[l] = sim.output()
        sim.step(u[l])
    return plant[4], u, y + np.random.default_rng(seed).normal(0.0, 0.01, n)


def rows(repeat: int = 10) -> list[dict]:
    dt, u, y = step_test()
    data = prepare(dt, u, y)
    tau, T = step_start(data)
    x0 = np.array([tau, math.log(T)])

    def bare():
        return least_squares(output_error, x0, args=(data,), bounds=bounds(data, "fopdt"), method="trf")

    out = []
    for structure in ("fopdt", "auto"):
        base, full = interleaved_median_times([bare, lambda: identify(dt, u, y, structure=structure)],
                                              repeat=repeat, warmup=1)
        out.append(row(f"identify --structure {structure} ({len(y)} samples, 4 starts)", full, base,
                       "one bare least_squares (FOPDT)"))
    return out


def main(argv=None) -> int:
    print_table(rows())
    return 0


if __name__ == "__main__":
    sys.exit(main())
