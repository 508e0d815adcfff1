"""supervisor.closed_loop: the closed-loop check's metrics, measured on y smoothed against the noise."""
import numpy as np
import pytest

from supervisor.closed_loop import SMOOTH_SHARE, metrics, smooth, smoothing_samples
from supervisor.simulate import phase_metrics


def test_no_noise_or_no_step_needs_no_smoothing():
    assert smoothing_samples(0.0, 1.0, 2.0, 0.1) == (1, False)
    assert smoothing_samples(0.01, 0.0, 2.0, 0.1) == (1, False)


@pytest.mark.parametrize("sigma, step, rise_s, expected", [
    (3 * SMOOTH_SHARE, 1.0, 10.0, (9, False)),            # (sigma / (share |step|))^2 = 9
    (2 * SMOOTH_SHARE, 1.0, 10.0, (3, False)),            # 4, made odd (centred) downward
    (5 * SMOOTH_SHARE, -2.0, 10.0, (7, False)),           # 6.25 -> 7, from |step|
    (10 * SMOOTH_SHARE, 1.0, 1.0, (5, True)),             # 100 asked, half of the 10 rise samples allowed
    (10 * SMOOTH_SHARE, 1.0, None, (1, True)),            # no predicted rise: no smoothing, and says so
])
def test_the_window_brings_the_noise_to_its_share_of_the_step_within_half_the_rise(sigma, step, rise_s, expected):
    assert smoothing_samples(sigma, step, rise_s, 0.1) == expected


def test_smooth_is_a_centred_moving_average_with_the_ends_held():
    y = np.array([0.0, 0.0, 3.0, 0.0, 0.0])
    assert smooth(y, 3) == pytest.approx([0.0, 1.0, 1.0, 1.0, 0.0])
    assert smooth(y, 1) == pytest.approx(y) and smooth(y, 1) is not y


def _first_order(n=300, dt=0.1, T=1.0, step=1.0):
    t = np.arange(n) * dt
    return np.concatenate([[0.0], step * (1 - np.exp(-t[:-1] / T))])


def test_noise_no_longer_decides_the_settling_time_and_overshoot_and_the_raw_metrics_stay_reported():
    rng = np.random.default_rng(4)
    truth = _first_order()
    sigma = 0.015                                       # 1.5 % of the step: 0.75 of the 2 % band
    y = truth + rng.normal(0.0, sigma, truth.size)
    u = np.zeros_like(y)
    m = metrics(y, u, 0.0, 1.0, 0.1, 1.0, 1.0, sigma, rise_s=2.2)
    exact = phase_metrics({"y": truth, "y0": np.r_[0.0, np.ones(truth.size - 1)], "du": u,
                           "t_s": np.arange(truth.size) * 0.1}, 1, None, dt_s=0.1)
    assert m["smoothing_samples"] == 11 and m["noise_limited"] is True      # 21 asked, 11 allowed
    assert m["raw"]["settling_time_s"] is None or m["raw"]["settling_time_s"] > 2 * exact["settling_time_s"]
    assert m["settling_time_s"] == pytest.approx(exact["settling_time_s"], rel=0.25)
    assert m["raw"]["overshoot_pct"] > 2.0 and m["overshoot_pct"] < 1.5     # the raw maximum is the noise's
    assert m["step"] == [0.0, 1.0] and m["samples"] == truth.size - 1
