"""Miss rates of ``supervisor.identify`` over seeded plants: what ``docs/tuning.md``'s table reports.

The plants and records are the tests' (``tests/test_identify.py``: ``random_plant``, ``record``): a
step moving y by 20..50 % of the ADC span, Gaussian noise of 0.5 % of the span (``--noise``), 12-bit quantised;
``--back`` adds the step back to u0 once y has settled (the record as long again). ``--tune`` ends
the records as ``supervisor tune``'s step experiment does instead: 20 baseline samples, then the step
recorded until :func:`supervisor.experiment_rules.settled` holds (with ``--back``, the step back
too, until y has settled again from the level it had reached; with ``--max-steps N``, then the step and the
step back again while the identified step response is not pinned, :class:`supervisor.tuner.Pinned` at
``--step-sigma``, N steps in all: tune's default experiment is ``--tune --back --max-steps 3``). Per structure
(FOPDT, SOPDT plants) and criterion of issue 11 (gain within 3 %, the unit-step response within 3 %
of its final value at every sample of the true noiseless one, delay + T1 + T2 within 5 %): the
refusals (an ``IdentifyError``), the misses, and the step error's median, 90th percentile and maximum.

Run: ``python -m bench.identify_rates --seeds 200 400 --workers 2 [--back] [--tune [--max-steps N]] [--structure auto]``.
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

from supervisor.experiment_record import Sample, Trace  # noqa: E402
from supervisor.experiment_rules import MIN_WINDOW, SETTLE_FRACTION, noise_sigma, settled  # noqa: E402
from supervisor.identify import IdentifyError, identify  # noqa: E402
from supervisor.identify_fit import unit_response  # noqa: E402
from supervisor.models import sopdt_model  # noqa: E402
from supervisor.tuner import Pinned  # noqa: E402

BOUNDS = {"gain": 0.03, "step": 0.03, "residence": 0.05}
BASELINE = 20          # the experiment's baseline samples (experiment.Settings.baseline_samples)


def _until_settled(y, start: int, level: float, sigma: float) -> int:
    """The first record length past ``start`` at which the experiment's rule calls y settled (or len(y))."""
    n = start + 1
    while n < len(y) and not settled(y[start:n], level, sigma):
        n += 1
    return n


def tune_record(rng, plant, noise_frac: float = 0.005, back: bool = False, max_steps: int = 1,
                step_sigma_pct: float = 0.75):
    """(t, u, y) as ``tune``'s step experiment records it: test_identify.record's plant, step size, noise and
    quantisation, a baseline of ``BASELINE`` samples, the step until settled, with ``back`` the step back too;
    then, while the record's identified step response has a 1 sigma above ``step_sigma_pct`` % of the gain
    (:class:`supervisor.tuner.Pinned`), the step and the step back again, ``max_steps`` in all (with ``back``)."""
    gain, delay, T1, T2, dt = plant
    span = SPAN[1] - SPAN[0]
    dy = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 0.5) * span
    y_start = rng.uniform(SPAN[0] + 0.3 - min(dy, 0.0), SPAN[1] - 0.3 - max(dy, 0.0))
    u0, room = rng.uniform(-0.5, 0.5), 3 * (math.ceil((delay + 8.0 * (T1 + T2)) / dt) + 5)
    noise = rng.normal(0.0, noise_frac * span, 2 * (BASELINE + room))
    if back and max_steps > 1:                          # drawn after the first step's: its records stay as they were
        noise = np.concatenate([noise, rng.normal(0.0, noise_frac * span, 2 * (max_steps - 1) * room)])
    model, lsb = sopdt_model(gain, delay, T1, T2, dt), ADC.to_value(1) - ADC.to_value(0)
    pinned = Pinned(dt, "auto", step_sigma_pct)

    def measured(u):
        y = y_start + step_response(model, len(u), u - u0) + noise[:len(u)]
        return np.array([ADC.to_value(ADC.to_counts(v)) for v in y])

    u = np.full(BASELINE, u0)
    y = measured(u)
    sigma, base = noise_sigma(y, lsb), float(y.mean())
    for step in range(max_steps if back else 1):
        start = len(u)
        u = np.concatenate([u, np.full(room, u0 + dy / gain)])
        y = measured(u)
        n = _until_settled(y, start, base, sigma)
        if back:
            w = max(MIN_WINDOW, int(SETTLE_FRACTION * (n - start)))      # the level settled() measured
            level = float(y[n - w:n].mean())
            u = np.concatenate([u[:n], np.full(room, u0)])
            y = measured(u)
            n = _until_settled(y, n, level, sigma)
        u, y = u[:n], y[:n]
        if step + 1 < max_steps and pinned(Trace(dt=dt, samples=[Sample(k, v, w) for k, (v, w) in enumerate(zip(y, u))])):
            break
    return np.arange(len(u)) * dt, u, y


