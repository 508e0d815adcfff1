"""Quantise a float design into the integer gain set the local unit runs.

The chip works in converter counts: y and the state in ADC counts, u in DAC counts.
With ``y_lsb``, ``u_lsb`` the converters' units per count, the model and gains become

    A_c = A,  B_c = B u_lsb / y_lsb,  C_c = C,  F_c = f,  K_c = K y_lsb / u_lsb

and each vector or matrix is stored as int32 ``q = round(v 2**s)`` with the largest
shift ``s`` that keeps every row's sum of |q| below 2**31 (so an int64 accumulator of
int32 operands cannot overflow) and |q| inside int32.
"""
from __future__ import annotations

import math
from datetime import datetime, timezone

import numpy as np

from contract import gainset
from contract.scaling import Converter, round_half_away

from .errors import QuantisationError

SHIFT_CAP = 28
#: Largest relative error (to the largest magnitude of its set) a stored coefficient set may have
#: (:func:`precision_problems`, enforced by ``supervisor.pipeline.verify``).
PRECISION = 0.01


def choose_shift(rows, cap: int | None = None) -> int:
    """The largest shift s <= cap (default SHIFT_CAP) with every row's sum |v| 2**s < 2**31 (rows: 2-D)."""
    cap = SHIFT_CAP if cap is None else cap
    worst = float(np.max(np.sum(np.abs(np.atleast_2d(rows)), axis=1)))
    if not math.isfinite(worst):
        raise QuantisationError(f"quantise: expected finite coefficients, found {worst}")
    if worst == 0.0:
        return cap
    s = math.floor(math.log2(((1 << 31) - 1) / worst))
    if s < 0:
        raise QuantisationError(f"quantise: coefficient row sum {worst:.4g} cannot be held in int32")
    return min(s, cap)


def to_q(v, shift: int):
    """round_half_away(v * 2**shift), elementwise, as nested Python ints."""
    arr = np.asarray(v, dtype=float)
    if arr.ndim == 2:
        return [[round_half_away(x * (1 << shift)) for x in row] for row in arr]
    return [round_half_away(x * (1 << shift)) for x in arr.reshape(-1)]


def state_bound_counts(A, B_c, dac: Converter, adc: Converter) -> float:
    """A bound on |x| in ADC counts: twice the steady state for a full-scale DAC step, or the ADC span."""
    n = A.shape[0]
    span = float(max(dac.max_count - dac.zero, dac.zero))
    try:
        x_ss = np.linalg.solve(np.eye(n) - A, B_c) * span
        bound = 2.0 * float(np.max(np.abs(x_ss)))
    except np.linalg.LinAlgError:
        bound = 0.0
    return max(bound, float(adc.max_count + 1))


def dequantised(gs: gainset.GainSet) -> dict:
    """Every coefficient set the integer set really holds, in engineering units: A, B, C, F, K."""
    n = gs.n
    scale = gs.y_lsb / gs.u_lsb
    return {"A": np.array(gs.A, float).reshape(n, n) / (1 << gs.sA),
            "B": np.array(gs.B, float) / (1 << gs.sB) * scale,
            "C": np.array(gs.C, float) / (1 << gs.sC),
            "F": np.array(gs.F, float) / (1 << gs.sF),
            "K": dequantised_K(gs)}


def precision_problems(gs: gainset.GainSet, A, B, C, K, f, bound: float = PRECISION) -> list[str]:
    """The coefficient sets that the integer set holds worse than ``bound``: [] when all are within.

    A set's error is max |stored - designed| relative to max |designed| of the set (so an
    entry that is 0 in theory and 1e-17 in float does not count). With the largest shift
    of :func:`choose_shift` it only exceeds 1 % when the whole set is so small that the
    shift cap (SHIFT_CAP) is reached, e.g. K of ``--q 1e-12 --h 1e12``.
    """
    stored = dequantised(gs)
    shifts = {"A": gs.sA, "B": gs.sB, "C": gs.sC, "F": gs.sF, "K": gs.sK}
    problems = []
    for name, v in (("A", A), ("B", B), ("C", C), ("F", f), ("K", K)):
        v = np.asarray(v, dtype=float).reshape(stored[name].shape)
        top = float(np.max(np.abs(v)))
        err = float(np.max(np.abs(stored[name] - v))) / top if top > 0 else 0.0
        if err > bound:
            q = getattr(gs, name)
            problems.append(f"{name} is held to {err:.1%} only (more than {bound:.0%}: at Q{shifts[name]} it is "
                            f"stored as {list(q[:gs.n + 1])}; the set is too small for int32 at the largest shift)")
    return problems


