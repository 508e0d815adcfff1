"""Float closed-loop simulation of the two-level controller, and step-response metrics.

The controller is the velocity form of (2.14) with the current-estimate observer (3.4):

    x0(l)   = A xhat(l-1) + B u(l-1)
    xhat(l) = x0(l) + f (y(l) - C x0(l))
    du(l)   = K1 (y0(l) - y(l)) - K[1:] . (xhat(l) - xhat(l-1))
    u(l)    = clamp(u(l-1) + du(l), u_min, u_max)

Storing the *clamped* u as the accumulator is the anti-windup: when the error
reverses, u leaves the limit on the very next sample.
"""
from __future__ import annotations

import math

import numpy as np

from plant_sim.plant import LinearPlant, schedule_at, step_schedule

from .errors import ModelError
from .models import Model
from .observer import observer_poles

__all__ = ["FloatController", "simulate", "metrics", "phase_metrics", "schedule", "crossing_time"]


class FloatController:
    """The chip's control law (2.14) in velocity form with the observer (3.4), in float64.

    Parameters
    ----------
    K : array_like (n+1,)
        [K1 (integral), K2, ..., K(n+1)].
    A, B, C : array_like
        The model the observer runs on.
    f : array_like (n,)
        Observer gain of (3.4).
    u_min, u_max : float
        Actuator limits; the accumulator stores the clamped value (no windup).
    """

    def __init__(self, K, A, B, C, f, u_min: float = -math.inf, u_max: float = math.inf):
        self.A = np.asarray(A, dtype=float)
        n = self.A.shape[0]
        self.B = np.asarray(B, dtype=float).reshape(n)
        self.C = np.asarray(C, dtype=float).reshape(n)
        self.K = np.asarray(K, dtype=float).reshape(-1)
        self.f = np.asarray(f, dtype=float).reshape(-1)
        if self.K.shape != (n + 1,) or self.f.shape != (n,):
            raise ModelError(f"controller: expected K ({n + 1},) and f ({n},), found {self.K.shape} and {self.f.shape}")
        if not (u_min < u_max):
            raise ModelError(f"controller: expected u_min < u_max, found [{u_min}, {u_max}]")
        self.u_min, self.u_max = float(u_min), float(u_max)
        self.reset()

    def reset(self, u0: float = 0.0, x_hat0=None) -> None:
        """Start from u(-1) = u0 with xhat(-1) = x_hat0 (default: the steady state (I - A)^-1 B u0, (2.5))."""
        n = self.A.shape[0]
        self.u = min(max(float(u0), self.u_min), self.u_max)
        if x_hat0 is None:
            self.x_hat = np.linalg.solve(np.eye(n) - self.A, self.B * self.u)
        else:
            self.x_hat = np.asarray(x_hat0, dtype=float).reshape(n).copy()
        self.du = 0.0

    def step(self, y: float, y0: float, u_applied_prev: float) -> float:
        """One sample: measured y(l), set-point y0(l), input the plant actually got at l-1 -> u(l)."""
        x0 = self.A @ self.x_hat + self.B * u_applied_prev
        x_hat = x0 + self.f * (y - self.C @ x0)
        self.du = self.K[0] * (y0 - y) - self.K[1:] @ (x_hat - self.x_hat)
        self.u = min(max(self.u + self.du, self.u_min), self.u_max)
        self.x_hat = x_hat
        return self.u


def schedule(spec, steps: int, key: str) -> np.ndarray:
    """Per-sample values of a constant or a list [(sample, value), ...] (0 before the first entry).

    The schedule is :func:`plant_sim.plant.step_schedule`'s, the one the integer simulation and
    the plant's I/O node read.
    """
    try:
        entries = step_schedule(spec, key)
    except ValueError as exc:
        raise ModelError(f"simulate: {exc}") from None
    return np.array([schedule_at(entries, l) for l in range(steps)], dtype=float)


def _check_run(steps, noise_std) -> None:
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ModelError(f"simulate: steps: expected an integer >= 1, found {steps!r}")
    if not (math.isfinite(noise_std) and noise_std >= 0):
        raise ModelError(f"simulate: noise_std: expected a finite number >= 0, found {noise_std!r}")


def _through(converter, value: float) -> float:
    """``value`` as the converter passes it (quantised to a count), or as it is without one."""
    return value if converter is None else converter.to_value(converter.to_counts(value))


