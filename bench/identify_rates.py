"""Miss rates of ``supervisor.identify`` over seeded plants: what ``docs/tuning.md``'s table reports.

The plants and records are the tests' (``tests/test_identify.py``: ``random_plant``, ``record``): a
step moving y by 20..50 % of the ADC span, Gaussian noise of 0.5 % of the span, 12-bit quantised;
``--back`` adds the step back to u0 once y has settled (the record as long again). Per structure
(FOPDT, SOPDT plants) and criterion of issue 11 (gain within 3 %, the unit-step response within 3 %
of its final value at every sample of the true noiseless one, delay + T1 + T2 within 5 %): the
refusals (an ``IdentifyError``), the misses, and the step error's median, 90th percentile and maximum.

Run: ``python -m bench.identify_rates --seeds 200 400 --workers 2 [--back] [--structure auto]``.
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
from test_identify import random_plant, record  # noqa: E402  (the tests' generator, not a copy)

from supervisor.identify import IdentifyError, identify  # noqa: E402
from supervisor.identify_fit import unit_response  # noqa: E402

BOUNDS = {"gain": 0.03, "step": 0.03, "residence": 0.05}


def errors(case) -> dict:
    """Relative errors of one seeded identification (``step``: the max over the record, of |K|)."""
    kind, seed, back, structure = case
    rng = np.random.default_rng(seed)
    plant = random_plant(rng, kind)
    t, u, y = record(rng, plant, back=back)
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
    ap.add_argument("--structure", default="auto", choices=("auto", "fopdt", "sopdt"))
    ap.add_argument("--json", metavar="PATH", help="also write every seed's errors here")
    a = ap.parse_args(argv)
    cases = [(k, s, a.back, a.structure) for k in ("fopdt", "sopdt") for s in range(*a.seeds)]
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
