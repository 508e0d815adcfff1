"""``supervisor tune``'s closed-loop check (issue 11, part 4): a set-point step with the new gain set, its
metrics measured on y, against the predicted ones.

:func:`closed_loop` lets the new loop settle at the set-point, steps it by :func:`cl_step_of`, records
the samples (:func:`plan`: three times the settling time, at least 30 samples), puts the set-point
back and returns the metrics of :func:`supervisor.simulate.phase_metrics` (the keys of
``supervisor design``'s). Measurement noise would decide them otherwise (a 2 % band of a step of 20 %
of the span is 0.8 sigma of a noise of 0.5 % of the span, and the raw maximum overshoots by 3 sigma),
so they are measured on y smoothed by a centred moving average of :func:`smoothing_samples` samples:
as many as bring the noise's standard error to a third of 1 % of the step, no more than half the
predicted rise time spans (``noise_limited`` when that is too few). ``raw`` holds the metrics of y
as recorded. Method and figures: ``docs/tuning.md``.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import uniform_filter1d

from fieldbus.cliargs import finite_or_null

from .errors import SupervisorError
from .simulate import phase_metrics

__all__ = ["ClosedLoopError", "cl_step_of", "plan", "smoothing_samples", "smooth", "metrics", "closed_loop",
           "SMOOTH_SHARE"]

SMOOTH_SHARE = 0.01 / 3.0      #: the smoothed noise's standard error at most this share of the step


class ClosedLoopError(SupervisorError, RuntimeError):
    """The closed-loop check could not run (no sample, the set-point step refused)."""

    def __init__(self, message: str, reason: str = "closed-loop"):
        super().__init__(message)
        self.reason = reason


def cl_step_of(spec, trace) -> float:
    """The closed-loop check's set-point step (and the prediction's): ``cl_step``, else the experiment's
    response (before any step back; a relay's: its oscillation's peak-to-peak)."""
    return spec.cl_step if spec.cl_step is not None else abs(trace.dy)


def plan(spec, state, trace, predicted, dt, adc) -> tuple:
    """(set-point before, set-point of the step, samples to record) of the closed-loop check."""
    y0, step = float(state.get("y0") or 0.0), cl_step_of(spec, trace)
    lo, hi = spec.y_limits or (adc.lo, adc.hi)
    target = y0 + step if lo <= y0 + step <= hi else y0 - step
    settle = predicted.get("settling_time_s")
    horizon = spec.cl_time_s or 3.0 * max(spec.settling_s or 0.0, settle if settle and math.isfinite(settle) else 0.0)
    return y0, target, max(30, int(math.ceil((horizon or 30 * dt) / dt)))


def smoothing_samples(sigma: float, step: float, rise_s: float | None, dt: float) -> tuple[int, bool]:
    """(w, noise_limited): the odd width w of the centred moving average whose standard error sigma / sqrt(w)
    is at most ``SMOOTH_SHARE`` |step|, w <= max(1, half the predicted rise time in samples); noise_limited
    when that cap is below the width asked. No noise (sigma 0): w = 1."""
    if not (sigma > 0 and step):
        return 1, False
    need = math.ceil((sigma / (SMOOTH_SHARE * abs(step))) ** 2)
    cap = max(1, int(0.5 * rise_s / dt)) if rise_s is not None and math.isfinite(rise_s) else 1
    w = min(need, cap)
    w -= (w % 2 == 0)                           # odd: centred
    return max(1, w), need > cap


def smooth(y, w: int) -> np.ndarray:
    """The centred moving average of ``w`` samples (the ends held at their first and last samples)."""
    y = np.asarray(y, float)
    return y.copy() if w <= 1 else uniform_filter1d(y, w, mode="nearest")


def _plain(m: dict) -> dict:
    """Plain Python numbers, non-finite ones as None (:func:`fieldbus.cliargs.finite_or_null`)."""
    return finite_or_null({k: int(v) if isinstance(v, (int, np.integer)) else float(v) for k, v in m.items()})


def metrics(ys, us, y0: float, target: float, dt: float, q: float, h: float, sigma: float,
            rise_s: float | None) -> dict:
    """The metrics of the recorded step (sample 0 before it) on y smoothed (:func:`smoothing_samples`),
    with ``smoothing_samples``, ``noise_limited`` and the metrics of the raw y (``raw``)."""
    ys, us = np.asarray(ys, float), np.asarray(us, float)
    w, limited = smoothing_samples(sigma, target - y0, rise_s, dt)
    res = {"y0": np.array([y0] + [target] * (len(ys) - 1)), "du": np.diff(us, prepend=us[0]),
           "t_s": np.arange(len(ys)) * dt}
    raw = _plain(phase_metrics({**res, "y": ys}, 1, None, q=q, h=h, dt_s=dt))
    smoothed = raw if w == 1 else _plain(phase_metrics({**res, "y": smooth(ys, w)}, 1, None, q=q, h=h, dt_s=dt))
    return smoothed | {"step": [y0, target], "samples": len(ys) - 1, "smoothing_samples": w,
                       "noise_limited": limited, "raw": raw}


def closed_loop(link, source, spec, state, trace, predicted, dt, adc) -> dict:
    """The closed-loop set-point step with the new set: its :func:`metrics`, then the set-point back."""
    y0, target, n = plan(spec, state, trace, predicted, dt, adc)
    for _ in range(n):                         # let the new loop settle at y0 first
        if source.next(spec.timeout_s) is None:
            raise ClosedLoopError(f"tune: node {state.get('node')}: no sample for {spec.timeout_s:g} s after the push")
    ack = link.setpoint(target)
    if not ack.get("ok"):
        raise ClosedLoopError(f"tune: the closed-loop step was refused: {ack.get('reason')} ({ack.get('message')})")
    at = ack["sample"]
    rows = []
    while len(rows) < n + 1:
        smp = source.next(spec.timeout_s)
        if smp is None:
            link.setpoint(y0)
            raise ClosedLoopError(f"tune: no sample for {spec.timeout_s:g} s during the closed-loop step")
        if smp.sample >= at - 1 and smp.y is not None:
            rows.append(smp)
    link.setpoint(y0)
    return metrics([s.y for s in rows], [s.u for s in rows], y0, target, dt, spec.q, spec.h, trace.noise,
                   predicted.get("rise_time_s"))