def simulate(model: Model, K, f, steps: int, setpoint=1.0, u_min: float = -math.inf,
             u_max: float = math.inf, adc=None, dac=None, plant_model: Model | None = None,
             noise_std: float = 0.0, seed: int = 0, disturbance=None) -> dict:
    """Closed loop of :class:`FloatController` on :class:`plant_sim.plant.LinearPlant`.

    Per sample l: y(l) = plant output; y_meas = y + noise, then through the ADC
    (``adc.to_value(adc.to_counts(.))``) if given; u = controller.step(y_meas, y0(l),
    u_applied(l-1)); u_applied = through the DAC if given; plant.step(u_applied, d(l)).

    Parameters
    ----------
    model : Model
        The controller's (observer's) model.
    K, f : array_like
        Gain (n+1,) and observer gain (n,).
    steps : int
        Number of samples.
    setpoint, disturbance : float or list of (sample, value)
        Piecewise-constant y0 and input load d (0 before the first entry).
    u_min, u_max : float
        Actuator limits.
    adc, dac : contract.scaling.Converter, optional
    plant_model : Model, optional
        The true plant (default ``model``), e.g. the ZOH model of (3.1) under the paper's design.
    noise_std, seed : float, int
        Gaussian measurement noise, from ``numpy.random.default_rng(seed)``.

    Returns
    -------
    dict of ndarray
        ``sample``, ``t_s``, ``y0``, ``y`` (true), ``y_meas``, ``u`` (applied),
        ``du`` (applied increment u(l) - u(l-1), u(-1) = 0), ``x_hat`` (steps, n),
        ``observer_poles`` (n,).
    """
    _check_run(steps, noise_std)
    plant_model = model if plant_model is None else plant_model
    plant = LinearPlant(plant_model.A, plant_model.B, plant_model.C)
    ctrl = FloatController(K, model.A, model.B, model.C, f, u_min, u_max)
    y0, d = schedule(setpoint, steps, "setpoint"), schedule(disturbance, steps, "disturbance")
    noise = np.random.default_rng(seed).normal(0.0, noise_std, steps) if noise_std > 0 else np.zeros(steps)
    y, y_meas, u, du = (np.zeros(steps) for _ in range(4))
    x_hat = np.zeros((steps, model.n))
    u_prev = 0.0
    for l in range(steps):
        y[l] = plant.output()
        y_meas[l] = _through(adc, y[l] + noise[l])
        u[l] = _through(dac, ctrl.step(y_meas[l], y0[l], u_prev))
        du[l], x_hat[l], u_prev = u[l] - u_prev, ctrl.x_hat, u[l]
        plant.step(u[l], d[l])
    sample = np.arange(steps)
    return {"sample": sample, "t_s": sample * model.dt_s, "y0": y0, "y": y, "y_meas": y_meas,
            "u": u, "du": du, "x_hat": x_hat, "observer_poles": observer_poles(model.A, model.C, f)}


def crossing_time(s: np.ndarray, level: float) -> float:
    """First (linearly interpolated) sample index where s reaches level; inf if never."""
    idx = np.flatnonzero(s >= level)
    if idx.size == 0:
        return math.inf
    i = int(idx[0])
    if i == 0 or s[i] == s[i - 1]:
        return float(i)
    return (i - 1) + (level - s[i - 1]) / (s[i] - s[i - 1])


def phase_metrics(result: dict, start: int = 0, stop: int | None = None, q: float = 1.0,
                  h: float = 1.0, dt_s: float | None = None, band: float = 0.02) -> dict:
    """Step-response metrics of the window [start, stop) after a set-point step at ``start``.

    The step size is S = y0(stop-1) - y0(start-1) (y(start) if start = 0); times
    are measured from sample ``start``.

    Returns
    -------
    dict
        ``rise_time_s``: 10 % to 90 % of S (linear interpolation; inf if 90 % is never reached);
        ``settling_time_s``: time after which |y - y0_final| <= band |S| for the rest of the
        window (inf if the last sample is outside);
        ``overshoot_pct``: max(0, largest excursion beyond y0_final in the direction of S) / |S| * 100;
        ``oscillations``: number of half periods, i.e. sign changes of y - y0_final counted over
        the samples outside the band (so noise inside the band does not count);
        ``steady_state_error``: y0_final - mean of y over the last 10 % of the window (>= 1 sample);
        ``J``: the cost (1.3), sum of q (y0 - y)^2 + h du^2 over the window.
        With S = 0 the step metrics are nan.
    """
    y_all, y0_all = np.asarray(result["y"]), np.asarray(result["y0"])
    stop = len(y_all) if stop is None else stop
    if not 0 <= start < stop <= len(y_all):
        raise ModelError(f"metrics: expected 0 <= start < stop <= {len(y_all)}, found [{start}, {stop})")
    if dt_s is None:
        t = np.asarray(result["t_s"])
        dt_s = float(t[1] - t[0]) if len(t) > 1 else 1.0
    y, y0, du = y_all[start:stop], y0_all[start:stop], np.asarray(result["du"])[start:stop]
    final = float(y0[-1])
    before = float(y0_all[start - 1]) if start > 0 else float(y_all[start])
    S = final - before
    tail = max(1, len(y) // 10)
    out = {"steady_state_error": final - float(np.mean(y[-tail:])),
           "J": float(np.sum(q * (y0 - y) ** 2 + h * du ** 2))}
    if S == 0:
        out.update(rise_time_s=math.nan, settling_time_s=math.nan, overshoot_pct=math.nan, oscillations=0)
        return out
    s = (y - before) / S
    out["rise_time_s"] = float((crossing_time(s, 0.9) - crossing_time(s, 0.1)) * dt_s)
    outside = np.abs(y - final) > band * abs(S)
    if not outside.any():
        out["settling_time_s"] = 0.0
    elif outside[-1]:
        out["settling_time_s"] = math.inf
    else:
        out["settling_time_s"] = (int(np.flatnonzero(outside)[-1]) + 1) * dt_s
    out["overshoot_pct"] = max(0.0, float(np.max(s)) - 1.0) * 100.0
    signs = np.sign(y[outside] - final)
    out["oscillations"] = int(np.count_nonzero(signs[1:] != signs[:-1]))
    return out


def metrics(result: dict, q: float = 1.0, h: float = 1.0, dt_s: float | None = None) -> dict:
    """:func:`phase_metrics` over the whole run (a set-point step at sample 0)."""
    return phase_metrics(result, 0, None, q=q, h=h, dt_s=dt_s)
