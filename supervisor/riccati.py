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
import warnings

import numpy as np
import scipy.linalg

from .errors import DesignError, DiskError, ModelError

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
    ModelError
        If ``tol`` is not a finite number > 0 or ``max_iter`` not an integer >= 1.
    DesignError
        If P does not converge within ``max_iter`` iterations or becomes non-finite.
    """
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ModelError(f"riccati iterate: max_iter: expected an integer >= 1, found {max_iter!r}")
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating, np.integer)) \
            or not math.isfinite(tol) or tol <= 0:
        raise ModelError(f"riccati iterate: tol: expected a finite number > 0, found {tol!r}")
    At = np.asarray(At, dtype=float)
    Bt = np.asarray(Bt, dtype=float).reshape(-1, 1)
    Q = np.asarray(Q, dtype=float)
    P = np.zeros_like(At)
    for it in range(1, max_iter + 1):
        with np.errstate(all="ignore"):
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
        If no stabilising solution exists (e.g. a mode unseen by Q on the unit circle),
        or scipy's QZ reordering fails.

    Notes
    -----
    The solution is accepted when K is finite and At - Bt K has spectral radius < 1,
    i.e. when every pole of Abar - Bbar K lies in the disk (2.6). The residual of (2.10b)
    is *not* a test: for a small disk P reaches 1e10-1e16 and is ill-conditioned,
    its residual is 1e-5 of max|P| while K (what the chip runs) agrees with
    independent solvers to many digits; :func:`supervisor.design.design` checks the
    poles again on the untransformed pair.
    """
    At = np.asarray(At, dtype=float)
    Bt = np.asarray(Bt, dtype=float).reshape(-1, 1)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("error", scipy.linalg.LinAlgWarning)
            P = scipy.linalg.solve_discrete_are(At, Bt, np.asarray(Q, dtype=float), np.array([[float(h)]]))
            K = lq_gain(At, Bt, P, h)
            rho = float(np.max(np.abs(np.linalg.eigvals(At - Bt @ K[None, :]))))
    except (np.linalg.LinAlgError, ValueError, scipy.linalg.LinAlgWarning) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DesignError(f"riccati schur: expected a stabilising solution, found none ({reason})") from None
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(K))):
        raise DesignError("riccati schur: expected a finite stabilising solution, found non-finite P")
    if not rho < 1.0:
        raise DesignError(f"riccati schur: expected a stabilising solution, found none "
                          f"(spectral radius of At - Bt K {rho:.6g} >= 1)")
    return K, P
