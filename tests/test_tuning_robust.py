"""The robust check (supervisor.tuning_robust): corner plants, the closed-loop matrix, the verdict."""
from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from plant_sim.plant import LinearPlant
from supervisor.observer import observer_poles
from supervisor.pipeline import build
from supervisor.simulate import simulate
from supervisor.spec import DesignSpec, ModelSpec
from supervisor.tuning import TuningError, design_from_fit
from supervisor.tuning_robust import (MAX_DELAY_SAMPLES, closed_loop_matrix, corner_plant, corners,
                                      robust_check)

NOMINAL = dict(gain=1.5, delay=0.7, T1=3.0, T2=1.0, dt=0.5)
BASE = DesignSpec(u_range=(-8.0, 8.0))


def ident(sigma, **over):
    p = {**NOMINAL, **over}
    return SimpleNamespace(kind="sopdt" if p["T2"] > 0 else "fopdt", sigma=sigma, **p)


@pytest.fixture(scope="module")
def nominal():
    """The design for the nominal plant, by the pipeline (disk |z - 0.5| < 0.4)."""
    return build(DesignSpec(model=ModelSpec(kind="sopdt", gain=1.5, delay_s=0.7, T1_s=3.0, T2_s=1.0, dt_s=0.5),
                            r=0.4, alpha=0.5, u_range=(-8.0, 8.0)))


def step_response(model, n):
    plant, out = LinearPlant(model.A, model.B, model.C), []
    for _ in range(n):
        out.append(plant.output())
        plant.step(1.0)
    return np.array(out)


