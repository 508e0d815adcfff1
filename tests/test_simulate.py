import math

import numpy as np
import pytest
import scipy.linalg

from contract.scaling import Converter
from supervisor.design import design
from supervisor.errors import ModelError
from supervisor.models import paper_model, sopdt_model
from supervisor.observer import observer_gain, paper_observer_gain
from supervisor.simulate import FloatController, metrics, phase_metrics, simulate

PAPER = paper_model()
F = paper_observer_gain()
PAPER_DISKS = [(1.0, 0.0, 40), (0.2, 0.8, 150)]     # (r, alpha, samples to run)


@pytest.mark.parametrize("r, alpha, steps", PAPER_DISKS)
def test_paper_designs_reach_the_set_point_with_zero_steady_state_error(r, alpha, steps):
    d = design(PAPER, r=r, alpha=alpha)
    res = simulate(PAPER, d.K, F, steps)
    assert abs(res["y"][-1] - 1.0) < 1e-6
    assert abs(metrics(res)["steady_state_error"]) < 1e-6
    assert math.isfinite(metrics(res)["settling_time_s"])


@pytest.mark.parametrize("r, alpha, steps", PAPER_DISKS)
def test_velocity_form_equals_position_form_2_14_with_true_states(r, alpha, steps):
    K = design(PAPER, r=r, alpha=alpha).K
    res = simulate(PAPER, K, F, steps, setpoint=[(0, 1.0), (steps // 2, -0.5)])
    x, integral, ys = np.zeros(3), 0.0, []
    for l in range(steps):                       # u = K1 sum(y0 - y) - K[1:] x, x(-1) = 0, u(-1) = 0
        y = x[0]
        ys.append(y)
        integral += res["y0"][l] - y
        u = K[0] * integral - K[1:] @ x
        x = PAPER.A @ x + PAPER.B[:, 0] * u
    np.testing.assert_allclose(res["y"], ys, atol=1e-9)


def test_cost_of_the_unconstrained_design_is_the_riccati_minimum():
    d = design(PAPER, r=1.0, alpha=0.0)
    res = simulate(PAPER, d.K, F, 200)
    Abar = np.block([[np.ones((1, 1)), PAPER.C @ PAPER.A], [np.zeros((3, 1)), PAPER.A]])
    Bbar = np.vstack([PAPER.C @ PAPER.B, PAPER.B])
    P = scipy.linalg.solve_discrete_are(Abar, Bbar, np.diag([1.0, 0, 0, 0]), np.array([[1.0]]))
    assert metrics(res)["J"] == pytest.approx(P[0, 0], rel=1e-9)    # xbar(0) = [-1, 0, 0, 0]


def test_paper_controller_on_the_true_zoh_plant_settles():
    zoh = sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0)
    d = design(PAPER, r=1.0, alpha=0.0)
    res = simulate(PAPER, d.K, F, 200, plant_model=zoh)
    assert abs(res["y"][-1] - 1.0) < 1e-6
    assert metrics(res)["overshoot_pct"] > metrics(simulate(PAPER, d.K, F, 200))["overshoot_pct"]


def test_zoh_design_with_deadbeat_observer_rejects_a_load_step():
    zoh = sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0)
    d = design(zoh, r=0.6, alpha=0.2)
    res = simulate(zoh, d.K, observer_gain(zoh.A, zoh.C), 120, disturbance=[(60, 0.3)])
    assert np.max(np.abs(res["y"][60:] - 1.0)) > 0.05          # the load is felt ...
    assert abs(res["y"][-1] - 1.0) < 1e-6                        # ... and removed by the integral


class WindupController(FloatController):
    """The same law but the accumulator keeps the unclamped sum (integrator windup)."""

    def step(self, y, y0, u_applied_prev):
        x0 = self.A @ self.x_hat + self.B * u_applied_prev
        x_hat = x0 + self.f * (y - self.C @ x0)
        self.acc = getattr(self, "acc", 0.0) + self.K[0] * (y0 - y) - self.K[1:] @ (x_hat - self.x_hat)
        self.x_hat = x_hat
        return min(max(self.acc, self.u_min), self.u_max)


def first_unsaturated(controller_cls, K, reverse_at, u_max):
    from plant_sim.plant import LinearPlant
    plant = LinearPlant(PAPER.A, PAPER.B, PAPER.C)
    ctrl = controller_cls(K, PAPER.A, PAPER.B, PAPER.C, F, -u_max, u_max)
    u = 0.0
    for l in range(200):
        u = ctrl.step(plant.output(), 1.0 if l < reverse_at else 0.0, u)
        if l >= reverse_at and u < u_max:
            return l
        plant.step(u)
    return math.inf


def test_clamped_velocity_form_leaves_saturation_at_once_when_the_error_reverses():
    K = design(PAPER, r=1.0, alpha=0.0).K
    u_max = 0.3                                   # DC gain 1.87: y <= 0.56 < 1, so u sits at the limit
    res = simulate(PAPER, K, F, 60, setpoint=[(0, 1.0), (30, 0.0)], u_max=u_max)
    assert np.all(res["u"][10:30] == u_max)
    assert first_unsaturated(FloatController, K, 30, u_max) == 30
    assert first_unsaturated(WindupController, K, 30, u_max) > 40


def test_seeded_noise_is_reproducible():
    K = design(PAPER, r=1.0, alpha=0.0).K
    a = simulate(PAPER, K, F, 50, noise_std=0.01, seed=7)
    b = simulate(PAPER, K, F, 50, noise_std=0.01, seed=7)
    c = simulate(PAPER, K, F, 50, noise_std=0.01, seed=8)
    for key in ("y", "y_meas", "u"):
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["y_meas"], c["y_meas"])
    assert 0.005 < np.std(a["y_meas"] - a["y"]) < 0.02
    quiet = simulate(PAPER, K, F, 50)
    np.testing.assert_array_equal(quiet["y_meas"], quiet["y"])


