"""The simulated plant: a discrete linear model stepped with the DAC value held (ZOH).

    x(l+1) = A x(l) + B (u(l) + d(l)),   y(l) = C x(l)                       (1.1)

For the continuous plant with dead time the (A, B, C) handed in is the exact
zero-order-hold discretisation, so stepping it *is* exact integration with the
input held between samples. ``d`` is a load disturbance entering at the input.
"""
from __future__ import annotations

import numpy as np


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
        """y(l) = C x(l)."""
        return float(self.C @ self.x)

    def step(self, u: float, disturbance: float = 0.0) -> None:
        """Advance one sample with ``u`` held over it: x <- A x + B (u + d)."""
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
        self.disturbance = sorted(disturbance or [])     # [(sample, d)]: a step load from that sample on
        self.u = 0.0

    def load(self, l: int) -> float:
        d = 0.0
        for start, value in self.disturbance:
            if l >= start:
                d = float(value)
        return d

    def sample(self, l: int) -> int:
        y = self.plant.output()
        if self.noise_std > 0.0:
            y += float(self.rng.normal(0.0, self.noise_std))
        return self.adc.to_counts(y)

    def apply(self, l: int, dac_counts: int) -> None:
        self.u = self.dac.to_value(dac_counts)
        self.plant.step(self.u, self.load(l))
