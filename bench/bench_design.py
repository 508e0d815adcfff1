"""One full design (model, Riccati, checks, quantisation, verification) vs a bare scipy DARE.

The two are timed in turn (round robin), ``repeat`` times each; the ratio is of the medians.

Run: ``python -m bench.bench_design``. Prints the ratio; no absolute times are asserted anywhere.
"""
from __future__ import annotations

import sys

import numpy as np
import scipy.linalg

from bench.common import interleaved_median_times, print_table, row
from supervisor.augment import augment
from supervisor.models import paper_model
from supervisor.pipeline import build
from supervisor.riccati import disk_transform
from supervisor.spec import DesignSpec


def rows(repeat: int = 30) -> list[dict]:
    out = []
    for r, alpha in ((1.0, 0.0), (0.2, 0.8)):
        spec = DesignSpec(r=r, alpha=alpha, version=1)
        m = paper_model()
        At, Bt = disk_transform(*augment(m.A, m.B, m.C), r, alpha)
        Q, R = np.diag([1.0, 0, 0, 0]), np.array([[1.0]])
        bare, full = interleaved_median_times([lambda: scipy.linalg.solve_discrete_are(At, Bt, Q, R),
                                                lambda: build(spec)], repeat=repeat)
        out.append(row(f"full design r={r:g} alpha={alpha:g}", full, bare, "bare solve_discrete_are"))
    return out


def main(argv=None) -> int:
    print_table(rows())
    return 0


if __name__ == "__main__":
    sys.exit(main())