def test_adc_and_dac_quantise_what_the_controller_sees_and_the_plant_gets():
    K = design(PAPER, r=1.0, alpha=0.0).K
    adc = Converter.from_range(10, -2.0, 2.0)
    dac = Converter.from_range(8, -1.0, 1.0)
    res = simulate(PAPER, K, F, 80, adc=adc, dac=dac)
    np.testing.assert_allclose(np.round(res["y_meas"] / adc.lsb) * adc.lsb, res["y_meas"], atol=1e-12)
    np.testing.assert_allclose(np.round(res["u"] / dac.lsb) * dac.lsb, res["u"], atol=1e-12)
    assert np.max(np.abs(res["y"][40:] - 1.0)) < 3 * dac.lsb * 1.8706 + adc.lsb


def test_result_layout():
    K = design(PAPER, r=1.0, alpha=0.0).K
    res = simulate(PAPER, K, F, 10, setpoint=[(3, 2.0)])
    for key in ("sample", "t_s", "y0", "y", "y_meas", "u", "du"):
        assert res[key].shape == (10,)
    np.testing.assert_array_equal(res["y0"], [0, 0, 0, 2, 2, 2, 2, 2, 2, 2])
    np.testing.assert_allclose(np.cumsum(res["du"]), res["u"])
    np.testing.assert_allclose(res["observer_poles"], 0.0, atol=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    ({"steps": 0}, "steps: expected an integer >= 1"),
    ({"steps": 5, "setpoint": [(0, "high")]}, r"setpoint: expected a number or \[\(sample, value\)"),
    ({"steps": 5, "noise_std": -1.0}, "noise_std: expected a finite number >= 0"),
    ({"steps": 5, "u_min": 1.0, "u_max": 0.0}, "expected u_min < u_max"),
])
def test_bad_simulation_arguments(kwargs, match):
    K = design(PAPER, r=1.0, alpha=0.0).K
    with pytest.raises(ModelError, match=match):
        simulate(PAPER, K, F, **kwargs)


def hand_result(y, y0, du, dt_s=1.0):
    n = len(y)
    return {"sample": np.arange(n), "t_s": np.arange(n) * dt_s, "y": np.array(y, float),
            "y0": np.array(y0, float), "du": np.array(du, float)}


def test_metrics_on_a_hand_made_response():
    y = [0.0, 0.25, 0.5, 0.75, 1.0, 1.1, 0.95, 1.0, 1.0, 1.0]
    du = [1.0, -0.5] + [0.0] * 8
    m = metrics(hand_result(y, [1.0] * 10, du, dt_s=2.0))
    assert m["rise_time_s"] == pytest.approx((3.6 - 0.4) * 2.0)       # 10 % at sample 0.4, 90 % at 3.6
    assert m["overshoot_pct"] == pytest.approx(10.0)
    assert m["settling_time_s"] == pytest.approx(7 * 2.0)             # last sample outside 2 %: 6
    assert m["oscillations"] == 2                                     # below -> above -> below
    assert m["steady_state_error"] == pytest.approx(0.0)
    J = sum((1 - v) ** 2 for v in y) + 1.0 + 0.25
    assert m["J"] == pytest.approx(J)
    assert metrics(hand_result(y, [1.0] * 10, du), q=2.0, h=0.0)["J"] == pytest.approx(2 * (J - 1.25))


def test_metrics_of_a_response_that_does_not_settle():
    m = metrics(hand_result([0.0, 0.3, 0.5, 0.6], [1.0] * 4, [0.0] * 4))
    assert m["rise_time_s"] == math.inf and m["settling_time_s"] == math.inf
    assert m["steady_state_error"] == pytest.approx(0.4)


def test_phase_metrics_measure_the_second_step_from_its_own_start():
    K = design(PAPER, r=1.0, alpha=0.0).K
    res = simulate(PAPER, K, F, 80, setpoint=[(0, 1.0), (40, 0.5)])
    first, second = phase_metrics(res, 0, 40), phase_metrics(res, 40, 80)
    assert abs(second["steady_state_error"]) < 1e-9
    assert second["settling_time_s"] == pytest.approx(first["settling_time_s"])   # linear: same shape
    assert second["overshoot_pct"] == pytest.approx(first["overshoot_pct"], rel=1e-6)
    with pytest.raises(ModelError, match=r"expected 0 <= start < stop <= 80"):
        phase_metrics(res, 50, 90)
