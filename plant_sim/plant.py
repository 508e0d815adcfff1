"""The simulated plant: a discrete linear model stepped with the DAC value held (ZOH).

    x(l+1) = A x(l) + B (u(l) + d(l)),   y(l) = C x(l)                       (1.1)

For the continuous plant with dead time the (A, B, C) handed in is the exact
zero-order-hold discretisation, so stepping it *is* exact integration with the
input held between samples. ``d`` is a load disturbance entering at the input.

Set-points and disturbances are step schedules (:func:`step_schedule`, :func:`schedule_at`),
the one form the float simulation, the integer simulation and the I/O node all read.
"""
from __future__ import annotations

import math
import numbers

import numpy as np


def step_schedule(spec, key: str = "schedule") -> tuple:
    """A piecewise-constant schedule as sorted ``((sample, value), ...)`` steps.

    Parameters
    ----------
    spec : None, number or iterable of (sample, value)
        None: no step (the value is 0 throughout); a number: one step at sample 0;
        otherwise each value holds from its sample on, 0 before the first.
    key : str
        What the schedule is, for the error message.

    Raises
    ------
    ValueError
        ``spec`` is none of these, or a sample is negative or a value not finite.
    """
    if spec is None:
        return ()
    if isinstance(spec, numbers.Real) and not isinstance(spec, bool):
        spec = [(0, spec)]
    try:
        steps = sorted((int(s), float(v)) for s, v in spec)
    except (TypeError, ValueError):
        raise ValueError(f"{key}: expected a number or [(sample, value), ...], found {spec!r}") from None
    for s, v in steps:
        if s < 0 or not math.isfinite(v):
            raise ValueError(f"{key}: expected samples >= 0 and finite values, found ({s}, {v})")
    return tuple(steps)


def schedule_at(steps: tuple, l: int) -> float:
    """The value of a :func:`step_schedule` at sample ``l``: its last step at or before ``l``, else 0."""
    value = 0.0
    for start, v in steps:
        if start > l:
            break
        value = v
    return value


class LinearPlant:
    """A SISO discrete plant with state ``x`` (float64)."""

    def __init__(self, A, B, C, x0=None):
        self.A = np.array(A, dtype=float)
        self.B = np.array(B, dtype=float).reshape(-1)
        self.C = np.array(C, dtype=float).reshape(-1)
        n = self.A.shape[0]
        if self.A.shape != (n, n) or self.B.shape != (n,) or self.C.shape != (n,):
            raise ValueError(f"plant: expected A (n,n), B (n,), C (n,), found {self.A.shape}, {self.B.shape}, {self.C.shape}")
        self.reset(x0)

    def reset(self, x0=None) -> None:
        """Put the plant at state ``x0`` (default: at rest, zero)."""
        n = self.A.shape[0]
        self.x = np.zeros(n) if x0 is None else np.array(x0, dtype=float).reshape(n)

    def output(self) -> float:
        """y(l) = C x(l) (``inf`` or ``nan`` once a diverging plant has left the float range)."""
        with np.errstate(all="ignore"):
            return float(self.C @ self.x)

    def step(self, u: float, disturbance: float = 0.0) -> None:
        """Advance one sample with ``u`` held over it: x <- A x + B (u + d)."""
        with np.errstate(all="ignore"):     # a diverging state is reported by output(), not as a warning
            self.x = self.A @ self.x + self.B * (float(u) + float(disturbance))


class PlantIO:
    """A plant behind its ADC/DAC, as the I/O node runs it and the supervisor simulates it.

    Per sample l: ``sample(l)`` returns the ADC count of y(l) (+ seeded Gaussian noise);
    ``apply(l, dac)`` holds the DAC value over the sample and advances the plant.
    The bus node and the supervisor's integer simulation both call exactly these, so
    their numbers agree bit for bit.
    """

    def __init__(self, plant: LinearPlant, adc, dac, noise_std: float = 0.0, seed: int = 0,
                 disturbance=None):
        self.plant, self.adc, self.dac = plant, adc, dac
        self.noise_std = float(noise_std)
        self.rng = np.random.default_rng(seed)
        self.disturbance = step_schedule(disturbance, "disturbance")   # a step load from each sample on
        self.u = 0.0

    def load(self, l: int) -> float:
        """The load disturbance d(l)."""
        return schedule_at(self.disturbance, l)

    def sample(self, l: int) -> int:
        y = self.plant.output()
        if not math.isfinite(y):
            raise OverflowError(f"plant output: expected a finite value, found {y!r} (the plant diverged)")
        if self.noise_std > 0.0:
            y += float(self.rng.normal(0.0, self.noise_std))
        return self.adc.to_counts(y)

    def apply(self, l: int, dac_counts: int) -> None:
        self.u = self.dac.to_value(dac_counts)
        self.plant.step(self.u, self.load(l))