def errors(case) -> dict:
    """Relative errors of one seeded identification (``step``: the max over the record, of |K|)."""
    kind, seed, back, structure, tune, noise, max_steps, step_sigma = case
    rng = np.random.default_rng(seed)
    plant = random_plant(rng, kind)
    t, u, y = (tune_record(rng, plant, noise_frac=noise, back=back, max_steps=max_steps, step_sigma_pct=step_sigma)
               if tune else record(rng, plant, noise_frac=noise, back=back))
    try:
        ident = identify(t, u, y, structure=structure)
    except IdentifyError as exc:                     # a refusal misses every criterion
        return {"kind": kind, "seed": seed, "chosen": None, "refused": str(exc),
                "gain": math.inf, "step": math.inf, "residence": math.inf}
    gain, n = plant[0], len(y)
    truth = gain * unit_response(plant[4], np.ones(n), *plant[1:4])
    fitted = ident.gain * unit_response(ident.dt, np.ones(n), ident.delay, ident.T1, ident.T2)
    return {"kind": kind, "seed": seed, "chosen": ident.kind, "gain": abs(ident.gain / gain - 1.0), "samples": n,
            "step_sigma": ident.sigma["step"],
            "step": float(np.max(np.abs(fitted - truth))) / abs(gain),
            "residence": abs((ident.delay + ident.T1 + ident.T2) / sum(plant[1:4]) - 1.0)}


def summary(rows: list[dict]) -> dict:
    """Refusals, misses per criterion (a refusal misses all) and the step error's median / 90 % / max in percent."""
    step = 100.0 * np.array([r["step"] for r in rows])
    return {"seeds": len(rows), "refused": sum("refused" in r for r in rows), **{f"{k}_misses": sum(r[k] > b for r in rows) for k, b in BOUNDS.items()},
            "step_median_pct": float(np.median(step)), "step_p90_pct": float(np.percentile(step, 90)),
            "step_max_pct": float(step.max()),
            "samples_mean": float(np.mean([r.get("samples", 0) for r in rows])),
            "step_miss_seeds": [r["seed"] for r in rows if r["step"] > BOUNDS["step"]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.identify_rates", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", nargs=2, type=int, default=(200, 400), metavar=("FIRST", "STOP"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--back", action="store_true", help="record the step back to u0 as well")
    ap.add_argument("--noise", type=float, default=0.005, metavar="FRAC",
                    help="noise std as a fraction of the ADC span (default 0.005, the issue's largest)")
    ap.add_argument("--tune", action="store_true", help="end the records as tune's step experiment does")
    ap.add_argument("--max-steps", type=int, default=1, metavar="N",
                    help="--tune --back: repeat the step and step back while not pinned, N in all (tune's default 3)")
    ap.add_argument("--step-sigma", type=float, default=0.75, metavar="PCT",
                    help="--max-steps: pinned at a step-response 1 sigma of PCT %% of the gain (default 0.75)")
    ap.add_argument("--structure", default="auto", choices=("auto", "fopdt", "sopdt"))
    ap.add_argument("--json", metavar="PATH", help="also write every seed's errors here")
    a = ap.parse_args(argv)
    cases = [(k, s, a.back, a.structure, a.tune, a.noise, a.max_steps, a.step_sigma)
             for k in ("fopdt", "sopdt") for s in range(*a.seeds)]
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
