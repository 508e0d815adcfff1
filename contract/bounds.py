"""Worst-case magnitudes of every intermediate of the chip's loop, so that a C port never wraps.

:mod:`local_unit.loop` keeps its state in int32 and sums products in int64 accumulators.
Python integers never wrap, and the loop saturates some results (``sat32``, ``sat64``)
after the fact; a C port computes the same expressions in ``int64_t``, where a value
beyond 2^63 - 1 is undefined behaviour. :func:`loop_terms` bounds every intermediate of
the step, operation by operation in the order ``loop.py`` performs them, for **any** int32
state and **any** converter count in range; :func:`contract.gainset.parse` refuses a set
for which one of them can leave int64 (``Reason.OVERFLOW``, the message names the term).
So for every gain set a unit accepts, each line below holds, and C needs no saturation
beyond the ``sat32`` and ``clamp`` the loop already writes.

Assumptions (what the loop itself guarantees; W = 2^31 bounds every int32 in magnitude)

* xhat_i, x0_i, y0_q: any int32 (each write is ``sat32``): ``|.| <= W``.
* adc: a count 0 .. 2^adc_bits - 1 (the unit refuses a larger one as a sensor fault), so
  ``|adc - adc_zero| <= Y = max(adc_zero, 2^adc_bits - 1 - adc_zero)``.
* u(l-1): ``u_q`` is clamped to the output limits, inside the DAC range, so
  ``|dac_prev| <= U = max(dac_zero, 2^dac_bits - 1 - dac_zero)`` and ``|u_q| <= U 2^sU``.
* A sum of products is bounded by the sum of the products' bounds, which also bounds
  every partial sum, in any order of accumulation.
* ``rshift_round(v, s)`` with s > 0 computes ``v + 2^(s-1)`` first (the term to check) and
  its result is at most ``|v| / 2^s + 1``; with s < 0 it is the left shift ``v 2^-s``.

The terms, in the loop's order (i a state row 0..n-1; the names are :func:`loop_terms`'; W = 2^31)

predict, x0 = A xhat + B u(l-1) of (3.4), summed in Q(sA + sX):

    A[i]*xhat                      sum_j |A_ij| W
    B[i]*u                         |B_i| U
    B[i]*u << (sA+sX-sB)           |B_i| U 2^(sA+sX-sB)       (B[i]*u >> (sB-sA-sX): + 2^(sB-sA-sX-1))
    A[i]*xhat + B[i]*u             the two above added
    (A[i]*xhat + B[i]*u) >> sA     that + 2^(sA-1)            (then sat32: x0_i)

step, the innovation of (3.4), the increment (2.12) and the velocity form (2.13):

    (adc - adc_zero) << sX         Y 2^sX                     (then sat32: y in Q sX)
    C*x0                           sum_j |C_j| W
    C*x0 >> sC                     that + 2^(sC-1)
    y - C*x0                       W + C*x0 / 2^sC + 1        (then sat32: innov)
    y0 - y                         2 W                        (then sat32)
    F[i]*innov                     |F_i| W
    F[i]*innov >> sF               that + 2^(sF-1)
    x0[i] + F[i]*innov             W + |F_i| W / 2^sF + 1     (then sat32: xhat_i(l))
    xhat[i](l) - xhat[i](l-1)      2 W                        (then sat32)
    -K[i]                          |K_i|, an int32 negation: at most 2^31 - 1 (K_i = -2^31 is refused)
    du                             sum_i |K_i| W              (K1 (y0 - y) - sum_i K(i+1) dx_i)
    du >> (sK+sX-sU)               du + 2^(sK+sX-sU-1)        (du << (sU-sK-sX) if negative)
    u_q + du                       U 2^sU + du / 2^(sK+sX-sU) + 1   (then clamp)

``coast`` is predict; ``resume`` repeats predict, the innovation and the correction; the rest:

    (dac - dac_zero) << sU         (2^16 - 1) 2^sU            (hold, of any 16-bit count)
    switch: xhat << sX             W 2^sX                     (from a running set in Q0, the worst)
    switch: y0 + (adc_zero << sX)  (W + adc_zero) 2^sX        (its io equals this set's, else refused)
    switch: u_abs << sU            2^dac_bits 2^sU

A switch to a set of another model (``loop.same_model`` false) also forms C*xhat of the running set,
the bound of that set's own C*x0 (xhat is int32 as x0 is; checked when that set was accepted), rounded
down by its sC and saturated to int32 in the new sX, then runs resume's passes on it.
"""
from __future__ import annotations

