"""Tune-to-push wall time in lockstep (``supervisor tune --sim``'s code) vs the identification alone.

The rig: :func:`supervisor.tune_sim.sim_rig` with ``period_s=None`` (the plant node in lockstep:
the next SYNC as soon as the unit's DAC frame is in, so no sample waits for a wall clock), a
SOPDT plant in a temporary TOML file only the plant reads. The measurement: from the start of
:func:`supervisor.tuner.tune_design` to the push's ack (state query, manual mode, the step
experiment over CAN, identification, design with the disk, the robust check at the corners,
quantisation, verification and the signed push over Zenoh). The baseline, in the same run: the
identification alone (:func:`supervisor.identify.identify`) on the very trace that tuning recorded:
the tuner's heaviest pure step, so the ratio says what the experiment over the bus, the design,
its checks and the push cost on top of the fit. Each rig is started before its timing starts;
tunings (each on a fresh rig, its own noise seed) and identifications of their traces alternate,
``repeat`` of each; the ratio is of the medians.

Run: ``python -m bench.bench_tune``. Prints the ratio; no absolute times are asserted anywhere.
"""
from __future__ import annotations

import csv
import os
import statistics
import sys
import tempfile
import time

import numpy as np

from bench.common import median_time_s, print_table, row
from supervisor.identify import identify
from supervisor.model_file import write_sopdt_toml
from supervisor.spec import DesignSpec
from supervisor.tune_sim import sim_rig, tune_on
from supervisor.tuner import TuneSpec

PLANT = {"gain": 1.6, "delay": 0.25, "T1": 1.2, "T2": 0.4, "dt": 0.1}
BASE = DesignSpec(y_range=(-1.0, 4.0), u_range=(-1.0, 2.0))


class _TimedPush:
    """The tuner's link, with the wall time of the push's ack recorded (``pushed_at``)."""

    def __init__(self, link):
        self._link, self.pushed_at = link, None

    def __getattr__(self, name):
        return getattr(self._link, name)

    def push(self, doc):
        ack = self._link.push(doc)
        self.pushed_at = time.perf_counter()
        return ack


def tune_once(plant_path: str, trace_path: str, noise: float, seed: int) -> float:
    """Seconds from the tuner's start to the push's ack, on a fresh lockstep rig."""
    spec = TuneSpec(step_size=0.5, settling_s=4.0, overshoot_pct=5.0, trace_path=trace_path, cl_time_s=1.0)
    links = []
    with sim_rig(plant_path, BASE, period_s=None, noise=noise, seed=seed) as r:
        t0 = time.perf_counter()
        report, _ = tune_on(r, spec, wrap=lambda link: links.append(_TimedPush(link)) or links[-1])
    if not report["pushed"] or links[-1].pushed_at is None:
        raise RuntimeError(f"bench_tune: the tuning did not push: {report}")
    return links[-1].pushed_at - t0


def read_trace(path: str) -> tuple:
    """(u, y) of the trace the tuning wrote, in its order: what the tuner identified (one row per sample,
    identified with the plant's dt)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return tuple(np.array([float(r[k]) for r in rows]) for k in ("u", "y"))


def rows(repeat: int = 5) -> list[dict]:
    with tempfile.TemporaryDirectory(prefix="bench-tune-") as tmp:
        plant, trace = os.path.join(tmp, "plant.toml"), os.path.join(tmp, "trace.csv")
        write_sopdt_toml(plant, **PLANT, name="bench plant")
        walls, idents = [], []
        for seed in range(repeat):                  # in turn, so a change of machine load affects both alike
            walls.append(tune_once(plant, trace, 0.002, seed))
            u, y = read_trace(trace)
            idents.append(median_time_s(lambda: identify(PLANT["dt"], u, y), repeat=1, warmup=0))
    return [row("tune --sim to push, lockstep (SOPDT plant, step experiment)", statistics.median(walls),
                statistics.median(idents),
                "identify on that experiment's trace")]


def main(argv=None) -> int:
    print_table(rows())
    return 0


if __name__ == "__main__":
    sys.exit(main())
