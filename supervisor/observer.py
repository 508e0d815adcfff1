"""The current-estimate state observer (3.4).

    x0(l)   = A xhat(l-1) + B u(l-1)                 (prediction)
    xhat(l) = x0(l) + f (y(l) - C x0(l))             (correction with the newest y)

The estimation error e = x - xhat obeys e(l) = (I - f C) A e(l-1), so the observer
poles are eig((I - f C) A) = eig(A - f (C A)): pole placement for the pair
(A, C A), the dual of (A^T, (C A)^T). The paper's f = [1, s, s^2] (with (3.4), not
the misprinted (3.5)) makes them all zero (dead-beat) for the model (3.2).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .augment import controllable
from .errors import ModelError

__all__ = ["paper_observer_gain", "observer_gain", "observer_poles", "observable", "METHODS"]

METHODS = ("deadbeat", "poles", "kalman")


def paper_observer_gain(s: float = 0.632) -> np.ndarray:
    """The paper's gain f = [1, s, s^2] of (3.4); s = 0.632 is A[2, 2] of (3.2).

    Raises
    ------
    ModelError
        If s is not a finite damping coefficient 0 < s < 1 (section 3).
    """
    if isinstance(s, bool) or not isinstance(s, (int, float, np.floating, np.integer)) \
            or not math.isfinite(s) or not 0 < s < 1:
        raise ModelError(f"observer: damping: expected a finite number 0 < s < 1, found {s!r}")
    return np.array([1.0, s, s * s])


def observer_poles(A, C, f) -> np.ndarray:
    """Eigenvalues of the estimation-error dynamics (I - f C) A (complex array)."""
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float).reshape(1, -1)
    f = np.asarray(f, dtype=float).reshape(-1, 1)
    return np.linalg.eigvals((np.eye(A.shape[0]) - f @ C) @ A).astype(complex)


def observable(A, C, tol: float = 1e-9) -> bool:
    """PBH test: rank [[A - lambda I], [C]] = n for every eigenvalue lambda of A.

    By duality, :func:`~supervisor.augment.controllable` of (A^T, C^T): scale-free.
    """
    A = np.asarray(A, dtype=float)
    return controllable(A.T, np.asarray(C, dtype=float).reshape(-1, 1), tol)


def _charpoly_map(A, H):
    """Faddeev-LeVerrier: det(zI - A + f H) = a(z) + sum_k z^(n-1-k) (H N_k) f.

    Returns (a, M): a = [1, a1, ..., an], the coefficients of det(zI - A), and M (n, n)
    whose row k is H N_k, so that the coefficients of det(zI - (A - f H)) are a + [0, M f].
    """
    n = A.shape[0]
    a = [1.0]
    N = np.eye(n)
    rows = []
    for k in range(1, n + 1):
        rows.append((H @ N)[0])
        AN = A @ N
        a.append(-np.trace(AN) / k)
        N = AN + a[-1] * np.eye(n)
    return np.array(a), np.array(rows)


def observable_pair(A, H, lam, tol: float = 1e-9) -> bool:
    """PBH at one eigenvalue: rank [[A - lam I], [H]] = n."""
    n = A.shape[0]
    M = np.vstack([A - lam * np.eye(n), H])
    return np.linalg.svd(M, compute_uv=False)[-1] > tol * max(1.0, np.linalg.norm(M, 2))


def _place(A, C, poles, tol: float = 1e-8) -> np.ndarray:
    """f with eig((I - f C) A) = poles; the free part of f (if any) is set so that C f = 1."""
    n = A.shape[0]
    poles = np.asarray(poles, dtype=complex).reshape(-1)
    if poles.shape != (n,):
        raise ModelError(f"observer: poles: expected {n} poles, found {poles.size}")
    d = np.real_if_close(np.poly(poles), tol=1e6)
    if np.iscomplexobj(d) or not np.all(np.isfinite(d)):
        raise ModelError(f"observer: poles: expected a self-conjugate set of finite poles, found {poles.tolist()}")
    a, M = _charpoly_map(A, C @ A)
    rhs = d[1:] - a[1:]
    f, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    if np.linalg.norm(M @ f - rhs) > tol * max(1.0, np.linalg.norm(rhs)):
        fixed = ", ".join(f"{complex(lam).real:.4g}" for lam in np.linalg.eigvals(A)
                          if not observable_pair(A, C @ A, lam))
        raise ModelError(f"observer: poles: expected assignable poles, found modes fixed at z = {fixed} "
                         f"((I - f C) A cannot move them; include them among the poles)")
    null = scipy.linalg.null_space(M)
    if null.size:
        z, *_ = np.linalg.lstsq(C @ null, np.array([1.0 - (C @ f).item()]), rcond=None)
        f = f + null @ z
    return f


def observer_gain(A, C, method: str = "deadbeat", poles=None, W=None, V=None) -> np.ndarray:
    """Gain f (1-D, n) of the current-estimate observer (3.4) for an observable (A, C).

    Parameters
    ----------
    A : array_like (n, n)
    C : array_like (1, n) or (n,)
    method : {"deadbeat", "poles", "kalman"}
        ``deadbeat``: every pole of (I - f C) A at 0 (the paper's choice).
        ``poles``: the given ``poles`` (n values, self-conjugate), by the characteristic
        polynomial of A - f (C A) (Ackermann / Faddeev-LeVerrier; scipy's place_poles
        refuses repeated poles with one output). A mode of A at z = 0 with no weight in
        C A stays at 0 for every f; where f is not unique it is chosen with C f = 1, so
        that C xhat(l) = y(l) -- for (3.2) this reproduces the paper's f = [1, s, s^2].
        ``kalman``: steady-state current-estimate Kalman gain f = P C^T (C P C^T + V)^-1,
        P the a-priori covariance from the DARE with process noise W (default I) and
        measurement noise V (default 1).

    Raises
    ------
    ModelError
        If (A, C) is not observable, the method is unknown, or the poles cannot be placed.
    """
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float).reshape(1, -1)
    n = A.shape[0]
    if method not in METHODS:
        raise ModelError(f"observer: method: expected one of {METHODS}, found {method!r}")
    if not observable(A, C):
        raise ModelError("observer: expected (A, C) observable, found an unobservable mode")
    if method == "deadbeat":
        return _place(A, C, np.zeros(n))
    if method == "poles":
        if poles is None:
            raise ModelError("observer: poles: expected n poles for method 'poles', found None")
        if np.any(np.abs(np.asarray(poles)) >= 1):
            raise ModelError(f"observer: poles: expected |pole| < 1, found {list(poles)}")
        return _place(A, C, poles)
    W = np.eye(n) if W is None else np.asarray(W, dtype=float)
    V = np.array([[1.0 if V is None else float(np.asarray(V, dtype=float).reshape(-1)[0])]])
    if W.shape != (n, n) or not np.all(np.isfinite(W)) or np.min(np.linalg.eigvalsh(0.5 * (W + W.T))) < -1e-12:
        raise ModelError(f"observer: W: expected a finite ({n}, {n}) matrix >= 0, found shape {W.shape}")
    if not (np.isfinite(V[0, 0]) and V[0, 0] > 0):
        raise ModelError(f"observer: V: expected a finite number > 0, found {V[0, 0]!r}")
    try:
        P = scipy.linalg.solve_discrete_are(A.T, C.T, W, V)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ModelError(f"observer: kalman: expected a stabilising DARE solution, found none ({exc})") from None
    return (P @ C.T / ((C @ P @ C.T).item() + V[0, 0]))[:, 0]
