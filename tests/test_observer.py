import math

import numpy as np
import pytest
import scipy.linalg

from supervisor.errors import ModelError
from supervisor.models import paper_model, sopdt_model
from supervisor.observer import observer_gain, observer_poles, paper_observer_gain


def run_observer(model, f, steps=12, seed=3):
    """Run (3.4) against the model from a wrong initial estimate; return the estimation errors."""
    rng = np.random.default_rng(seed)
    A, B, C = model.A, model.B[:, 0], model.C[0]
    x = rng.normal(size=model.n)
    x_hat = np.zeros(model.n)
    errors = []
    for _ in range(steps):
        u = rng.normal()
        x = A @ x + B * u
        x0 = A @ x_hat + B * u
        x_hat = x0 + f * (C @ x - C @ x0)
        errors.append(np.linalg.norm(x - x_hat))
    return np.array(errors)


def test_paper_gain_is_dead_beat_for_the_paper_model():
    m = paper_model()
    f = paper_observer_gain()
    np.testing.assert_allclose(f, [1.0, 0.632, 0.632 ** 2])
    np.testing.assert_allclose(observer_poles(m.A, m.C, f), 0.0, atol=1e-6)
    E = (np.eye(3) - np.outer(f, m.C[0])) @ m.A
    np.testing.assert_allclose(np.linalg.matrix_power(E, 3), 0.0, atol=1e-12)   # nilpotent
    assert run_observer(m, f)[2] < 1e-12


def test_misprinted_3_5_gain_is_not_dead_beat():
    m = paper_model()
    f = paper_observer_gain()
    D = np.diag([1.0, 1.0, 0.632])              # (3.5): xhat3 = s xhat3^0 + s^2 (y - xhat1^0)
    A_35 = (D - np.outer(f, m.C[0])) @ m.A       # xhat(l) = (D - f c) A xhat(l-1) + ...
    assert np.max(np.abs(np.linalg.eigvals(A_35))) > 0.1


def test_deadbeat_design_reproduces_the_paper_gain():
    m = paper_model()
    np.testing.assert_allclose(observer_gain(m.A, m.C, "deadbeat"), paper_observer_gain(), atol=1e-12)


@pytest.mark.parametrize("model", [sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0), sopdt_model(2.0, 1.7, 3.0, 0.0, 1.0)],
                         ids=["sopdt", "fopdt"])
def test_deadbeat_observer_converges_in_n_steps_on_zoh_models(model):
    f = observer_gain(model.A, model.C, "deadbeat")
    assert np.max(np.abs(observer_poles(model.A, model.C, f))) < 1e-3   # a nilpotent Jordan block, roundoff-split
    errors = run_observer(model, f, steps=model.n + 3)
    assert errors[model.n - 1] < 1e-9 < errors[0]


def test_pole_placement_places_the_requested_poles():
    m = paper_model()
    want = [0.0, 0.3 + 0.2j, 0.3 - 0.2j]      # A's double zero eigenvalue makes one pole fixed at 0
    f = observer_gain(m.A, m.C, "poles", poles=want)
    np.testing.assert_allclose(np.sort_complex(observer_poles(m.A, m.C, f)), np.sort_complex(want), atol=1e-9)
    assert (m.C @ f).item() == pytest.approx(1.0)


def test_pole_placement_names_a_fixed_mode():
    m = paper_model()
    with pytest.raises(ModelError, match="found modes fixed at z = 0"):
        observer_gain(m.A, m.C, "poles", poles=[0.1, 0.2, 0.3])


def test_pole_placement_on_an_invertible_a_places_any_stable_poles():
    A = np.array([[0.9, 0.2], [0.0, 0.7]])
    C = np.array([1.0, 0.0])
    f = observer_gain(A, C, "poles", poles=[0.1, -0.2])
    np.testing.assert_allclose(np.sort(observer_poles(A, C, f).real), [-0.2, 0.1], atol=1e-10)


def test_kalman_gain_is_the_current_estimate_gain_from_the_dare():
    m = sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0)
    W, V = np.diag([0.1, 0.2, 0.05]), 0.5
    f = observer_gain(m.A, m.C, "kalman", W=W, V=V)
    P = scipy.linalg.solve_discrete_are(m.A.T, m.C.T, W, np.array([[V]]))   # a-priori covariance
    M = P - P @ m.C.T @ m.C @ P / ((m.C @ P @ m.C.T).item() + V)           # a-posteriori
    np.testing.assert_allclose(m.A @ M @ m.A.T + W, P, atol=1e-10)
    np.testing.assert_allclose(f, (P @ m.C.T)[:, 0] / ((m.C @ P @ m.C.T).item() + V), atol=1e-12)
    assert np.max(np.abs(observer_poles(m.A, m.C, f))) < 1


def test_unobservable_model_is_rejected():
    A = np.diag([0.5, 0.3])
    with pytest.raises(ModelError, match=r"expected \(A, C\) observable"):
        observer_gain(A, [1.0, 0.0], "deadbeat")


@pytest.mark.parametrize("kwargs, match", [
    ({"method": "luenberger"}, "method: expected one of"),
    ({"method": "poles"}, "poles: expected n poles for method 'poles', found None"),
    ({"method": "poles", "poles": [0.0, 0.5]}, "poles: expected 3 poles, found 2"),
    ({"method": "poles", "poles": [0.0, 1.2, 0.5]}, r"poles: expected \|pole\| < 1"),
    ({"method": "kalman", "W": np.eye(2)}, r"W: expected a finite \(3, 3\) matrix"),
    ({"method": "kalman", "V": 0.0}, "V: expected a finite number > 0"),
])
def test_bad_observer_arguments_raise_model_error(kwargs, match):
    m = paper_model()
    with pytest.raises(ModelError, match=match):
        observer_gain(m.A, m.C, **kwargs)


@pytest.mark.parametrize("s", [math.nan, math.inf, 0.0, 1.0, -0.3, "0.6"])
def test_paper_gain_refuses_a_damping_outside_0_1(s):
    with pytest.raises(ModelError, match="observer: damping: expected a finite number 0 < s < 1"):
        paper_observer_gain(s)


@pytest.mark.parametrize("gain", [1e-9, 1e5])
def test_observability_does_not_depend_on_the_plant_gain(gain):
    m = sopdt_model(gain, 0.3, 1.5, 1.2, 1.0)          # the delay state reaches y through A[0, 2] ~ gain
    f = observer_gain(m.A, m.C, "deadbeat")
    np.testing.assert_allclose(run_observer(m, f, steps=6)[3:], 0.0, atol=1e-9 * max(1.0, gain))
