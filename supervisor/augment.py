"""The incremental (velocity) state of size n+1, (2.1)-(2.2), and its solvability conditions.

    xbar_1 = y - y0,   xbar_(i+1) = x_i(l) - x_i(l-1)                          (2.1)
    xbar(l+1) = Abar xbar(l) + Bbar du(l),
    Abar = [[1, C A], [0, A]],   Bbar = [[C B], [B]]                            (2.2)

Section 2 asks for (A, B) controllable, rank(A - I) = n and C (A - I)^-1 B != 0;
:func:`check_solvable` tests the three in turn. (Strictly, (Abar, Bbar) is controllable
iff (A, B) is and z = 1 is not a zero of [[A - I, B], [C, 0]]; a plant with a pole
at z = 1 can pass that, but the paper excludes it, and the steady state (2.5) of the
velocity form needs I - A invertible.)
"""
from __future__ import annotations

import numpy as np

from .errors import SolvabilityError

__all__ = ["augment", "balanced", "check_solvable", "controllable"]


def augment(A, B, C):
    """Augmented matrices (2.2) of the incremental state (2.1).

    Parameters
    ----------
    A : array_like (n, n)
    B : array_like (n, 1) or (n,)
    C : array_like (1, n) or (n,)

    Returns
    -------
    Abar : ndarray (n+1, n+1)
        [[1, C A], [0, A]].
    Bbar : ndarray (n+1, 1)
        [[C B], [B]].
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    C = np.asarray(C, dtype=float).reshape(1, -1)
    n = A.shape[0]
    Abar = np.block([[np.ones((1, 1)), C @ A], [np.zeros((n, 1)), A]])
    Bbar = np.vstack([C @ B, B])
    return Abar, Bbar


def balanced(A, B, C=None):
    """A diagonally scaled copy of (A, B, C) for scale-free rank tests.

    Each state i is scaled by d_i, a power of 2 near the largest |entry i| of the
    Krylov vectors B, A B, ..., A^(n-1) B (how strongly the input reaches that state;
    1 for a state it never reaches), so that D^-1 [B, A B, ...] has rows of similar
    size whatever the states' units; then B and C are scaled by their norms:
    A_s = D^-1 A D, B_s = D^-1 B / ||D^-1 B||, C_s = C D / ||C D||. Controllability
    of (A, B), rank(A - I) and whether C (A - I)^-1 B vanishes are invariant under
    these maps, so tests on the scaled model do not depend on the plant's units or
    gain (a gain of 1e5 or 1e-9 gives the same verdict as 1).

    Returns
    -------
    A_s : ndarray (n, n)
    B_s : ndarray (n, 1)
    C_s : ndarray (1, n), or None without C
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], 1)
    reach = np.zeros(A.shape[0])
    v = B[:, 0] / (np.max(np.abs(B)) or 1.0)
    with np.errstate(all="ignore"):
        for _ in range(A.shape[0]):
            if not np.all(np.isfinite(v)):
                break
            reach = np.maximum(reach, np.abs(v))
            v = A @ v
        d = np.where(reach > 0, np.exp2(np.round(np.log2(np.where(reach > 0, reach, 1.0)))), 1.0)
        A_s = A * d[None, :] / d[:, None]
        B_s = B / d[:, None]
        C_s = None if C is None else np.asarray(C, dtype=float).reshape(1, -1) * d[None, :]
    if not all(np.all(np.isfinite(M)) for M in (A_s, B_s, d, 1.0 / d, 0.0 if C_s is None else C_s)):
        A_s, B_s, C_s = A, B, None if C is None else np.asarray(C, dtype=float).reshape(1, -1)  # near float limits
    return A_s, _unit(B_s), None if C_s is None else _unit(C_s)


def _unit(M: np.ndarray) -> np.ndarray:
    """M / ||M|| (M itself if zero), without overflow for huge entries."""
    with np.errstate(all="ignore"):
        M = M / (np.max(np.abs(M)) or 1.0)
    return M / (np.linalg.norm(M) or 1.0)


def controllable(A, B, tol: float = 1e-9) -> bool:
    """PBH test: rank [A - lambda I, B] = n for every eigenvalue lambda of A.

    Judged on the scaled pair of :func:`balanced` (so the verdict does not depend on
    the scale of the states or of B), by the smallest singular value relative to
    max(1, ||[A_s, B_s]||).
    """
    A, B, _ = balanced(A, B)
    n = A.shape[0]
    if not np.any(B):
        return False
    scale = max(1.0, np.linalg.norm(np.hstack([A, B]), 2))
    for lam in np.linalg.eigvals(A):
        M = np.hstack([A - lam * np.eye(n), B])
        if np.linalg.svd(M, compute_uv=False)[-1] <= tol * scale:
            return False
    return True


def check_solvable(A, B, C, tol: float = 1e-9) -> None:
    """Raise unless (Abar, Bbar) of (2.2) is controllable (section 2's three conditions).

    The three tests run on the scaled model of :func:`balanced`, so their verdict
    does not depend on the plant's scale.

    Parameters
    ----------
    A, B, C : array_like
        The SISO model (1.1).
    tol : float
        Relative tolerance of the rank and zero tests.

    Raises
    ------
    SolvabilityError
        Naming the first failing condition: ``"(A, B) not controllable"``,
        ``"rank(A - I) < n (a pole at z = 1)"`` or ``"C (A - I)^-1 B = 0 (zero DC gain)"``.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    if not controllable(A, B, tol):
        raise SolvabilityError("solvability: expected (A, B) controllable, found (A, B) not controllable")
    A, B, C = balanced(A, B, C)
    AmI = A - np.eye(n)
    sv = np.linalg.svd(AmI, compute_uv=False)
    if sv[-1] <= tol * max(1.0, sv[0]):
        raise SolvabilityError(
            f"solvability: expected rank(A - I) = {n}, found rank(A - I) < n (a pole at z = 1)")
    g = np.linalg.solve(AmI, B)
    dc = float((C @ g)[0, 0])
    if abs(dc) <= tol * max(1e-300, np.linalg.norm(C) * np.linalg.norm(g)):
        raise SolvabilityError(
            f"solvability: expected C (A - I)^-1 B != 0, found C (A - I)^-1 B = 0 (zero DC gain, {dc:.3g})")
