"""Why a verified design behaves badly: saturation, overshoot, amplified rounding.

:func:`supervisor.pipeline.verify` compares the integer loop with the float loop
(2.14)/(3.4). When they part, the cause is rarely the integer arithmetic itself:

* the float run sits at the output limits (the linear design (2.12) no longer
  describes the loop, and a one-count difference decides when it leaves them);
* the loop amplifies one count of rounding: a single ADC count of measurement
  error moves u by several DAC counts (:func:`rounding_gain`);
* the design overshoots hugely (poles near the disk's rim, figure 1).

:func:`response_warnings` says the same for a design that passes verification,
so that it is not accepted without a word.
"""
from __future__ import annotations

import math

import numpy as np

from plant_sim.plant import LinearPlant

from .models import Model
from .simulate import FloatController, metrics

__all__ = ["saturated_samples", "rounding_gain", "response_warnings", "divergence_causes",
           "SATURATION_WARN", "OVERSHOOT_WARN_PCT"]

#: Warn when the float run sits at an output limit for more than this share of the samples.
SATURATION_WARN = 0.5
#: Warn when a unit step overshoots by more than this many per cent.
OVERSHOOT_WARN_PCT = 100.0


def saturated_samples(u, u_min: float, u_max: float, lsb: float) -> int:
    """Samples of ``u`` within half a DAC count (``lsb``) of ``u_min`` or ``u_max``."""
    u = np.asarray(u, dtype=float)
    return int(np.count_nonzero((u <= u_min + 0.5 * lsb) | (u >= u_max - 0.5 * lsb)))


def rounding_gain(model: Model, plant: Model, K, f, y_lsb: float, u_lsb: float, steps: int) -> float:
    """Largest |u| in DAC counts caused by one count of rounding at sample 0.

    The closed loop of :class:`~supervisor.simulate.FloatController` on ``plant``, from
    rest, without limits or converters, kicked once either by one ADC count of
    measurement error (y_meas(0) = y(0) + y_lsb) or by one DAC count of output rounding
    (the plant and the observer get u(0) + u_lsb). Linear, so this is how far one count
    that the float and the integer loop round differently drives the two runs apart.
    """
    return max(_kick_peak(model, plant, K, f, y_lsb, 0.0, steps),
               _kick_peak(model, plant, K, f, 0.0, u_lsb, steps)) / u_lsb


def _kick_peak(model: Model, plant: Model, K, f, y_kick: float, u_kick: float, steps: int) -> float:
    ctrl = FloatController(K, model.A, model.B, model.C, f)
    ctrl.reset(0.0, np.zeros(model.n))
    sim = LinearPlant(plant.A, plant.B, plant.C)
    u_applied, peak = 0.0, 0.0
    with np.errstate(all="ignore"):
        for l in range(steps):
            u = ctrl.step(sim.output() + (y_kick if l == 0 else 0.0), 0.0, u_applied)
            peak = max(peak, abs(u))
            u_applied = u + (u_kick if l == 0 else 0.0)
            sim.step(u_applied)
    return peak if math.isfinite(peak) else math.inf


def _facts(run: dict, u_min: float, u_max: float, u_lsb: float) -> tuple[int, int, float]:
    m = metrics(run)
    over = m["overshoot_pct"]
    return saturated_samples(run["u"], u_min, u_max, u_lsb), len(run["u"]), over if math.isfinite(over) else 0.0


def response_warnings(run: dict, u_min: float, u_max: float, u_lsb: float) -> list[str]:
    """Warnings for an accepted design: the float step run saturates most samples, or overshoots hugely.

    Parameters
    ----------
    run : dict
        A :func:`~supervisor.simulate.simulate` run of a set-point step (keys ``u``, ``y``, ``y0``).
    u_min, u_max : float
        The output limits; ``u_lsb`` the DAC's units per count.
    """
    sat, total, over = _facts(run, u_min, u_max, u_lsb)
    notes = []
    if sat > SATURATION_WARN * total:
        notes.append(f"warning: the design saturates the DAC for {sat} of {total} samples of a set-point step "
                     f"(the linear design (2.12) does not describe the loop there)")
    if over > OVERSHOOT_WARN_PCT:
        notes.append(f"warning: the design overshoots a set-point step by {over:.0f} %")
    return notes


def divergence_causes(run: dict, gain: float, u_min: float, u_max: float, u_lsb: float,
                      allowed: int) -> str:
    """Why the integer loop departs from the float loop ``run``, as a phrase for the refusal.

    ``gain`` is :func:`rounding_gain` and ``allowed`` the tolerated DAC-count difference.
    """
    sat, total, over = _facts(run, u_min, u_max, u_lsb)
    causes = []
    if sat:
        causes.append(f"the design saturates the DAC for {sat} of {total} samples")
    if gain > allowed:
        causes.append(f"one count of rounding is amplified to {gain:.3g} DAC counts by the loop")
    if over > OVERSHOOT_WARN_PCT:
        causes.append(f"overshoot {over:.0f} %")
    if not causes:
        return "no saturation, overshoot or rounding amplification explains it (an integer arithmetic fault?)"
    return "; ".join(causes)
