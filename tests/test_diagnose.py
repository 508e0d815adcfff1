import numpy as np
import pytest

from supervisor.diagnose import divergence_causes, response_warnings, rounding_gain, saturated_samples
from supervisor.models import Model


def step_run(y, u, y0=1.0):
    """A run dict as :func:`supervisor.simulate.simulate` returns it, from given y and u."""
    y, u = np.asarray(y, float), np.asarray(u, float)
    l = np.arange(len(y))
    return {"sample": l, "t_s": l * 1.0, "y0": np.full(len(y), y0), "y": y, "y_meas": y, "u": u,
            "du": np.diff(u, prepend=0.0)}


def test_saturated_samples_counts_samples_within_half_a_count_of_either_limit():
    u = [-1.0, -0.9996, -0.5, 0.0, 0.9994, 1.0, 1.0]
    assert saturated_samples(u, -1.0, 1.0, lsb=0.001) == 4       # -1, -0.9996, 1, 1 (0.9994 is 0.6 count off)


def test_response_warnings_name_saturation_of_most_samples_and_a_huge_overshoot():
    y = np.concatenate([[0.0], np.full(59, 10.36)])              # 936 % overshoot, never back
    run = step_run(y, np.full(60, 2.0))
    notes = response_warnings(run, -2.0, 2.0, u_lsb=0.001)
    assert notes == ["warning: the design saturates the DAC for 60 of 60 samples of a set-point step "
                     "(the linear design (2.12) does not describe the loop there)",
                     "warning: the design overshoots a set-point step by 936 %"]


def test_response_warnings_are_silent_for_a_plain_step():
    y = 1.0 - 0.5 ** np.arange(60)
    u = np.concatenate([[2.0, 2.0], np.full(58, 0.5)])          # 2 of 60 samples at the limit: the transient
    assert response_warnings(step_run(y, u), -2.0, 2.0, u_lsb=0.001) == []


def test_rounding_gain_of_a_one_state_loop_matches_the_hand_computed_response():
    # x(l+1) = u(l), y = x; dead-beat f = 1; K = [0.5, 0.25]. One ADC count (1.0) at l = 0 gives, by (2.14)/(3.4):
    # u(0) = -(K1 + K2) = -0.75, u(1) = u(0) - 0.75 u(0) + 0.25 = 0.0625, u(2) = -0.171875, then smaller.
    # One DAC count of output rounding moves u by at most 0.75 * 1.0 too (the same loop, kicked one sample later).
    m = Model(A=np.zeros((1, 1)), B=np.ones((1, 1)), C=np.ones((1, 1)), dt_s=1.0)
    assert rounding_gain(m, m, [0.5, 0.25], [1.0], y_lsb=1.0, u_lsb=1.0, steps=30) == pytest.approx(0.75)
    assert rounding_gain(m, m, [0.5, 0.25], [1.0], y_lsb=2.0, u_lsb=0.5, steps=30) == pytest.approx(3.0)


def test_divergence_causes_say_what_explains_the_difference():
    y = np.concatenate([[0.0], np.full(59, 1.0)])
    sat = step_run(y, np.concatenate([np.full(48, 1.5), np.full(12, 0.7)]))
    assert divergence_causes(sat, 0.4, 0.0, 1.5, 0.01, 1) == "the design saturates the DAC for 48 of 60 samples"
    calm = step_run(y, np.full(60, 0.7))
    assert divergence_causes(calm, 4.31, 0.0, 1.5, 0.01, 1) == \
        "one count of rounding is amplified to 4.31 DAC counts by the loop"
    assert divergence_causes(calm, 0.9, 0.0, 1.5, 0.01, 1).startswith("no saturation, overshoot or rounding")