@pytest.mark.parametrize("delay", [0.0, 0.3, 1.0, 1.7, 6.2])
def test_a_corner_plant_is_the_sopdt_model_with_its_whole_dead_time_samples_as_a_shift(delay):
    """Independently: the step response of sopdt_model with the fractional part, delayed by k whole samples."""
    k, rest = int(delay // 0.5), delay - int(delay // 0.5) * 0.5
    inner = step_response(corner_plant(1.5, rest, 3.0, 1.0, 0.5), 60)
    expected = np.concatenate([np.zeros(k), inner[:60 - k]])
    assert np.allclose(step_response(corner_plant(1.5, delay, 3.0, 1.0, 0.5), 60), expected, atol=1e-12)


def test_a_corner_plant_within_what_the_unit_holds_has_the_sopdt_models_response():
    from supervisor.models import sopdt_model
    m = sopdt_model(1.5, 2.2, 3.0, 1.0, 0.5)
    assert np.allclose(step_response(corner_plant(1.5, 2.2, 3.0, 1.0, 0.5), 50), step_response(m, 50), atol=1e-12)


def test_on_the_nominal_plant_the_loop_has_the_designs_and_the_observers_poles(nominal):
    """The separation principle: eig = eig(Abar - Bbar K) and eig((I - f C) A) (compared as polynomials)."""
    M = closed_loop_matrix(nominal.model, nominal.model, nominal.design.K, nominal.f)
    expected = np.concatenate([nominal.design.poles, observer_poles(nominal.model.A, nominal.model.C, nominal.f)])
    assert np.allclose(np.poly(np.linalg.eigvals(M)), np.poly(expected), atol=1e-9)


def test_the_matrix_propagates_as_the_float_simulation_of_the_loop_does(nominal):
    """s(l+1) = M s(l) + b y0 against supervisor.simulate's FloatController on a mismatched plant.

    A constant set-point y0 adds K1 y0 to du (2.14): b = K1 y0 in the u row and Bp K1 y0 in the plant rows.
    """
    plant = corner_plant(1.8, 1.1, 2.5, 0.8, 0.5)
    run = simulate(nominal.model, nominal.design.K, nominal.f, 40, setpoint=1.0, plant_model=plant)
    M = closed_loop_matrix(plant, nominal.model, nominal.design.K, nominal.f)
    k1 = nominal.design.K[0]
    b = np.concatenate([plant.B[:, 0] * k1, np.zeros(nominal.model.n), [k1]])
    s, ys = np.zeros(plant.n + nominal.model.n + 1), []
    for _ in range(40):
        ys.append(float(plant.C[0] @ s[:plant.n]))
        s = M @ s + b
    assert np.allclose(ys, run["y"], atol=1e-9)
    assert np.allclose(s[-1], run["u"][-1], atol=1e-9)


def test_corners_are_the_16_or_8_sign_combinations_clipped_to_physical_values():
    sig = {"gain": 0.1, "delay": 0.5, "T1": 0.2, "T2": 0.6}
    box = corners(ident(sig), 2.0)
    assert len(box) == 16 and len({tuple(c.values()) for c in box}) == 16
    assert {c["gain"] for c in box} == {1.3, 1.7} and {c["T1"] for c in box} == {2.6, 3.4}
    assert {c["delay"] for c in box} == {0.0, 1.7} and {c["T2"] for c in box} == {0.0, 2.2}   # 0.7 - 1, 1 - 1.2
    fo = corners(ident(sig, T2=0.0), 2.0)
    assert len(fo) == 8 and all(c["T2"] == 0.0 for c in fo)
    assert corners(ident(sig), 0.0) == [{"gain": 1.5, "delay": 0.7, "T1": 3.0, "T2": 1.0}]
    neg = corners(ident({**sig, "gain": 1.0}, gain=-1.5), 2.0)
    assert {c["gain"] for c in neg} == {-3.5, -1.5e-3}                     # the sign kept, |gain| clipped


def test_a_tight_box_is_robust(nominal):
    rob = robust_check(nominal, ident({"gain": 0.005, "delay": 0.005, "T1": 0.01, "T2": 0.01}), 2.0)
    assert rob.ok and rob.corners == 16 and 0 < rob.worst_margin < 1
    assert rob.disk_margin == pytest.approx(nominal.design.disk_margin)
    d = json.loads(json.dumps(rob.to_dict()))
    assert d["ok"] is True and set(d["worst_corner"]) == {"gain", "delay", "T1", "T2"}
    assert d["margin_to"] == "unit circle" and d["worst_margin"] == pytest.approx(1 - math.hypot(*d["worst_pole"]))


def test_a_wide_box_whose_corner_the_float_simulation_shows_unstable_is_not_robust(nominal):
    """Ground truth without the matrix: the loop on the worst corner diverges in supervisor.simulate."""
    rob = robust_check(nominal, ident({"gain": 2.0, "delay": 0.4, "T1": 0.01, "T2": 0.01}), 2.0)   # gain up to 5.5
    assert not rob.ok and rob.worst_margin < 0
    c = rob.worst_corner
    plant = corner_plant(c["gain"], c["delay"], c["T1"], c["T2"], 0.5)
    y = simulate(nominal.model, nominal.design.K, nominal.f, 200, setpoint=1.0, plant_model=plant)["y"]
    assert np.max(np.abs(y[-20:])) > 1e3
    calm = corner_plant(1.5 * 1.02, 0.7, 3.0, 1.0, 0.5)                     # and near the nominal it settles
    y = simulate(nominal.model, nominal.design.K, nominal.f, 200, setpoint=1.0, plant_model=calm)["y"]
    assert abs(y[-1] - 1.0) < 1e-6


def test_a_parameter_the_data_do_not_determine_is_not_robust(nominal):
    rob = robust_check(nominal, ident({"gain": 0.01, "delay": math.inf, "T1": 0.01, "T2": 0.01}), 2.0)
    assert not rob.ok and rob.worst_margin == -math.inf and rob.worst_corner["delay"] == math.inf
    far = robust_check(nominal, ident({"gain": 0.01, "delay": MAX_DELAY_SAMPLES, "T1": 0.01, "T2": 0.01}), 2.0)
    assert not far.ok


def test_design_from_fit_refuses_a_design_that_is_not_robust_and_says_where():
    wide = ident({"gain": 2.0, "delay": 0.4, "T1": 0.01, "T2": 0.01})
    with pytest.raises(TuningError, match=r"not robust: at the 2 sigma corner gain 5\.5, .* \|z\| = [\d.]+ >= 1") as info:
        design_from_fit(wide, BASE, r=0.4, alpha=0.5)
    err = info.value
    assert err.reason == "robust" and not err.robust.ok and err.tuned.robust is err.robust
    assert err.tuned.result.gainset is not None                           # the design itself was made
    tight = design_from_fit(wide, BASE, r=0.4, alpha=0.5, n_sigma=0.1)     # the same fit, a narrower box
    assert tight.robust.ok and tight.robust.n_sigma == 0.1
