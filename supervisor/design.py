"""Level 1 of the paper: the optimal PID gain with all poles in a disk (section 2).

:func:`design` checks the model and the disk, builds (2.2), transforms it by (2.6),
solves the Riccati equation (2.10) and checks that every eigenvalue of
Abar - Bbar K lies in |z - alpha| < r. It never returns a gain that fails this:
if the requested solution leaves a pole outside (the paper's trap: Q~ = Q =
diag(q, 0, ..., 0) cannot see the modes of A at z = 0, which (2.6) makes unstable
when alpha > r), it falls back to the stabilising (Schur) solution of the same
equation, then to Q~ = Q + eps I, and records why in ``notes``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .augment import augment, check_solvable
from .errors import DesignError, ModelError
from .models import Model
from .riccati import check_disk, disk_transform, riccati_iterate, riccati_schur

__all__ = ["Design", "design", "closed_loop_poles", "poles_in_disk", "POLE_TOL", "SOLVERS"]

#: A pole counts as in the disk only if |lambda - alpha| < r - POLE_TOL (a pole on the rim is outside).
POLE_TOL = 1e-9
SOLVERS = ("schur", "iterate")
#: Regularisations tried, in turn, for Q~ = Q + eps * max(1, max|Q|) * I.
EPS_STEPS = (1e-6, 1e-3)


@dataclass
class Design:
    """A designed gain and how it was obtained.

    Attributes
    ----------
    model : Model
    q, h, r, alpha : float
        Weights of (1.3) and the disk |z - alpha| < r.
    K : ndarray (n+1,)
        [K1 (integral), K2, ..., K(n+1)] of (2.12)/(2.14).
    poles : ndarray of complex (n+1,)
        eig(Abar - Bbar K).
    in_disk : ndarray of bool (n+1,)
        |pole - alpha| < r - POLE_TOL.
    solver, solver_requested : str
        The Riccati solution actually used and the one asked for ("schur" or "iterate").
    iterations : int or None
        Iterations of (2.10) if the recursion's gain was used, else None.
    Q_tilde : ndarray (n+1, n+1)
        The state weight used.
    notes : list of str
        Which solution and weight were used and why.
    """

    model: Model
    q: float
    h: float
    r: float
    alpha: float
    K: np.ndarray
    poles: np.ndarray
    in_disk: np.ndarray
    solver: str
    solver_requested: str
    iterations: int | None
    Q_tilde: np.ndarray
    notes: list = field(default_factory=list)

    @property
    def disk_margin(self) -> float:
        """r - max |pole - alpha| (> 0 when every pole is in the disk)."""
        return float(self.r - np.max(np.abs(self.poles - self.alpha)))

    def as_dict(self) -> dict:
        """JSON-able summary (poles as [re, im] pairs)."""
        return {"model": self.model.name, "q": self.q, "h": self.h, "r": self.r, "alpha": self.alpha,
                "K": self.K.tolist(), "poles": [[p.real, p.imag] for p in self.poles],
                "in_disk": self.in_disk.tolist(), "solver": self.solver,
                "solver_requested": self.solver_requested, "iterations": self.iterations,
                "Q_tilde": self.Q_tilde.tolist(), "notes": list(self.notes)}


def closed_loop_poles(Abar, Bbar, K) -> np.ndarray:
    """eig(Abar - Bbar K), the closed loop of (2.2) under (2.12) (complex array)."""
    K = np.asarray(K, dtype=float).reshape(1, -1)
    return np.linalg.eigvals(np.asarray(Abar) - np.asarray(Bbar).reshape(-1, 1) @ K).astype(complex)


def poles_in_disk(poles, r: float, alpha: float, tol: float = POLE_TOL) -> np.ndarray:
    """Boolean array: |pole - alpha| < r - tol."""
    return np.abs(np.asarray(poles) - alpha) < r - tol


def _positive(value, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value) or value <= 0:
        raise ModelError(f"design: {key}: expected a finite number > 0, found {value!r}")
    return float(value)


def _check_Q(Q_tilde, m: int) -> np.ndarray:
    Q = np.array(Q_tilde, dtype=float)
    if Q.shape != (m, m) or not np.all(np.isfinite(Q)):
        raise ModelError(f"design: Q_tilde: expected a finite ({m}, {m}) matrix, found shape {Q.shape}")
    if not np.allclose(Q, Q.T, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(Q)))):
        raise ModelError("design: Q_tilde: expected a symmetric matrix, found Q != Q^T")
    if np.min(np.linalg.eigvalsh(Q)) < -1e-12 * max(1.0, np.max(np.abs(Q))):
        raise ModelError(f"design: Q_tilde: expected Q >= 0, found eigenvalue {np.min(np.linalg.eigvalsh(Q)):.3g}")
    return Q


def _unseen(Abar, Q, lam, tol=1e-7) -> bool:
    """True if lam is an eigenvalue of Abar whose mode Q cannot see (PBH: rank [[Abar - lam I], [Q]] < m)."""
    m = Abar.shape[0]
    M = np.vstack([Abar - lam * np.eye(m), Q])
    return np.linalg.svd(M, compute_uv=False)[-1] <= tol * max(1.0, np.linalg.norm(M, 2))


def _fmt(poles) -> str:
    poles = [complex(0.0 if abs(p.real) < 1e-12 else p.real, 0.0 if abs(p.imag) < 1e-12 else p.imag)
             for p in poles]
    return ", ".join(f"{p.real:.4g}" if abs(p.imag) < 1e-12 else f"{p.real:.4g}{p.imag:+.4g}j" for p in poles)


def design(model: Model, q: float = 1.0, h: float = 1.0, r: float = 1.0, alpha: float = 0.0,
           solver: str = "schur", tol: float = 1e-12, max_iter: int = 10000, Q_tilde=None) -> Design:
    """Optimal PID gain (2.12) with every pole of Abar - Bbar K in |z - alpha| < r.

    Parameters
    ----------
    model : Model
    q, h : float
        Weights of the cost (1.3), finite and > 0; Q~ = diag(q, 0, ..., 0) (2.3), h~ = h.
    r, alpha : float
        The disk (figure 1): r > 0, |alpha| + r <= 1. r = 1, alpha = 0 is the plain LQ design.
    solver : {"schur", "iterate"}
        Stabilising solution (scipy) or the paper's recursion (2.10) from P = 0.
    tol, max_iter : float, int
        Passed to :func:`~supervisor.riccati.riccati_iterate`.
    Q_tilde : array_like (n+1, n+1), optional
        A state weight to use instead of diag(q, 0, ..., 0).

    Returns
    -------
    Design

    Raises
    ------
    ModelError, DiskError, SolvabilityError
        Bad weights or solver name, bad disk, or a failing condition of section 2.
    DesignError
        If neither the requested solution, the stabilising one nor Q~ + eps I meets the disk.
        Such a gain always exists once section 2's conditions hold (one input, (2.2)
        controllable: any poles can be placed), so the message says the failure is
        numerical and how far (2.6) pushes the open-loop poles out of the unit circle.
    """
    q, h, r, alpha = _check_inputs(model, q, h, r, alpha, solver)
    Abar, Bbar = augment(model.A, model.B, model.C)
    At, Bt = disk_transform(Abar, Bbar, r, alpha)
    attempts = _attempts(solver, Q_tilde, q, model.n + 1)
    disk, notes = f"|z-{alpha:g}|<{r:g}", []
    for k, (method, Qk, qk_text) in enumerate(attempts):
        try:
            K, iterations = _solve(method, At, Bt, Qk, h, tol, max_iter)
        except DesignError as exc:
            notes.append(f"{method} with {qk_text} failed: {exc}")
            continue
        poles = closed_loop_poles(Abar, Bbar, K)
        inside = poles_in_disk(poles, r, alpha)
        if np.all(inside):
            how = f"in {iterations} iterations" if iterations is not None else "(stabilising solution)"
            notes.append(f"used {method} {how} with {qk_text}, h~ = h: all {len(poles)} poles in {disk}")
            return Design(model=model, q=q, h=h, r=r, alpha=alpha, K=K, poles=poles, in_disk=inside,
                          solver=method, solver_requested=solver, iterations=iterations, Q_tilde=Qk,
                          notes=notes)
        notes.append(_miss_note(attempts, k, iterations, poles[~inside], Abar, disk))
    rho = float(np.max(np.abs(np.linalg.eigvals(At))))
    raise DesignError(f"design: expected a gain with all poles in {disk}, found none "
                      f"(tried {', '.join(a[0] for a in attempts)}): {notes[-1]}; such a gain exists "
                      f"((2.2) is controllable and Q~ + eps I > 0), but (2.10) is out of numerical reach here: "
                      f"(2.6) maps the open-loop poles to |z| up to {rho:.3g} (a larger r, or alpha nearer "
                      f"the plant's poles, helps)")


def _check_inputs(model, q, h, r, alpha, solver) -> tuple:
    """(q, h, r, alpha) as floats once the model, weights, solver, disk and section 2's conditions pass."""
    if not isinstance(model, Model):
        raise ModelError(f"design: model: expected a supervisor.models.Model, found {type(model).__name__}")
    q, h = _positive(q, "q"), _positive(h, "h")
    if solver not in SOLVERS:
        raise ModelError(f"design: solver: expected one of {SOLVERS}, found {solver!r}")
    check_disk(r, alpha)
    check_solvable(model.A, model.B, model.C)
    return q, h, float(r), float(alpha)