from typing import NamedTuple

INT32_MAX = (1 << 31) - 1
INT64_MAX = (1 << 63) - 1
W = 1 << 31                   # the magnitude bound of any int32


class Term(NamedTuple):
    """One intermediate of the loop: its name as the loop writes it, its worst |value|, its type's limit."""
    name: str
    bound: int
    limit: int = INT64_MAX

    @property
    def fits(self) -> bool:
        return self.bound <= self.limit


def _rounded(name: str, v: int, s: int, right: str, left: str, out: list) -> int:
    """Append the term of ``rshift_round(v, s)`` (shift labels ``right``/``left``); return its result's bound."""
    if s > 0:
        out.append(Term(f"{name} >> {right}", v + (1 << (s - 1))))
        return (v >> s) + 1
    if s < 0:
        out.append(Term(f"{name} << {left}", v << -s))
    return v << -s


def loop_terms(*, n, A, sA, B, sB, C, sC, F, sF, K, sK, sX, sU, adc_bits, adc_zero, dac_bits, dac_zero) -> list:
    """Every intermediate of ``loop.predict``, ``step``, ``resume``, ``hold`` and ``switch`` with its bound.

    Parameters are the integer content of a gain set (:class:`contract.gainset.GainSet`
    field names; A row-major n x n, K n + 1). Returns :class:`Term` s in the loop's order;
    the derivation is the module docstring.
    """
    Y = max(adc_zero, (1 << adc_bits) - 1 - adc_zero)
    U = max(dac_zero, (1 << dac_bits) - 1 - dac_zero)
    out = []
    for i in range(n):                                            # predict
        a = sum(abs(q) for q in A[i * n:(i + 1) * n]) * W
        bu = abs(B[i]) * U
        out += [Term(f"A[{i}]*xhat", a), Term(f"B[{i}]*u", bu)]
        b = _rounded(f"B[{i}]*u", bu, sB - sA - sX, "(sB-sA-sX)", "(sA+sX-sB)", out)
        out.append(Term(f"A[{i}]*xhat + B[{i}]*u", a + b))
        _rounded(f"(A[{i}]*xhat + B[{i}]*u)", a + b, sA, "sA", "", out)
    out.append(Term("(adc - adc_zero) << sX", Y << sX))           # step
    c = sum(abs(q) for q in C) * W
    out.append(Term("C*x0", c))
    out.append(Term("y - C*x0", W + _rounded("C*x0", c, sC, "sC", "", out)))
    out.append(Term("y0 - y", 2 * W))
    for i in range(n):
        f = abs(F[i]) * W
        out.append(Term(f"F[{i}]*innov", f))
        out.append(Term(f"x0[{i}] + F[{i}]*innov", W + _rounded(f"F[{i}]*innov", f, sF, "sF", "", out)))
        out.append(Term(f"xhat[{i}](l) - xhat[{i}](l-1)", 2 * W))
    out += [Term(f"-K[{i}]", abs(k), INT32_MAX) for i, k in enumerate(K) if i > 0]
    du = sum(abs(k) for k in K) * W
    out.append(Term("du", du))
    out.append(Term("u_q + du", U * (1 << sU) + _rounded("du", du, sK + sX - sU, "(sK+sX-sU)", "(sU-sK-sX)", out)))
    out.append(Term("(dac - dac_zero) << sU", ((1 << 16) - 1) << sU))              # hold
    out += [Term("switch: xhat << sX", W << sX), Term("switch: y0 + (adc_zero << sX)", (W + adc_zero) << sX),
            Term("switch: u_abs << sU", (1 << dac_bits) << sU)]
    return out


def first_overflow(**gain_set) -> Term | None:
    """The first term of :func:`loop_terms` (same keywords) that can leave its type, or None."""
    for term in loop_terms(**gain_set):
        if not term.fits:
            return term
    return None
