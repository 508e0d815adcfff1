"""The numerical core of system identification (:mod:`supervisor.identify`): the FOPDT/SOPDT (3.1)
output error on a trace, its parameterisation, the starts, the fit and its statistics.

The model is :func:`supervisor.models.sopdt_model` itself (exact ZOH, fractional dead time); the
linear parameters (K, y_ss0, (c)) are projected out, so the optimiser moves only the dynamics x
in units of dt. Method and formulas: ``docs/identify.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter
from scipy.stats import chi2

from .models import sopdt_model
from .simulate import crossing_time

__all__ = ["TraceData", "unit_response", "physical", "jacobian_physical", "regressors", "project", "output_error",
           "bounds", "step_start", "start_points", "best_fit", "covariance", "step_sigma", "whiteness"]

_FD_STEP = 1e-5         # central-difference step of the sigma Jacobian, in the optimiser's coordinates


@dataclass(frozen=True)
class TraceData:
    """A validated trace: sample time ``dt``, rows ``[u - u(0), 1]`` (the input and a step at 0), ``y``;
    ``free_u0``: the input before the record is fitted (else it is u(0): the record starts at rest)."""

    dt: float
    du: np.ndarray
    y: np.ndarray
    u_first: float
    n: int
    free_u0: bool = False


def _whole_samples(du: np.ndarray, delay: float, dt: float) -> tuple[np.ndarray, float]:
    """(du delayed by the k = floor(delay / dt) whole samples of the dead time, the rest delay - k dt)."""
    n = du.shape[-1]
    k = int(min(delay // dt, n)) if dt > 0 and 0 < delay < math.inf else 0
    if k == 0:
        return du, delay
    shifted = np.zeros_like(du)
    shifted[..., k:] = du[..., :n - k]
    return shifted, (max(delay - k * dt, 0.0) if k < n else 0.0)    # k = n: a record inside the dead time


def unit_response(dt: float, du: np.ndarray, delay: float, T1: float, T2: float) -> np.ndarray:
    """y of ``sopdt_model(1, delay, T1, T2, dt)`` driven by ``du`` (rows) from rest, in one ``lfilter`` call.

    With the model's documented state order [x1, (x2), u(l-1), ..., u(l-m)] the lag sees u(l-j)
    through the tap G_j (G_0 = B[:nc], G_j = A[:nc, nc+j-1]): Y = C (zI - Phi)^-1 sum_j G_j z^-j U.
    The whole samples of the dead time are a shift of ``du`` (z^-k, what the model's delay registers
    do), so the fit may try any dead time, not only the few samples the local unit's n <= 8 holds.
    """
    du, delay = _whole_samples(np.asarray(du, dtype=float), delay, dt)
    m = sopdt_model(1.0, delay, T1, T2, dt)
    nc = 2 if T2 > 0 else 1
    taps = np.hstack([m.B[:nc], m.A[:nc, nc:]])        # column j = G_j
    if nc == 1:
        return lfilter(np.concatenate([[0.0], taps[0]]), [1.0, -m.A[0, 0]], du, axis=-1)
    P = m.A[:2, :2]
    b = np.zeros(taps.shape[1] + 2)
    b[1:-1] += taps[0]                                 # ((z - p22) G_j0 + p12 G_j1) / z^2
    b[2:] += P[0, 1] * taps[1] - P[1, 1] * taps[0]
    return lfilter(b, [1.0, -np.trace(P), np.linalg.det(P)], du, axis=-1)


def physical(x, dt: float) -> tuple[float, float, float]:
    """Optimiser coordinates -> (tau, T1, T2) in seconds, T1 >= T2.

    FOPDT: x = [tau/dt, ln(T1/dt)]. SOPDT: x = [tau/dt, ln(S/dt), q] with S = T1 + T2 and
    q = 4 T1 T2 / S^2 in (0, 1], so T1,2 = S (1 +- sqrt(1 - q)) / 2: smooth through T1 = T2.
    """
    tau = float(x[0]) * dt
    if len(x) == 2:
        return tau, math.exp(x[1]) * dt, 0.0
    S, w = math.exp(x[1]) * dt, math.sqrt(max(1.0 - x[2], 0.0))
    return tau, 0.5 * S * (1.0 + w), 0.5 * S * (1.0 - w)


def jacobian_physical(x, dt: float, sigma_q: float, nlin: int) -> np.ndarray:
    """d(K, y_ss0, tau, T1, T2, tau + T1 + T2) / d(K, y_ss0, (c,) x): the delta method's map.

    dT1,2/dq = -+ S/2 dw/dq with w = sqrt(1 - q), whose slope 1/(2w) is infinite at T1 = T2:
    the larger secant of w over q +- sigma_q stands in for it (the tangent as sigma_q -> 0).
    """
    tau, T1, T2 = physical(x, dt)
    G, j = np.zeros((6, nlin + len(x))), nlin
    G[0, 0], G[1, 1], G[2, j], G[5, j] = 1.0, 1.0, dt, dt
    G[3, j + 1], G[4, j + 1], G[5, j + 1] = T1, T2, T1 + T2    # d/d ln S (or d/d ln T1 for a FOPDT)
    if len(x) == 3:
        w, sq = math.sqrt(max(1.0 - x[2], 0.0)), max(sigma_q, 1e-12)
        slope = max(math.sqrt(w * w + sq) - w, w - math.sqrt(max(w * w - sq, 0.0))) / sq
        G[3, j + 2], G[4, j + 2] = -0.5 * (T1 + T2) * slope, 0.5 * (T1 + T2) * slope
    return G


def regressors(data: TraceData, x) -> np.ndarray:
    """Columns [g, 1, (s)]: y = K g + y_ss0 (+ c s), g the unit response to u - u(0), s to a step at 0.

    With ``free_u0`` the input before the record is u0 = u(0) - c / K, and c s is its transient.
    """
    g, s = unit_response(data.dt, data.du, *physical(x, data.dt))
    return np.column_stack([g, np.ones_like(g)] + ([s] if data.free_u0 else []))


def project(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares (K, y_ss0, (c)) of y ~ X theta (variable projection of the linear parameters)."""
    return np.linalg.lstsq(X, y, rcond=None)[0]


