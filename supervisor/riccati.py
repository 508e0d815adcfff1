"""Modal disk transform (2.6) and the steady-state Riccati equation (2.9)/(2.10).

Poles of Abar - Bbar K in the disk |z - alpha| < r are poles of At - Bt K inside
the unit circle, with

    At = (Abar - alpha I) / r,   Bt = Bbar / r                                  (2.6)

because lambda(Abar - Bbar K) = alpha + r lambda(At - Bt K). The LQ gain of
(At, Bt) with weights Q~, h~ solves (misprints of (2.9b)/(2.12) corrected)

    K = (h + Bt^T P Bt)^-1 Bt^T P At                                            (2.10a)
    P = Q + K^T h K + (At - Bt K)^T P (At - Bt K)                               (2.10b)

:func:`riccati_iterate` runs the paper's recursion from P = 0 (it converges to the
*smallest* solution, which is not stabilising if Q leaves an unstable mode of At
unseen); :func:`riccati_schur` returns the stabilising solution.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .errors import DesignError, DiskError

__all__ = ["check_disk", "disk_transform", "riccati_iterate", "riccati_schur", "lq_gain"]

#: Slack on |alpha| + r <= 1 for decimal inputs such as 0.8 + 0.2.
DISK_SLACK = 1e-12


def check_disk(r: float, alpha: float) -> None:
    """Check the modal disk |z - alpha| < r (figure 1).

    Raises
    ------
    DiskError
        If r or alpha is not a finite real, r <= 0, or the disk leaves the unit
        circle (|alpha| + r > 1).
    """
    for key, v in (("r", r), ("alpha", alpha)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
            raise DiskError(f"disk: {key}: expected a finite real number, found {v!r}")
    if r <= 0:
        raise DiskError(f"disk: r: expected a radius r > 0, found {r!r}")
    if abs(alpha) + r > 1 + DISK_SLACK:
        raise DiskError(f"disk |z - {alpha:g}| < {r:g}: expected |alpha| + r <= 1 (inside the unit circle), "
                        f"found {abs(alpha) + r:g}")


def disk_transform(Abar, Bbar, r: float, alpha: float):
    """Map the disk |z - alpha| < r onto the unit disk, (2.6).

    Returns
    -------
    At : ndarray (m, m)
        (Abar - alpha I) / r.
    Bt : ndarray (m, 1)
        Bbar / r.
    """
    check_disk(r, alpha)
    Abar = np.asarray(Abar, dtype=float)
    Bbar = np.asarray(Bbar, dtype=float).reshape(-1, 1)
    return (Abar - alpha * np.eye(Abar.shape[0])) / r, Bbar / r


def lq_gain(At, Bt, P, h: float) -> np.ndarray:
    """K = (h + Bt^T P Bt)^-1 Bt^T P At, (2.10a), as a 1-D array."""
    Bt = np.asarray(Bt, dtype=float).reshape(-1, 1)
    return ((Bt.T @ P @ At) / (h + float((Bt.T @ P @ Bt)[0, 0])))[0]


def riccati_iterate(At, Bt, Q, h: float, tol: float = 1e-12, max_iter: int = 10000):
    """The paper's recursion (2.10) from P = 0 until P stops changing.

    Parameters
    ----------
    At, Bt : array_like
        The transformed pair (2.6).
    Q : array_like (m, m)
        State weight Q~ (symmetric, >= 0).
    h : float
        Input-increment weight h~ > 0.
    tol : float
        Stop when max|P_new - P| <= tol * max(1, max|P_new|).
    max_iter : int
        Give up after this many updates.

    Returns
    -------
    K : ndarray (m,)
        Gain (2.10a) from the converged P; K[0] is the integral gain K1.
    P : ndarray (m, m)
    iterations : int
        Number of updates of P performed.

    Raises
    ------
    DesignError
        If P does not converge within ``max_iter`` iterations or becomes non-finite.
    """
    At = np.asarray(At, dtype=float)
    Bt = np.asarray(Bt, dtype=float).reshape(-1, 1)
    Q = np.asarray(Q, dtype=float)
    P = np.zeros_like(At)
    for it in range(1, max_iter + 1):
        K = lq_gain(At, Bt, P, h)[None, :]
        Acl = At - Bt @ K
        P_new = Q + h * (K.T @ K) + Acl.T @ P @ Acl
        P_new = 0.5 * (P_new + P_new.T)
        if not np.all(np.isfinite(P_new)):
            raise DesignError(f"riccati iterate: expected a finite P, found overflow after {it} iterations")
        step = np.max(np.abs(P_new - P))
        P = P_new
        if step <= tol * max(1.0, np.max(np.abs(P))):
            return lq_gain(At, Bt, P, h), P, it
    raise DesignError(f"riccati iterate: expected convergence within {max_iter} iterations, "
                      f"found max|dP| = {step:.3g} after {max_iter}")


def riccati_schur(At, Bt, Q, h: float):
    """Stabilising solution of the Riccati equation (2.10) by scipy's generalised Schur method.

    Returns
    -------
    K : ndarray (m,)
    P : ndarray (m, m)

    Raises
    ------
    DesignError
        If no stabilising solution exists (e.g. a mode unseen by Q on the unit circle).
    """
    At = np.asarray(At, dtype=float)
    Bt = np.asarray(Bt, dtype=float).reshape(-1, 1)
    try:
        P = scipy.linalg.solve_discrete_are(At, Bt, np.asarray(Q, dtype=float), np.array([[float(h)]]))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"riccati schur: expected a stabilising solution, found none ({exc})") from None
    if not np.all(np.isfinite(P)):
        raise DesignError("riccati schur: expected a finite stabilising solution, found non-finite P")
    K = lq_gain(At, Bt, P, h)
    Acl = At - Bt @ K[None, :]
    residual = np.max(np.abs(np.asarray(Q, dtype=float) + h * np.outer(K, K) + Acl.T @ P @ Acl - P))
    rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
    if residual > 1e-6 * max(1.0, float(np.max(np.abs(P)))) or rho >= 1.0:
        raise DesignError(f"riccati schur: expected a stabilising solution, found none "
                          f"(spectral radius of At - Bt K {rho:.6g}, residual {residual:.3g})")
    return K, P
