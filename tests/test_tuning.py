"""Design from an identified model (supervisor.tuning): the (settling, overshoot) -> disk rule and the API."""
from __future__ import annotations

import cmath
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from supervisor.errors import SupervisorError
from supervisor.spec import DesignSpec
from supervisor.tuning import (SETTLE_C, Tuned, TuningError, damping_from_overshoot, design_from_fit, disk_from_spec,
                               predict, spec_misses)

WIDE = DesignSpec(u_range=(-8.0, 8.0))      # the rule is about the linear loop: keep the DAC out of saturation


def fit(gain=1.5, delay=0.7, T1=3.0, T2=1.0, dt=0.5, rel=0.005, kind=None):
    """An identified model as design_from_fit reads it: parameters and 1 sigma (``rel`` of each)."""
    sigma = {"gain": rel * abs(gain), "delay": rel * max(delay, dt), "T1": rel * T1, "T2": rel * T2}
    return SimpleNamespace(kind=kind or ("sopdt" if T2 > 0 else "fopdt"), gain=gain, delay=delay, T1=T1, T2=T2,
                           dt=dt, sigma=sigma)


def test_damping_from_overshoot_inverts_the_second_order_overshoot_formula():
    for pct in (1.0, 5.0, 16.3, 40.0):
        z = damping_from_overshoot(pct)
        assert 100.0 * math.exp(-math.pi * z / math.sqrt(1 - z * z)) == pytest.approx(pct, rel=1e-12)


@pytest.mark.parametrize("settling, pct, dt", [(6.0, 5.0, 0.5), (30.0, 2.0, 1.0), (2.0, 20.0, 1.0), (4.0, 50.0, 0.1)])
def test_the_disk_lies_in_the_settling_circle_and_the_damping_spiral_and_touches_one(settling, pct, dt):
    r, alpha = disk_from_spec(settling, pct, dt)
    rho = math.exp(-SETTLE_C * dt / settling)
    z = damping_from_overshoot(pct)
    slope = z / math.sqrt(1 - z * z)
    rim = [alpha + r * cmath.exp(1j * math.pi * k / 2000) for k in range(2001)]
    assert alpha + r == pytest.approx(rho, rel=1e-12)
    assert abs(alpha) + r <= 1.0
    assert all(abs(p) <= math.exp(-slope * abs(cmath.phase(p))) * (1 + 1e-6) for p in rim)   # rim sampled: tangency to 1e-6
    # the largest such disk: 1 % more radius (same right edge) leaves the spiral or the unit circle
    bigger = [alpha - 0.01 * r + 1.01 * r * cmath.exp(1j * math.pi * k / 2000) for k in range(2001)]
    assert any(abs(p) > min(rho, math.exp(-slope * abs(cmath.phase(p)))) for p in bigger)


def test_a_longer_settling_time_gives_a_disk_nearer_1_and_less_overshoot_a_smaller_disk():
    (r1, a1), (r2, a2) = disk_from_spec(5.0, 5.0, 0.5), disk_from_spec(20.0, 5.0, 0.5)
    assert a2 + r2 > a1 + r1
    assert disk_from_spec(20.0, 1.0, 0.5)[0] < r2 < disk_from_spec(20.0, 30.0, 0.5)[0]


@pytest.mark.parametrize("args, match", [
    ((0.0, 5.0, 0.5), "settling_s: expected a finite number, settling_s > 0, found 0.0"),
    ((0.9, 5.0, 0.5), "settling_s: expected at least 2 sample periods"),
    ((6.0, 0.0, 0.5), "overshoot_pct: expected a finite number, 0 < overshoot_pct < 100, found 0.0"),
    ((6.0, 100.0, 0.5), "overshoot_pct: .* found 100.0"),
    ((6.0, 5.0, math.nan), "period_s: expected a finite number, period_s > 0, found nan"),
    ((6.0, True, 0.5), "overshoot_pct: .* found True"),
])
def test_a_bad_spec_is_refused_naming_the_value(args, match):
    with pytest.raises(TuningError, match=match):
        disk_from_spec(*args)


