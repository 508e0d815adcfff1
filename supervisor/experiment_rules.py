"""The experiment's rules, pure: the noise, the drift, the settling criterion and the relay's switching.

:mod:`supervisor.experiment` documents the criteria and runs the experiment with them.
"""
from __future__ import annotations

import math

import numpy as np

SETTLE_FRACTION = 0.2      #: the settling window: this share of the samples since the step
SETTLE_BAND = 0.02         #: drift over the window at most this share of the response
MIN_WINDOW = 10            #: samples in the settling window at least
SETTLE_T63 = 4.0           #: the record since the step is at least this many times its 63 % time
SIGNIFICANT = 10.0         #: a response of this many noise sigmas is identifiable
DETECTABLE = 3.0           #: below this many sigmas there is no response
STEADY_SPREAD = 1.5        #: a steady baseline's std is at most this many noise sigmas (plus one ADC count)

DEFAULT_STEP_FRACTION = 0.2   #: the default step: a fifth of the output limits' span


def noise_sigma(y, resolution: float = 0.0) -> float:
    """The measurement noise in ``y``: std(first differences) / sqrt(2), which a slow trend hardly
    moves (white noise of sigma has differences of sigma sqrt(2)); at least ``resolution / sqrt(12)``."""
    y = np.asarray(y, float)
    floor = resolution / math.sqrt(12.0)
    return floor if len(y) < 3 else max(float(np.std(np.diff(y), ddof=1)) / math.sqrt(2.0), floor)


def drift(y) -> float:
    """The least-squares line's rise across ``y`` (its slope per sample times the samples)."""
    y = np.asarray(y, float)
    return float(np.polyfit(np.arange(len(y)), y, 1)[0]) * len(y)


def settled(y_after, y_base: float, sigma: float) -> bool:
    """The settling criterion of the module text, on the samples since the step."""
    n = len(y_after)
    w = max(MIN_WINDOW, int(SETTLE_FRACTION * n))
    if n < 2 * w:
        return False
    y = np.asarray(y_after, float)
    window = y[-w:]
    dy = float(window.mean()) - y_base
    if abs(dy) < SIGNIFICANT * sigma:
        return False
    reached = np.flatnonzero((y - y_base) / dy >= 0.63)
    if n < SETTLE_T63 * (int(reached[0]) + 1):
        return False
    return abs(drift(window)) <= max(SETTLE_BAND * abs(dy), 3.0 * sigma * math.sqrt(12.0 / w))


class Relay:
    """The relay's output rule: down once y is above ``ref + h``, up once below ``ref - h``; counts switches."""

    def __init__(self, u_prior: float, amplitude: float, hysteresis: float, ref: float):
        self.lo, self.hi, self.ref, self.h = u_prior - amplitude, u_prior + amplitude, ref, hysteresis
        self.u, self.switches = self.hi, 0

    def next_u(self, y: float) -> float:
        if self.u == self.hi and y > self.ref + self.h:
            self.u, self.switches = self.lo, self.switches + 1
        elif self.u == self.lo and y < self.ref - self.h:
            self.u, self.switches = self.hi, self.switches + 1
        return self.u


def default_step(u_prior: float, u_limits: tuple) -> float:
    """The step when none is asked: ``DEFAULT_STEP_FRACTION`` of ``u_max - u_min``, up when ``u_prior`` is
    at or below the middle of the limits, else down (toward the limit with more room), and no farther
    than that limit."""
    lo, hi = u_limits
    du = DEFAULT_STEP_FRACTION * (hi - lo)
    return min(du, hi - u_prior) if u_prior <= (lo + hi) / 2.0 else -min(du, u_prior - lo)