def _attempts(solver: str, Q_tilde, q: float, m: int) -> list:
    """(method, Q~, label) in the order tried: as asked, then the stabilising solution, then Q~ + eps I."""
    if Q_tilde is None:
        Q, q_text = np.diag([q] + [0.0] * (m - 1)), "Q~ = Q = diag(q, 0, ..., 0)"
    else:
        Q, q_text = _check_Q(Q_tilde, m), "Q~ = the given Q_tilde"
    attempts = [(solver, Q, q_text)]
    if solver == "iterate":
        attempts.append(("schur", Q, q_text))
    scale = max(1.0, float(np.max(np.abs(Q))))
    return attempts + [("schur", Q + eps * scale * np.eye(m), f"Q~ = Q + {eps * scale:g} I") for eps in EPS_STEPS]


def _solve(method: str, At, Bt, Qk, h: float, tol: float, max_iter: int) -> tuple:
    """(K, iterations or None) of (2.10) by the paper's recursion or scipy's Schur DARE."""
    if method == "iterate":
        K, _, iterations = riccati_iterate(At, Bt, Qk, h, tol=tol, max_iter=max_iter)
        return K, iterations
    K, _ = riccati_schur(At, Bt, Qk, h)
    return K, None


def _miss_note(attempts: list, k: int, iterations, out, Abar, disk: str) -> str:
    """Why attempt ``k`` was not used (poles ``out`` outside the disk) and what is tried next."""
    method, Qk, qk_text = attempts[k]
    why = " (mode invisible to Q~)" if all(_unseen(Abar, Qk, p) for p in out) else ""
    how = f"converged in {iterations} iterations to" if iterations is not None else "(stabilising solution) gave"
    instead = ""
    if k + 1 < len(attempts):
        nxt, _, nxt_text = attempts[k + 1]
        label = "the stabilising (Schur) solution" if nxt == "schur" else nxt
        instead = f"; trying {label} with {nxt_text} instead"
    return f"{method} with {qk_text} {how} a gain with pole(s) {_fmt(out)} outside the disk {disk}{why}{instead}"