def test_design_from_fit_designs_the_identified_model_with_the_rules_disk():
    t = design_from_fit(fit(), WIDE, settling_s=8.0, overshoot_pct=5.0)
    assert isinstance(t, Tuned)
    m = t.spec.model
    assert (m.kind, m.gain, m.delay_s, m.T1_s, m.T2_s, m.dt_s) == ("sopdt", 1.5, 0.7, 3.0, 1.0, 0.5)
    assert (t.spec.r, t.spec.alpha) == disk_from_spec(8.0, 5.0, 0.5)
    assert t.spec.u_range == WIDE.u_range
    assert set(t.predicted) == set(t.result.report()["metrics"])
    assert t.design["K"] == t.result.design.K.tolist()
    poles = [complex(*p) for p in t.design["poles"]]
    assert all(abs(p - t.design["alpha"]) < t.design["r"] for p in poles)
    json.dumps({"design": t.design, "robust": t.robust.to_dict(), "predicted": t.predicted})


def test_r_alpha_given_directly_or_the_base_specs_disk_when_neither_pair_is_given():
    given = design_from_fit(fit(), WIDE, r=0.5, alpha=0.3)
    assert (given.spec.r, given.spec.alpha, given.result.design.r, given.result.design.alpha) == (0.5, 0.3, 0.5, 0.3)
    base = DesignSpec(r=0.6, alpha=0.2)
    t = design_from_fit(fit(), base)
    assert (t.design["r"], t.design["alpha"]) == (0.6, 0.2)


@pytest.mark.parametrize("kw, match", [
    ({"settling_s": 8.0}, "expected settling_s and overshoot_pct together, found settling_s without overshoot_pct"),
    ({"overshoot_pct": 5.0}, "found overshoot_pct without settling_s"),
    ({"alpha": 0.2}, "expected r and alpha together, found alpha without r"),
    ({"settling_s": 8.0, "overshoot_pct": 5.0, "r": 0.5, "alpha": 0.2}, "expected either .* or .*, found both"),
    ({"r": 0.5, "alpha": 0.6}, "cannot design for the identified sopdt: disk .*expected |alpha| \\+ r <= 1"),
    ({"n_sigma": -1.0}, "n_sigma: expected a finite number >= 0, found -1.0"),
])
def test_bad_arguments_are_refused_with_one_line(kw, match):
    with pytest.raises(TuningError, match=match) as info:
        design_from_fit(fit(), WIDE, **kw)
    assert "\n" not in str(info.value) and isinstance(info.value, SupervisorError)


def test_a_dead_time_longer_than_the_unit_holds_is_not_designable():
    with pytest.raises(TuningError, match="cannot design for the identified sopdt: .*at most 6 samples") as info:
        design_from_fit(fit(delay=5.0), WIDE, settling_s=20.0, overshoot_pct=5.0)
    assert info.value.reason == "design"


def random_plant_and_spec(rng):
    """A random FOPDT/SOPDT (gain 0.8..2.5 of either sign, dead time 0..3 samples, T1 2..8 samples) and a
    spec: S of 1 to 2.5 residence times (at most 40 samples, inside the pipeline's 60-sample step), P of 2..20 %."""
    dt = float(rng.choice([0.1, 0.5, 1.0]))
    T1 = rng.uniform(2.0, 8.0) * dt
    T2 = rng.uniform(0.15, 0.6) * T1 if rng.random() < 0.5 else 0.0
    gain, delay = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.8, 2.5)), rng.uniform(0.0, 3.0) * dt
    settling = min(rng.uniform(1.0, 2.5) * (delay + T1 + T2), 40.0 * dt)
    return fit(gain, delay, T1, T2, dt), settling, float(rng.choice([2.0, 5.0, 10.0, 20.0]))


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_designs_by_the_rule_meet_the_spec_in_their_own_simulation_on_random_plants(seed):
    """overshoot <= P + 1 %, settling <= 1.2 S: the design's own step metrics (``supervisor design``'s)."""
    rng = np.random.default_rng(1000 + seed)
    for _ in range(20):
        ident, settling, pct = random_plant_and_spec(rng)
        m = design_from_fit(ident, WIDE, settling_s=settling, overshoot_pct=pct, n_sigma=0.0).predicted
        where = f"plant {vars(ident)}, S = {settling:.3g} s, P = {pct:g} %: {m}"
        assert m["overshoot_pct"] <= pct + 1.0, where
        assert m["settling_time_s"] <= 1.2 * settling, where