def output_limits(dac: Converter, u_min: float, u_max: float, u_safe: float) -> tuple[int, int, int]:
    """The output limits and the safe output in DAC counts, refusing values outside the DAC span.

    A value may lie at most one count beyond the span [dac.lo, dac.hi] (so ``--u-limits -2 2``
    on a -2..2 DAC whose top count is 2 - lsb is accepted); anything further, or not finite, is
    refused rather than clamped.

    Raises
    ------
    QuantisationError
        Naming ``u_min``, ``u_max`` or ``u_safe``, the span and the value found.
    """
    for key, v in (("u_min", u_min), ("u_max", u_max), ("u_safe", u_safe)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v) \
                or not dac.lo - dac.lsb <= v <= dac.hi + dac.lsb:
            raise QuantisationError(f"quantise: {key}: expected a finite value inside the DAC span "
                                    f"[{dac.lo:g}, {dac.hi:g}], found {v!r}")
    lo, hi = dac.to_counts(u_min), dac.to_counts(u_max)
    if not u_min < u_max or lo >= hi:
        raise QuantisationError(f"quantise: expected u_min < u_max inside the DAC range "
                                f"[{dac.lo:g}, {dac.hi:g}], found [{u_min:g}, {u_max:g}]")
    safe = dac.to_counts(u_safe)
    if not lo <= safe <= hi:
        raise QuantisationError(f"quantise: safe output {u_safe:g} is outside the output limits [{u_min:g}, {u_max:g}]")
    return lo, hi, safe


def quantise(A, B, C, K, f, *, adc: Converter, dac: Converter, u_min: float, u_max: float,
             u_safe: float = 0.0, node: int = 1, version: int | None = None, design: dict | None = None,
             key: bytes | None = None) -> dict:
    """Build and seal a gain-set document (schema ``modal-pid/gainset/1``) from a float design.

    ``A, B, C`` the model the observer runs, ``K`` = [K1, K2..K(n+1)] (2.12), ``f`` the
    observer gain (3.4); ``u_min``/``u_max``/``u_safe`` in engineering units, inside the
    DAC span (:func:`output_limits`).

    The precision of the stored sets is judged afterwards, on the parsed set, by
    :func:`precision_problems` (``supervisor.pipeline.verify`` refuses on it).

    Raises
    ------
    QuantisationError
        Limits outside the DAC span or not finite (:func:`output_limits`), or a
        coefficient beyond int32.
    """
    A = np.asarray(A, float)
    n = A.shape[0]
    B = np.asarray(B, float).reshape(n)
    C = np.asarray(C, float).reshape(n)
    K = np.asarray(K, float).reshape(n + 1)
    f = np.asarray(f, float).reshape(n)
    scale = adc.lsb / dac.lsb
    B_c, K_c = B / scale, K * scale
    lo, hi, safe = output_limits(dac, u_min, u_max, u_safe)
    bound = state_bound_counts(A, B_c, dac, adc)
    sX = max(0, min(16, math.floor(math.log2(2.0 ** 29 / bound)), 29 - adc.bits))
    sU = max(0, min(16, 29 - dac.bits))
    sA, sB, sC = choose_shift(A), choose_shift(B_c[None, :]), choose_shift(C[None, :])
    sF, sK = choose_shift(f[None, :]), choose_shift(K_c[None, :])
    if sK + sX < sU:
        raise QuantisationError(f"quantise: gains too large for the output format (K shift {sK} + x {sX} < u {sU})")
    doc = {
        "schema": gainset.SCHEMA,
        "node": node,
        "version": int(version if version is not None else datetime.now(timezone.utc).timestamp() * 1000),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "n": n,
        "A": {"q": to_q(A, sA), "shift": sA},
        "B": {"q": to_q(B_c, sB), "shift": sB},
        "C": {"q": to_q(C, sC), "shift": sC},
        "F": {"q": to_q(f, sF), "shift": sF},
        "K": {"q": to_q(K_c, sK), "shift": sK},
        "q_format": {"x": sX, "u": sU},
        "io": {"adc": adc.as_dict(), "dac": dac.as_dict(), "u_min_counts": lo, "u_max_counts": hi,
               "u_safe_counts": safe},
        "design": design or {},
    }
    sealed = gainset.seal(doc, key)
    gainset.parse(sealed)       # the document must pass the unit's own checks
    return sealed


def dequantised_K(gs: gainset.GainSet) -> np.ndarray:
    """The float gains the integer set really applies (engineering units), for pole checks."""
    return np.array(gs.K, float) / (1 << gs.sK) * gs.u_lsb / gs.y_lsb
