"""Identification (supervisor.identify) over many seeded plants, at the issue's hardest data: a step moving y
by 20..50 % of the ADC span, Gaussian noise of 0.5 % of the span, quantised to ADC counts (test_identify.record).

Held to what such data can show (issue 11, part 6): the gain within 3 %, the identified unit-step response
within 3 % of its final value at every sample of the true noiseless one, the residence time (delay + T1 + T2)
within 5 %. The truth of the 3-sigma claim is test_identify.py's (60 seeds per structure).
"""
from __future__ import annotations

import numpy as np
import pytest

from bench.identify_rates import tune_record
from supervisor.identify import identify
from supervisor.identify_fit import unit_response
from supervisor.tuner import TuneSpec
from test_identify import _identified, _residence, random_plant

#: Seeds where the fit's step response misses 3 % at the rise (delay and the small lag trade off on the
#: noise): 3.2 %, 4.1 % and 3.4 % of the final value; gain and residence time still hold there. Not the
#: optimiser's doing: a grid of 539 (FOPDT) / 1617 (SOPDT) starts over (tau, ln T, q) finds no lower cost
#: than identify()'s fits. fopdt-205 and sopdt-200 miss at the least-squares optimum of either structure
#: (sopdt-200's best SOPDT has q = 0.044: a FOPDT); sopdt-203's SOPDT optimum would hold (1.4 %), but
#: AIC prefers the FOPDT by 0.85 (a likelihood ratio of 1.15 < chi2(1, 0.95) = 3.84: T2 is not significant).
#: The rate behind them (``python -m bench.identify_rates``): 9 of seeds 200..399 x 2 structures miss, and no
#: structure rule, start set or use of the data tried does better than 9 +- 3 (docs/tuning.md, "Miss rates").
RISE_MISSES = {("fopdt", 205), ("sopdt", 200), ("sopdt", 203)}
CASES = [(k, s) for k in ("fopdt", "sopdt") for s in range(200, 215)]


def _errors(kind, seed):
    plant, (t, u, y), ident = _identified(kind, seed)
    n, gain = len(y), plant[0]
    truth = gain * unit_response(plant[4], np.ones(n), plant[1], plant[2], plant[3])    # any dead time
    fitted = ident.predict(ident.u_offset + np.ones(n)) - ident.y_offset
    return {"gain": abs(ident.gain / gain - 1.0),
            "step": float(np.max(np.abs(fitted - truth))) / abs(gain),
            "residence": abs((ident.delay + ident.T1 + ident.T2) / _residence(plant) - 1.0)}


@pytest.mark.slow
@pytest.mark.parametrize("kind, seed", CASES, ids=[f"{k}-{s}" for k, s in CASES])
def test_gain_and_residence_time_hold_on_every_seeded_plant(kind, seed):
    e = _errors(kind, seed)
    assert e["gain"] <= 0.03 and e["residence"] <= 0.05, e
    if (kind, seed) not in RISE_MISSES:
        assert e["step"] <= 0.03, e


@pytest.mark.slow
@pytest.mark.parametrize("kind, seed", sorted(RISE_MISSES), ids=[f"{k}-{s}" for k, s in sorted(RISE_MISSES)])
@pytest.mark.xfail(strict=True, reason="known: the step response misses 3 % at the rise on these seeds "
                                       "(delay/small-lag trade-off at 0.5 % noise); see RISE_MISSES")
def test_the_step_response_within_3_percent_at_every_sample_on_the_known_misses(kind, seed):
    assert _errors(kind, seed)["step"] <= 0.03


@pytest.mark.slow
@pytest.mark.parametrize("kind, seed", sorted(RISE_MISSES), ids=[f"{k}-{s}" for k, s in sorted(RISE_MISSES)])
def test_the_known_misses_say_so_their_step_sigma_is_above_what_tune_calls_pinned(kind, seed):
    """What the one-step record cannot show, its sigma says: tune would not stop at such a record."""
    _, _, ident = _identified(kind, seed)
    assert ident.sigma["step"] > TuneSpec().step_sigma_pct / 100.0
    assert 3.0 * ident.sigma["step"] >= _errors(kind, seed)["step"] / 1.5        # and of the size of the miss


#: Seeds whose tune-shaped record (bench.identify_rates.tune_record: baseline, step, step back) misses 3 % with
#: one step (3.3 % and 4.0 %, python -m bench.identify_rates --seeds 200 400 --tune --back)
TUNE_MISSES = [("fopdt", 382), ("sopdt", 299)]


def _tune_step_error(kind, seed, max_steps):
    spec = TuneSpec()
    rng = np.random.default_rng(seed)
    plant = random_plant(rng, kind)
    t, u, y = tune_record(rng, plant, back=True, max_steps=max_steps, step_sigma_pct=spec.step_sigma_pct)
    ident = identify(t, u, y)
    n, gain = len(y), plant[0]
    truth = gain * unit_response(plant[4], np.ones(n), plant[1], plant[2], plant[3])
    fitted = ident.gain * unit_response(ident.dt, np.ones(n), ident.delay, ident.T1, ident.T2)
    return float(np.max(np.abs(fitted - truth))) / abs(gain), ident


@pytest.mark.slow
@pytest.mark.parametrize("kind, seed", TUNE_MISSES, ids=[f"{k}-{s}" for k, s in TUNE_MISSES])
def test_a_tune_record_that_misses_with_one_step_is_flagged_and_holds_3_percent_with_tunes_repeated_steps(kind, seed):
    """The same plant and noise: one step and its step back miss, and their sigma says the record is not
    pinned; tune's default experiment (the step repeated while not pinned, TuneSpec's max_steps) holds 3 %."""
    once, ident1 = _tune_step_error(kind, seed, 1)
    assert once > 0.03 and ident1.sigma["step"] > TuneSpec().step_sigma_pct / 100.0
    repeated, ident = _tune_step_error(kind, seed, TuneSpec().max_steps)
    assert repeated <= 0.03 and ident.sigma["step"] < ident1.sigma["step"]