@pytest.mark.slow
def test_the_plain_second_order_constant_4_misses_the_settling_spec_on_some_of_the_same_plants(monkeypatch):
    """Why SETTLE_C is 5.5, not 4 (= ln 50, one pole): with 4 some random designs settle later than 1.2 S."""
    import supervisor.tuning as tuning
    monkeypatch.setattr(tuning, "SETTLE_C", 4.0)
    rng, late = np.random.default_rng(1000), 0
    for _ in range(40):
        ident, settling, pct = random_plant_and_spec(rng)
        try:
            design_from_fit(ident, WIDE, settling_s=settling, overshoot_pct=pct, n_sigma=0.0)
        except TuningError as exc:             # the prediction misses the spec: refused, the prediction kept
            assert exc.reason == "spec" and exc.tuned.predicted["settling_time_s"] > 1.2 * settling, exc
            late += 1
    assert late >= 1


def test_an_identified_model_without_its_numbers_is_refused_naming_them():
    with pytest.raises(TuningError, match="identified: expected numbers gain, delay, T1, T2, dt .*found") as info:
        design_from_fit(SimpleNamespace(kind="sopdt", gain="1.5", delay=0.7, T1=3.0, T2=1.0, dt=0.5), WIDE,
                        r=0.5, alpha=0.3)
    assert info.value.reason == "spec"
    with pytest.raises(TuningError, match="identified: expected numbers .*found .*'delay'"):
        design_from_fit(SimpleNamespace(kind="sopdt", gain=1.5, T1=3.0, T2=1.0, dt=0.5), WIDE, r=0.5, alpha=0.3)


def test_a_design_whose_predicted_step_through_the_converters_misses_the_spec_is_refused_with_it():
    """A slow spec on a FOPDT: the disk holds every pole, but with a 12-bit ADC and DAC the tiny integral
    gain leaves y outside the 2 % band long after 1.2 S (found by an outside test: pushed, then measured
    late). The prediction runs 3 S, and the refusal carries the design and its prediction."""
    ident = fit(2.2, 0.35, 1.6, 0.0, 0.1)
    base = DesignSpec(version=2)
    with pytest.raises(TuningError, match=r"misses the spec through the unit's converters: predicted settling "
                                          r".*\(at most 9.6 s\)") as info:
        design_from_fit(ident, base, settling_s=8.0, overshoot_pct=2.0)
    e = info.value
    assert e.reason == "spec" and e.tuned is not None and e.robust.ok
    assert "ask for a faster --settling" in str(e)         # without the converters it settles in time
    assert not e.tuned.predicted["settling_time_s"] <= 9.6
    ok = design_from_fit(ident, base, settling_s=4.0, overshoot_pct=5.0)          # a faster spec it meets
    assert ok.predicted["settling_time_s"] <= 4.8 and ok.predicted["overshoot_pct"] <= 6.0


def test_the_prediction_runs_three_settling_times_of_the_spec(monkeypatch):
    import supervisor.tuning as tuning
    tuned = design_from_fit(fit(2.2, 0.35, 1.6, 0.0, 0.1), DesignSpec(version=2), settling_s=4.0, overshoot_pct=5.0)
    steps, real = [], tuning.simulate
    monkeypatch.setattr(tuning, "simulate", lambda *a, **kw: steps.append(a[3]) or real(*a, **kw))
    assert predict(tuned.result, 4.0) == tuned.predicted and steps == [120]      # 3 x 4 s / 0.1 s
    predict(tuned.result, 1.0)
    assert steps[-1] == 60                                                       # at least the design check's


@pytest.mark.parametrize("m, misses", [
    ({"overshoot_pct": 5.9, "settling_time_s": 4.7}, []),
    ({"overshoot_pct": 6.1, "settling_time_s": 4.7}, ["overshoot 6.1 % (at most 6 %)"]),
    ({"overshoot_pct": 0.0, "settling_time_s": None}, ["settling none within the run (at most 4.8 s)"]),
    ({"overshoot_pct": None, "settling_time_s": math.inf},
     ["overshoot none within the run (at most 6 %)", "settling none within the run (at most 4.8 s)"]),
])
def test_spec_misses_names_each_metric_over_its_bound(m, misses):
    assert spec_misses(m, 4.0, 5.0) == misses