def output_error(x, data: TraceData) -> np.ndarray:
    """The residual y - X(x) theta that ``least_squares`` minimises over x (theta projected out)."""
    X = regressors(data, x)
    return data.y - X @ project(X, data.y)


def bounds(data: TraceData, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Box of x: 0 <= tau <= 0.9 of the record, T (or S) from dt/100 to 100 records, 1e-6 <= q <= 1."""
    lo, hi = [0.0, math.log(0.01)], [0.9 * (data.n - 1), math.log(100.0 * data.n)]
    return (np.array(lo + [1e-6]), np.array(hi + [1.0])) if kind == "sopdt" else (np.array(lo), np.array(hi))


def step_start(data: TraceData) -> tuple[float, float]:
    """(tau/dt, T/dt) by the 28 %/63 % method on the largest step of u: T = 1.5 (t63 - t28), tau = t63 - T.

    The response to that step is y from the step until u next moves by at least half as much (a step
    back, as in a relay or an up-and-back test) or the record ends; its final value is the mean of
    that segment's last tenth, not of the record's (which may be back at the baseline).
    """
    jumps = np.abs(np.diff(data.du[0]))
    k = int(np.argmax(jumps)) + 1
    later = np.flatnonzero(jumps[k:] >= 0.5 * jumps[k - 1]) + k + 1
    end = int(later[0]) if later.size else data.n
    base, final = np.mean(data.y[max(0, k - 4):k + 1]), np.mean(data.y[k:end][-max(3, (end - k) // 10):])
    if final == base:
        return 0.5, max(1.0, (end - k) / 5.0)
    s = (data.y[k:end] - base) / (final - base)
    t28, t63 = crossing_time(s, 0.283), crossing_time(s, 0.632)
    T = 1.5 * (t63 - t28)
    if not (math.isfinite(T) and T > 0):
        return 0.5, max(1.0, (end - k) / 5.0)
    return max(t63 - T, 0.0), max(T, 0.5)


def start_points(data: TraceData, kind: str, starts: int, rng, seed_x=None) -> list[np.ndarray]:
    """An earlier optimum ``seed_x`` of this kind, the heuristic start, a FOPDT ``seed_x`` made an SOPDT,
    then seeded perturbations of the heuristic start."""
    tau, T = step_start(data)
    heur = np.array([0.6 * tau, math.log(T), 0.7] if kind == "sopdt" else [tau, math.log(T)])  # q = 0.7: T2 = 0.23 T1
    out = [heur]
    if seed_x is not None and len(seed_x) == len(heur):
        out.insert(0, np.array(seed_x, dtype=float))
    elif seed_x is not None:
        out.append(np.array([0.7 * seed_x[0], seed_x[1] + 0.1, 0.5]))
    out = out[:starts]
    while len(out) < starts:
        x = heur.copy()
        x[0] = (tau + 0.5) * math.exp(rng.normal(0.0, 0.6)) - 0.5
        x[1] += rng.normal(0.0, 0.7)
        if kind == "sopdt":
            x[2] = rng.uniform(0.05, 1.0)
        out.append(x)
    lo, hi = bounds(data, kind)
    return [np.clip(x, lo + 1e-9, hi - 1e-9) for x in out]


def best_fit(data: TraceData, kind: str, starts: int, rng, seed_x=None) -> np.ndarray:
    """The best ``least_squares`` optimum x over the starts."""
    runs = [least_squares(output_error, x0, args=(data,), bounds=bounds(data, kind), method="trf", max_nfev=400)
            for x0 in start_points(data, kind, starts, rng, seed_x)]
    return min(runs, key=lambda r: r.cost).x


def covariance(data: TraceData, x, theta: np.ndarray, rss: float, p: int) -> np.ndarray:
    """s^2 (J^T J)^-1 over [K, y_ss0, (c,) x], s^2 = RSS / (N - p), J by central differences (one-sided at a bound)."""
    X = regressors(data, x)
    cols = [X]
    lo, hi = bounds(data, "sopdt")
    for i in range(len(x)):
        xp, xm = x.copy(), x.copy()
        h = _FD_STEP * max(1.0, abs(x[i]))
        xp[i], xm[i] = min(x[i] + h, hi[i]), max(x[i] - h, lo[i])
        cols.append(((regressors(data, xp) - regressors(data, xm)) @ theta / (xp[i] - xm[i]))[:, None])
    J = np.hstack(cols)
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    try:
        cov = np.linalg.inv((J / scale).T @ (J / scale)) / np.outer(scale, scale)
    except np.linalg.LinAlgError:
        return np.full((len(scale), len(scale)), math.inf)
    return rss / (data.n - p) * cov


def step_sigma(data: TraceData, x, K: float, cov: np.ndarray) -> float:
    """1 sigma of the identified step response, at its worst sample over the record, as a share of |K|.

    The step response s_k = K g_k(x) (g: :func:`unit_response` to a unit step) has the delta method's
    variance J_k cov J_k^T with J_k = [g_k, 0, (0,) K dg_k/dx] over ``cov``'s [K, y_ss0, (c,) x] (central
    differences, as :func:`covariance`): the band within which the true response lies, sample by sample,
    as far as the data can tell. inf for a singular ``cov`` or K = 0.
    """
    x, n, nx = np.asarray(x, float), data.n, len(x)
    nlin = cov.shape[0] - nx
    one = np.ones(n)
    g = unit_response(data.dt, one, *physical(x, data.dt))
    J = np.zeros((n, cov.shape[0]))
    J[:, 0] = g
    lo, hi = bounds(data, "sopdt")
    for i in range(nx):
        xp, xm = x.copy(), x.copy()
        h = _FD_STEP * max(1.0, abs(x[i]))
        xp[i], xm[i] = min(x[i] + h, hi[i]), max(x[i] - h, lo[i])
        J[:, nlin + i] = K * (unit_response(data.dt, one, *physical(xp, data.dt))
                              - unit_response(data.dt, one, *physical(xm, data.dt))) / (xp[i] - xm[i])
    with np.errstate(invalid="ignore", over="ignore"):
        var = np.einsum("ij,jk,ik->i", J, cov, J)
    if K == 0 or not np.all(np.isfinite(var)):
        return math.inf
    return float(math.sqrt(max(float(var.max()), 0.0)) / abs(K))


def whiteness(r: np.ndarray) -> tuple[float, float, int]:
    """(fraction of |rho_k| < 1.96/sqrt(N) for k = 1..L, Ljung-Box p-value, L = min(20, N // 5))."""
    n, e = len(r), r - r.mean()
    L, den = max(1, min(20, n // 5)), float(e @ e)
    if den == 0:
        return 1.0, 1.0, L
    rho = np.array([float(e[:-k] @ e[k:]) / den for k in range(1, L + 1)])
    q = n * (n + 2) * float(np.sum(rho ** 2 / (n - np.arange(1, L + 1))))
    return float(np.mean(np.abs(rho) < 1.96 / math.sqrt(n))), float(chi2.sf(q, L)), L
