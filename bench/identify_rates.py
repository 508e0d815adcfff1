"""Miss rates of ``supervisor.identify`` over seeded plants: what ``docs/tuning.md``'s table reports.

The plants and records are the tests' (``tests/test_identify.py``: ``random_plant``, ``record``): a
step moving y by 20..50 % of the ADC span, Gaussian noise of 0.5 % of the span (``--noise``), 12-bit quantised;
``--back`` adds the step back to u0 once y has settled (the record as long again). ``--tune`` ends
the records as ``supervisor tune``'s step experiment does instead: 20 baseline samples, then the step
recorded until :func:`supervisor.experiment_rules.settled` holds (with ``--back``, the step back
too, until y has settled again from the level it had reached). Per structure
(FOPDT, SOPDT plants) and criterion of issue 11 (gain within 3 %, the unit-step response within 3 %
of its final value at every sample of the true noiseless one, delay + T1 + T2 within 5 %): the
refusals (an ``IdentifyError``), the misses, and the step error's median, 90th percentile and maximum.

Run: ``python -m bench.identify_rates --seeds 200 400 --workers 2 [--back] [--tune] [--structure auto]``.
Not a timing benchmark (not in ``python -m bench``): about a second of CPU per seed and structure.
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "tests"))
from test_identify import ADC, SPAN, random_plant, record, step_response  # noqa: E402  (the tests' generator)

from supervisor.experiment_rules import MIN_WINDOW, SETTLE_FRACTION, noise_sigma, settled  # noqa: E402
from supervisor.identify import IdentifyError, identify  # noqa: E402
from supervisor.identify_fit import unit_response  # noqa: E402
from supervisor.models import sopdt_model  # noqa: E402

BOUNDS = {"gain": 0.03, "step": 0.03, "residence": 0.05}
BASELINE = 20          # the experiment's baseline samples (experiment.Settings.baseline_samples)


def _until_settled(y, start: int, level: float, sigma: float) -> int:
    """The first record length past ``start`` at which the experiment's rule calls y settled (or len(y))."""
    n = start + 1
    while n < len(y) and not settled(y[start:n], level, sigma):
        n += 1
    return n


def tune_record(rng, plant, noise_frac: float = 0.005, back: bool = False):
    """(t, u, y) as ``tune``'s step experiment records it: test_identify.record's plant, step size, noise and
    quantisation, a baseline of ``BASELINE`` samples, the step until settled, with ``back`` the step back too."""
    gain, delay, T1, T2, dt = plant
    span = SPAN[1] - SPAN[0]
    dy = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 0.5) * span
    y_start = rng.uniform(SPAN[0] + 0.3 - min(dy, 0.0), SPAN[1] - 0.3 - max(dy, 0.0))
    u0, room = rng.uniform(-0.5, 0.5), 3 * (math.ceil((delay + 8.0 * (T1 + T2)) / dt) + 5)
    noise = rng.normal(0.0, noise_frac * span, 2 * (BASELINE + room))
    model, lsb = sopdt_model(gain, delay, T1, T2, dt), ADC.to_value(1) - ADC.to_value(0)

    def measured(u):
        y = y_start + step_response(model, len(u), u - u0) + noise[:len(u)]
        return np.array([ADC.to_value(ADC.to_counts(v)) for v in y])

    u = np.full(BASELINE + room, u0 + dy / gain)
    u[:BASELINE] = u0
    y = measured(u)
    sigma = noise_sigma(y[:BASELINE], lsb)
    n = _until_settled(y, BASELINE, float(y[:BASELINE].mean()), sigma)
    if back:
        u = np.concatenate([u[:n], np.full(room, u0)])
        y = measured(u)
        w = max(MIN_WINDOW, int(SETTLE_FRACTION * (n - BASELINE)))      # the level settled() measured
        n = _until_settled(y, n, float(y[n - w:n].mean()), sigma)
    return np.arange(n) * dt, u[:n], y[:n]


def errors(case) -> dict:
    """Relative errors of one seeded identification (``step``: the max over the record, of |K|)."""
    kind, seed, back, structure, tune, noise = case
    rng = np.random.default_rng(seed)
    plant = random_plant(rng, kind)
    t, u, y = (tune_record if tune else record)(rng, plant, noise_frac=noise, back=back)
    try:
        ident = identify(t, u, y, structure=structure)
    except IdentifyError as exc:                     # a refusal misses every criterion
        return {"kind": kind, "seed": seed, "chosen": None, "refused": str(exc),
                "gain": math.inf, "step": math.inf, "residence": math.inf}
    gain, n = plant[0], len(y)
    truth = gain * unit_response(plant[4], np.ones(n), *plant[1:4])
    fitted = ident.gain * unit_response(ident.dt, np.ones(n), ident.delay, ident.T1, ident.T2)
    return {"kind": kind, "seed": seed, "chosen": ident.kind, "gain": abs(ident.gain / gain - 1.0),
            "step": float(np.max(np.abs(fitted - truth))) / abs(gain),
            "residence": abs((ident.delay + ident.T1 + ident.T2) / sum(plant[1:4]) - 1.0)}


def summary(rows: list[dict]) -> dict:
    """Refusals, misses per criterion (a refusal misses all) and the step error's median / 90 % / max in percent."""
    step = 100.0 * np.array([r["step"] for r in rows])
    return {"seeds": len(rows), "refused": sum("refused" in r for r in rows), **{f"{k}_misses": sum(r[k] > b for r in rows) for k, b in BOUNDS.items()},
            "step_median_pct": float(np.median(step)), "step_p90_pct": float(np.percentile(step, 90)),
            "step_max_pct": float(step.max()),
            "step_miss_seeds": [r["seed"] for r in rows if r["step"] > BOUNDS["step"]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.identify_rates", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", nargs=2, type=int, default=(200, 400), metavar=("FIRST", "STOP"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--back", action="store_true", help="record the step back to u0 as well")
    ap.add_argument("--noise", type=float, default=0.005, metavar="FRAC",
                    help="noise std as a fraction of the ADC span (default 0.005, the issue's largest)")
    ap.add_argument("--tune", action="store_true", help="end the records as tune's step experiment does")
    ap.add_argument("--structure", default="auto", choices=("auto", "fopdt", "sopdt"))
    ap.add_argument("--json", metavar="PATH", help="also write every seed's errors here")
    a = ap.parse_args(argv)
    cases = [(k, s, a.back, a.structure, a.tune, a.noise) for k in ("fopdt", "sopdt") for s in range(*a.seeds)]
    with multiprocessing.Pool(a.workers) as pool:
        rows = pool.map(errors, cases, chunksize=4)
    for kind in ("fopdt", "sopdt"):
        print(kind, json.dumps(summary([r for r in rows if r["kind"] == kind])))
    print("all", json.dumps({k: v for k, v in summary(rows).items() if k != "step_miss_seeds"}))
    if a.json:
        pathlib.Path(a.json).write_text(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
