"""The float law the unit's integer loop must follow: an oracle written from the paper, not the chip's code.

Per sample l, in ADC counts (y, x) and DAC counts (u) from the converters' zero counts, with
the gain set's integers read as the reals they stand for (``q / 2**shift``):

    x0(l)   = A xhat(l-1) + B u(l-1)                   (3.4), u(l-1) the count the DAC applied
    xhat(l) = x0(l) + F (y(l) - C x0(l))               (3.4)
    du(l)   = K1 (y0 - y(l)) - sum_i K(i+1) (xhat_i(l) - xhat_i(l-1))     (2.12)
    u(l)    = sat(u(l-1) + du(l))                      (2.13), the DAC applies round(u(l))

A sample without a valid measurement holds u and runs the model open loop (the estimate
coasts on the output that was applied); after ``fault_limit`` of them u is the safe output;
the next good sample resumes (2.13) from whatever u is then (bumpless). A restarted unit
takes over from the DAC count the I/O node says it applies (:meth:`FloatLoop.resume`): u(l-1)
is that count and the estimate the one at which (3.4) stands still for it and the first
measurement, so its first step moves u only by what (2.12) asks of that measurement.
"""
from __future__ import annotations

import math


def round_half_up(v: float) -> int:
    """The count a DAC register gets from ``v`` (halves up, as the chip's shift rounds)."""
    return math.floor(v + 0.5)


class FloatLoop:
    """The velocity law in floats for one gain set (:class:`contract.gainset.GainSet`).

    Parameters
    ----------
    gs : GainSet
    y0 : float
        Set-point in engineering units.
    dac : int or None
        The absolute DAC count the output starts from (default: the zero count).
    """

    def __init__(self, gs, y0: float = 0.0, dac: int | None = None):
        n = gs.n
        self.n = n
        self.A = [[gs.A[i * n + j] / 2 ** gs.sA for j in range(n)] for i in range(n)]
        self.B = [v / 2 ** gs.sB for v in gs.B]
        self.C = [v / 2 ** gs.sC for v in gs.C]
        self.F = [v / 2 ** gs.sF for v in gs.F]
        self.K = [v / 2 ** gs.sK for v in gs.K]
        self.adc_zero, self.dac_zero = gs.adc_zero, gs.dac_zero
        self.lo, self.hi = gs.u_min - gs.dac_zero, gs.u_max - gs.dac_zero
        self.safe_u = min(max(gs.u_safe - gs.dac_zero, self.lo), self.hi)
        self.y0 = y0 / gs.y_lsb
        self.xhat = [0.0] * n
        self.u = self._clamp(0.0 if dac is None else float(dac - gs.dac_zero))
        self.applied = round_half_up(self.u)

    def _clamp(self, v: float) -> float:
        return min(max(v, self.lo), self.hi)

    def set_setpoint(self, y0: float, y_lsb: float) -> None:
        self.y0 = y0 / y_lsb

    @property
    def dac(self) -> int:
        """The absolute DAC count of the current output."""
        return self.applied + self.dac_zero

    def _predict(self) -> list:
        return [sum(a * x for a, x in zip(row, self.xhat)) + b * self.applied for row, b in zip(self.A, self.B)]

    def step(self, adc: int) -> int:
        """A good sample with ADC count ``adc``: the DAC count of u(l)."""
        y = adc - self.adc_zero
        x0 = self._predict()
        innov = y - sum(c * x for c, x in zip(self.C, x0))
        new = [x + f * innov for x, f in zip(x0, self.F)]
        du = self.K[0] * (self.y0 - y) - sum(k * (xn - xo) for k, xn, xo in zip(self.K[1:], new, self.xhat))
        self.xhat = new
        self.u = self._clamp(self.u + du)
        self.applied = round_half_up(self.u)
        return self.dac

    def resume(self, adc: int, dac: int) -> None:
        """Take over a running plant: u(l-1) = ``dac`` (absolute counts), xhat the fixed point of (3.4).

        With u and y held, xhat = x0 + F (y - C x0), x0 = A xhat + B u, so
        (I - (I - F C) A) xhat = (I - F C) B u + F y: solved directly, not iterated.
        """
        self.u = self._clamp(float(dac - self.dac_zero))
        self.applied = round_half_up(self.u)
        n, y = self.n, adc - self.adc_zero
        g = [[(i == j) - self.F[i] * self.C[j] for j in range(n)] for i in range(n)]       # I - F C
        ga = [[sum(g[i][k] * self.A[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
        m = [[(i == j) - ga[i][j] for j in range(n)] for i in range(n)]
        rhs = [sum(g[i][k] * self.B[k] for k in range(n)) * self.applied + self.F[i] * y for i in range(n)]
        self.xhat = _solve(m, rhs)

    def fault(self, safe: bool) -> int:
        """A sample with no valid measurement: coast on the applied output, then hold it (or go safe)."""
        self.xhat = self._predict()
        if safe:
            self.u = self.safe_u
            self.applied = round_half_up(self.u)
        return self.dac


def _solve(m: list, rhs: list) -> list:
    """x with m x = rhs (Gaussian elimination with partial pivoting; n <= 8)."""
    n = len(rhs)
    a = [row[:] + [rhs[i]] for i, row in enumerate(m)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(a[r][c]))
        if a[p][c] == 0.0:
            raise ValueError("resume: expected an observer with no pole at 1, found a singular fixed point")
        a[c], a[p] = a[p], a[c]
        for r in range(c + 1, n):
            f = a[r][c] / a[c][c]
            for k in range(c, n + 1):
                a[r][k] -= f * a[c][k]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        x[r] = (a[r][n] - sum(a[r][k] * x[k] for k in range(r + 1, n))) / a[r][r]
    return x
