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
