"""The experiment's rules, pure: the noise, the drift, the rest and settling criteria, the relay's switching
and the size of its oscillation.

:mod:`supervisor.experiment` documents the criteria and runs the experiment with them.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

SETTLE_FRACTION = 0.2      #: the settling window: this share of the samples since the step
SETTLE_BAND = 0.02         #: drift over the window at most this share of the response
MIN_WINDOW = 10            #: samples in the settling window at least
SETTLE_T63 = 4.0           #: the record since the step is at least this many times its 63 % time
SIGNIFICANT = 10.0         #: a response of this many noise sigmas is identifiable
DETECTABLE = 3.0           #: below this many sigmas there is no response
STEADY_SPREAD = 1.5        #: a steady baseline's std is at most this many noise sigmas (plus one ADC count)
REST_SE = 3.0              #: at rest: the window's drift and its mean's shift within this many standard errors
REST_SHARE = 3             #: the rest window: at least the baseline samples, and 1/REST_SHARE of those since the hold
SIGN_BAND = 5.0            #: the relay reads the plant's sign when y first leaves the baseline by this many sigmas

DEFAULT_STEP_MIDDLE = 0.01    #: a prior output this share of the span above the limits' middle still steps up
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


class Rest(NamedTuple):
    """The rest criterion's verdict on the samples since the hold, and its numbers (for the error message)."""
    ok: bool
    window: int
    sigma: float
    drift: float
    shift: float
    bound: float


def at_rest(y_held, n: int, resolution: float = 0.0) -> Rest:
    """The rest criterion of :mod:`supervisor.experiment` on the samples ``y_held`` since the output was held.

    The window W is the last ``max(n, len // REST_SHARE)`` samples (it grows with the time since the hold,
    so the longer y has been watched, the finer the check), the previous window the W before them. At rest:
    the window's least-squares drift within ``REST_SE`` standard errors of a drift estimate on noise
    (sigma sqrt(12 / W)), its mean within ``REST_SE`` standard errors of the previous window's
    (sigma sqrt(2 / W)), each at least one ADC count, and its std within ``STEADY_SPREAD`` sigmas plus
    one count; sigma is :func:`noise_sigma` of the window.
    """
    y = np.asarray(y_held, float)
    w = max(n, len(y) // REST_SHARE)
    if len(y) < 2 * w:
        return Rest(False, w, math.nan, math.nan, math.nan, math.nan)
    cur, prev = y[-w:], y[-2 * w:-w]
    sigma = noise_sigma(cur, resolution)
    d, shift = drift(cur), float(cur.mean() - prev.mean())
    bound = max(REST_SE * sigma * math.sqrt(12.0 / w), resolution)
    ok = (abs(d) <= bound and abs(shift) <= max(REST_SE * sigma * math.sqrt(2.0 / w), resolution)
          and float(np.std(cur)) <= STEADY_SPREAD * sigma + resolution)
    return Rest(ok, w, sigma, d, shift, bound)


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
    """The relay's output rule, for a plant gain of either sign; counts its switches and where they were.

    It starts high (``u_prior + amplitude``). While the sign is unknown it waits for y to leave the band
    ``ref +- band`` (``band``: at least the hysteresis): y leaving upward says K > 0, downward K < 0.
    Then, with e = sign (y - ref): low once e > ``hysteresis``, high once e < -``hysteresis`` (so the
    first switch is at that departure).
    """

    def __init__(self, u_prior: float, amplitude: float, hysteresis: float, ref: float, band: float = 0.0):
        self.lo, self.hi, self.ref, self.h = u_prior - amplitude, u_prior + amplitude, ref, hysteresis
        self.band = max(band, hysteresis)
        self.u, self.switches, self.sign, self.k, self.at = self.hi, 0, 0, 0, []

    def next_u(self, y: float) -> float:
        e, self.k = y - self.ref, self.k + 1
        if self.sign == 0:
            if abs(e) <= self.band:
                return self.u
            self.sign = 1 if e > 0 else -1
        e *= self.sign
        if (self.u == self.hi and e > self.h) or (self.u == self.lo and e < -self.h):
            self.u, self.switches = (self.lo if self.u == self.hi else self.hi), self.switches + 1
            self.at.append(self.k - 1)          # the index of the sample that made it switch
        return self.u


def oscillation(y, switched_at) -> float:
    """The relay's oscillation: the peak-to-peak (twice the amplitude) of the least-squares sinusoid, at the
    relay's mean period (twice the mean half-cycle between ``switched_at``, at least 2 of them), fitted
    with an offset to ``y`` from the first switch on; 0 with fewer than two switches."""
    if len(switched_at) < 2:
        return 0.0
    y = np.asarray(y, float)[switched_at[0]:]
    period = 2.0 * (switched_at[-1] - switched_at[0]) / (len(switched_at) - 1)
    k = 2.0 * math.pi * np.arange(len(y)) / period
    X = np.column_stack([np.ones_like(k), np.cos(k), np.sin(k)])
    coef = np.linalg.lstsq(X, y, rcond=None)[0]
    return 2.0 * float(math.hypot(coef[1], coef[2]))


def default_step(u_prior: float, u_limits: tuple, tol: float = 0.0, action: float | None = None,
                 y_room: tuple | None = None) -> float:
    """The step when none is asked: ``DEFAULT_STEP_FRACTION`` of ``u_max - u_min``, no farther than the limit
    it goes toward.

    With the plant's ``action`` (the sign of its gain, as the unit's running set models it) and ``y_room``
    (how far y may go down and up from where it rests, to the ADC's ends or the y limits), toward the side
    where y has the more room: u up when action and that side agree in sign, else down; unless u has less
    than half the step's room that way, then the other way. Otherwise (no action known) up when ``u_prior``
    is at or below the middle of the limits (within ``tol``, one DAC count, and at least
    ``DEFAULT_STEP_MIDDLE`` of the span: quantised limits put the middle off the DAC's grid, e.g. -0.0005
    for -2..2 - 1 count, and a prior output held at the auto output's mean lies a few counts either side
    of where it rests), else down (toward the limit with more room)."""
    lo, hi = u_limits
    du = DEFAULT_STEP_FRACTION * (hi - lo)
    if action and y_room is not None:
        up = (1.0 if y_room[1] >= y_room[0] else -1.0) * (1.0 if action > 0 else -1.0) > 0
        if (hi - u_prior if up else u_prior - lo) < 0.5 * du:
            up = not up
    else:
        tol = max(tol, DEFAULT_STEP_MIDDLE * (hi - lo))
        up = u_prior <= (lo + hi) / 2.0 + tol
    return min(du, hi - u_prior) if up else -min(du, u_prior - lo)
