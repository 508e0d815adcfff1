"""bench.identify_rates: the miss-rate tool's records, ended as ``supervisor tune``'s step experiment ends them."""
import math

import numpy as np
import pytest

from bench import identify_rates as ir
from supervisor.experiment_rules import noise_sigma, settled
from test_identify import ADC, random_plant

LSB = ADC.to_value(1) - ADC.to_value(0)


@pytest.mark.parametrize("kind, seed", [("fopdt", 3), ("sopdt", 4)])
def test_a_tune_record_is_the_baseline_then_the_step_until_the_experiment_calls_it_settled(kind, seed):
    rng = np.random.default_rng(seed)
    plant = random_plant(rng, kind)
    t, u, y = ir.tune_record(rng, plant)
    b = ir.BASELINE
    assert np.all(u[:b] == u[0]) and np.all(u[b:] == u[b]) and u[b] != u[0]
    assert t == pytest.approx(np.arange(len(y)) * plant[4])
    level, sigma = float(y[:b].mean()), noise_sigma(y[:b], LSB)
    assert settled(y[b:], level, sigma) and not settled(y[b:-1], level, sigma)     # the first settled length


def test_a_tune_record_with_the_step_back_returns_to_u0_and_settles_again():
    rng = np.random.default_rng(11)
    plant = random_plant(rng, "sopdt")
    t, u, y = ir.tune_record(rng, plant, back=True)
    b = ir.BASELINE
    back = int(np.flatnonzero(u[b:] == u[0])[0]) + b
    assert np.all(u[b:back] == u[b]) and np.all(u[back:] == u[0]) and len(y) - back >= 2 * 10
    sigma = noise_sigma(y[:b], LSB)
    w = max(10, int(0.2 * (back - b)))
    assert settled(y[back:], float(y[back - w:back].mean()), sigma)


def test_errors_of_one_seed_are_finite_relative_errors_for_both_record_kinds():
    for tune in (False, True):
        e = ir.errors(("fopdt", 1, False, "auto", tune, 0.005, 1, 0.75))
        assert e["chosen"] in ("fopdt", "sopdt")
        assert all(math.isfinite(e[k]) and 0.0 <= e[k] < 0.2 for k in ("gain", "step", "residence")), e


def _steps(u, u0) -> int:
    u = np.asarray(u)
    return int(np.count_nonzero((u[1:] != u0) & (u[:-1] == u0)))


def test_a_tune_record_repeats_the_step_while_the_fit_does_not_pin_it_and_keeps_the_first_steps_record():
    """--max-steps: the first step (and step back) are the one-step record's, sample for sample; an unreachable
    --step-sigma gives all the steps asked, an easy one stops after the first."""
    def rec(**kw):
        rng = np.random.default_rng(11)
        return ir.tune_record(rng, random_plant(rng, "sopdt"), back=True, **kw)
    _, u1, y1 = rec()
    _, u3, y3 = rec(max_steps=3, step_sigma_pct=1e-6)
    _, ue, ye = rec(max_steps=3, step_sigma_pct=50.0)
    assert _steps(u1, u1[0]) == 1 and _steps(u3, u3[0]) == 3 and _steps(ue, ue[0]) == 1
    assert np.array_equal(u3[:len(u1)], u1) and np.array_equal(y3[:len(y1)], y1)
    assert np.array_equal(ue, u1) and np.array_equal(ye, y1)
