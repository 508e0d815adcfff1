"""System identification: FOPDT / SOPDT models (3.1) fitted to a recorded trace by least squares.

The model structure is :func:`supervisor.models.sopdt_model` itself (the exact ZOH of
K e^(-tau s) / ((T1 s + 1)(T2 s + 1)), fractional dead time included), so for the
piecewise-constant u of a trace the simulated output is exact. Offsets: before the record the
plant is in steady state y_ss0 under an input u0, both fitted, so the data may start anywhere
(at rest under u(0), or with the first input applied at sample 0 as ``bench`` records it).
Method, parameterisation, uncertainties, structure choice and error cases: ``docs/identify.md``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter
from scipy.stats import chi2

from .errors import ModelError, SupervisorError
from .model_file import _toml_number
from .models import Model, sopdt_model
from .simulate import _crossing_time

__all__ = ["IdentifyError", "Identified", "TraceData", "prepare", "output_error", "bounds", "step_start", "identify",
           "write_toml", "model_from_sopdt_toml", "KINDS", "MIN_SAMPLES", "FIT_MIN_PCT"]

KINDS = ("fopdt", "sopdt")
MIN_SAMPLES = 20        #: fewer samples than this are refused
FIT_MIN_PCT = 50.0      #: a best fit below this: no stable FOPDT/SOPDT describes the data
SLOW_MAX = 10.0         #: a fitted T1 over this many record lengths: the response does not settle
T2_NEGLIGIBLE = 0.01    #: under ``auto`` an SOPDT with T2 < this * T1 loses to the FOPDT
Q_SIGMAS = 2.0         #: ... and so does one whose second-lag weight q is within this many sigma of 0
FLAT_START = 3         #: u constant over this many first samples: the record starts at rest under u(0)
LR_U0 = 10.83          #: chi2(1) at p = 0.001: the likelihood ratio that frees u0 (a transient at the start)
SOPDT_KEYS = ("gain", "delay", "T1", "T2", "dt")
_FD_STEP = 1e-5         # central-difference step of the sigma Jacobian, in the optimiser's coordinates


class IdentifyError(SupervisorError, ValueError):
    """The trace cannot be identified; ``reason`` is one of data, excitation, response, fit."""

    def __init__(self, message: str, reason: str = "data"):
        super().__init__(message)
        self.reason = reason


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


def _sample_time(t_or_dt, n: int) -> float:
    t = np.asarray(t_or_dt, dtype=float)
    if t.ndim == 0:
        dt = float(t)
    elif t.shape != (n,):
        raise IdentifyError(f"identify: expected one time per sample ({n}), found {t.size}")
    else:
        steps = np.diff(t)
        dt = float((t[-1] - t[0]) / (n - 1))
        if not (np.all(np.isfinite(steps)) and np.allclose(steps, dt, rtol=1e-3, atol=0.0)):
            raise IdentifyError(f"identify: expected uniformly spaced times, found steps "
                                f"{np.min(steps):g} to {np.max(steps):g} s")
    if not (math.isfinite(dt) and dt > 0):
        raise IdentifyError(f"identify: expected a finite sample time dt > 0, found {dt!r}")
    return dt


def prepare(t_or_dt, u, y) -> TraceData:
    """Validate (t or dt, u, y) into :class:`TraceData`; :class:`IdentifyError` on bad data."""
    u, y = np.asarray(u, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    if len(u) != len(y):
        raise IdentifyError(f"identify: expected u and y of equal length, found {len(u)} and {len(y)}")
    if len(y) < MIN_SAMPLES:
        raise IdentifyError(f"identify: expected at least {MIN_SAMPLES} samples, found {len(y)}")
    dt = _sample_time(t_or_dt, len(y))
    for key, arr in (("u", u), ("y", y)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise IdentifyError(f"identify: {key}: expected finite numbers, found {arr[bad[0]]} at sample {bad[0]}")
    if np.ptp(u) == 0:
        raise IdentifyError(f"identify: u: expected an input that moves (excitation), found u = {u[0]:g} "
                            "at every sample", "excitation")
    if np.ptp(y) == 0:
        raise IdentifyError(f"identify: y: expected a response to u, found y = {y[0]:g} at every sample",
                            "response")
    return TraceData(dt=dt, du=np.vstack([u - u[0], np.ones_like(u)]), y=y, u_first=float(u[0]), n=len(y))


def _unit_response(dt: float, du: np.ndarray, delay: float, T1: float, T2: float) -> np.ndarray:
    """y of ``sopdt_model(1, delay, T1, T2, dt)`` driven by ``du`` (rows) from rest, in one ``lfilter`` call.

    With the model's documented state order [x1, (x2), u(l-1), ..., u(l-m)] the lag sees u(l-j)
    through the tap G_j (G_0 = B[:nc], G_j = A[:nc, nc+j-1]): Y = C (zI - Phi)^-1 sum_j G_j z^-j U.
    """
    m = sopdt_model(1.0, delay, T1, T2, dt, max_states=du.shape[-1] + 4)   # the fit explores beyond the chip's n
    nc = 2 if T2 > 0 else 1
    taps = np.hstack([m.B[:nc], m.A[:nc, nc:]])        # column j = G_j
    if nc == 1:
        return lfilter(np.concatenate([[0.0], taps[0]]), [1.0, -m.A[0, 0]], du, axis=-1)
    P = m.A[:2, :2]
    b = np.zeros(taps.shape[1] + 2)
    b[1:-1] += taps[0]                                 # ((z - p22) G_j0 + p12 G_j1) / z^2
    b[2:] += P[0, 1] * taps[1] - P[1, 1] * taps[0]
    return lfilter(b, [1.0, -np.trace(P), np.linalg.det(P)], du, axis=-1)


def _physical(x, dt: float) -> tuple[float, float, float]:
    """Optimiser coordinates -> (tau, T1, T2) in seconds, T1 >= T2.

    FOPDT: x = [tau/dt, ln(T1/dt)]. SOPDT: x = [tau/dt, ln(S/dt), q] with S = T1 + T2 and
    q = 4 T1 T2 / S^2 in (0, 1], so T1,2 = S (1 +- sqrt(1 - q)) / 2: smooth through T1 = T2.
    """
    tau = float(x[0]) * dt
    if len(x) == 2:
        return tau, math.exp(x[1]) * dt, 0.0
    S, w = math.exp(x[1]) * dt, math.sqrt(max(1.0 - x[2], 0.0))
    return tau, 0.5 * S * (1.0 + w), 0.5 * S * (1.0 - w)


def _jacobian_physical(x, dt: float, sigma_q: float, nlin: int) -> np.ndarray:
    """d(K, y_ss0, tau, T1, T2, tau + T1 + T2) / d(K, y_ss0, (c,) x): the delta method's map.

    dT1,2/dq = -+ S/2 dw/dq with w = sqrt(1 - q), whose slope 1/(2w) is infinite at T1 = T2:
    the larger secant of w over q +- sigma_q stands in for it (the tangent as sigma_q -> 0).
    """
    tau, T1, T2 = _physical(x, dt)
    G, j = np.zeros((6, nlin + len(x))), nlin
    G[0, 0], G[1, 1], G[2, j], G[5, j] = 1.0, 1.0, dt, dt
    G[3, j + 1], G[4, j + 1], G[5, j + 1] = T1, T2, T1 + T2    # d/d ln S (or d/d ln T1 for a FOPDT)
    if len(x) == 3:
        w, sq = math.sqrt(max(1.0 - x[2], 0.0)), max(sigma_q, 1e-12)
        slope = max(math.sqrt(w * w + sq) - w, w - math.sqrt(max(w * w - sq, 0.0))) / sq
        G[3, j + 2], G[4, j + 2] = -0.5 * (T1 + T2) * slope, 0.5 * (T1 + T2) * slope
    return G


def _regressors(data: TraceData, x) -> np.ndarray:
    """Columns [g, 1, (s)]: y = K g + y_ss0 (+ c s), g the unit response to u - u(0), s to a step at 0.

    With ``free_u0`` the input before the record is u0 = u(0) - c / K, and c s is its transient.
    """
    g, s = _unit_response(data.dt, data.du, *_physical(x, data.dt))
    return np.column_stack([g, np.ones_like(g)] + ([s] if data.free_u0 else []))


def _project(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares (K, y_ss0, (c)) of y ~ X theta (variable projection of the linear parameters)."""
    return np.linalg.lstsq(X, y, rcond=None)[0]


def output_error(x, data: TraceData) -> np.ndarray:
    """The residual y - X(x) theta that ``least_squares`` minimises over x (theta projected out)."""
    X = _regressors(data, x)
    return data.y - X @ _project(X, data.y)


def bounds(data: TraceData, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Box of x: 0 <= tau <= 0.9 of the record, T (or S) from dt/100 to 100 records, 1e-6 <= q <= 1."""
    lo, hi = [0.0, math.log(0.01)], [0.9 * (data.n - 1), math.log(100.0 * data.n)]
    return (np.array(lo + [1e-6]), np.array(hi + [1.0])) if kind == "sopdt" else (np.array(lo), np.array(hi))


def step_start(data: TraceData) -> tuple[float, float]:
    """(tau/dt, T/dt) by the 28 %/63 % method on the largest step of u: T = 1.5 (t63 - t28), tau = t63 - T."""
    k = int(np.argmax(np.abs(np.diff(data.du[0])))) + 1
    base, final = np.mean(data.y[max(0, k - 4):k + 1]), np.mean(data.y[-max(3, data.n // 10):])
    if final == base:
        return 0.5, max(1.0, (data.n - k) / 5.0)
    s = (data.y[k:] - base) / (final - base)
    t28, t63 = _crossing_time(s, 0.283), _crossing_time(s, 0.632)
    T = 1.5 * (t63 - t28)
    if not (math.isfinite(T) and T > 0):
        return 0.5, max(1.0, (data.n - k) / 5.0)
    return max(t63 - T, 0.0), max(T, 0.5)


def _starts(data: TraceData, kind: str, starts: int, rng, seed_x=None) -> list[np.ndarray]:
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


def _fit(data: TraceData, kind: str, starts: int, rng, seed_x=None) -> np.ndarray:
    """The best ``least_squares`` optimum x over the starts."""
    runs = [least_squares(output_error, x0, args=(data,), bounds=bounds(data, kind), method="trf", max_nfev=400)
            for x0 in _starts(data, kind, starts, rng, seed_x)]
    return min(runs, key=lambda r: r.cost).x


def _covariance(data: TraceData, x, theta: np.ndarray, rss: float, p: int) -> np.ndarray:
    """s^2 (J^T J)^-1 over [K, y_ss0, (c,) x], s^2 = RSS / (N - p), J by central differences (one-sided at a bound)."""
    X = _regressors(data, x)
    cols = [X]
    lo, hi = bounds(data, "sopdt")
    for i in range(len(x)):
        xp, xm = x.copy(), x.copy()
        h = _FD_STEP * max(1.0, abs(x[i]))
        xp[i], xm[i] = min(x[i] + h, hi[i]), max(x[i] - h, lo[i])
        cols.append(((_regressors(data, xp) - _regressors(data, xm)) @ theta / (xp[i] - xm[i]))[:, None])
    J = np.hstack(cols)
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    try:
        cov = np.linalg.inv((J / scale).T @ (J / scale)) / np.outer(scale, scale)
    except np.linalg.LinAlgError:
        return np.full((len(scale), len(scale)), math.inf)
    return rss / (data.n - p) * cov


def _whiteness(r: np.ndarray) -> tuple[float, float, int]:
    """(fraction of |rho_k| < 1.96/sqrt(N) for k = 1..L, Ljung-Box p-value, L = min(20, N // 5))."""
    n, e = len(r), r - r.mean()
    L, den = max(1, min(20, n // 5)), float(e @ e)
    if den == 0:
        return 1.0, 1.0, L
    rho = np.array([float(e[:-k] @ e[k:]) / den for k in range(1, L + 1)])
    q = n * (n + 2) * float(np.sum(rho ** 2 / (n - np.arange(1, L + 1))))
    return float(np.mean(np.abs(rho) < 1.96 / math.sqrt(n))), float(chi2.sf(q, L)), L


@dataclass(frozen=True)
class Identified:
    """An identified FOPDT (``T2 = 0``) or SOPDT model (3.1) with its fit statistics.

    Attributes
    ----------
    kind : str
        ``"fopdt"`` or ``"sopdt"``.
    gain, delay, T1, T2, dt : float
        K, tau (s), T1 >= T2 (s; T2 = 0 for a FOPDT), sample time (s).
    sigma : dict
        1 sigma of ``gain``, ``delay``, ``T1``, ``T2``, ``residence`` (tau + T1 + T2), ``y_offset``.
    fit_pct, aic : float
        NRMSE fit 100 (1 - ||y - yhat|| / ||y - mean(y)||); N ln(RSS / N) + 2 p (p = 4 or 5, + 1 if u0 fitted).
    whiteness, ljung_box_p : float
        Fraction of residual autocorrelations at lags 1..``whiteness_lags`` inside +-1.96/sqrt(N);
        the Ljung-Box p-value of the same lags.
    y_offset, u_offset, u0_fitted : float, float, bool
        The steady state (y_ss0, u0) before the record: y = y_ss0 + K g(u - u0); y_ss0 is fitted,
        u0 = u(0) unless ``u0_fitted`` (the record starts in a transient, see :func:`identify`).
    candidates : dict
        Per structure fitted: ``aic``, ``fit_pct`` (and ``T2``, ``q``, ``sigma_q`` for the SOPDT).
    """

    kind: str
    gain: float
    delay: float
    T1: float
    T2: float
    dt: float
    sigma: dict
    fit_pct: float
    aic: float
    whiteness: float
    ljung_box_p: float
    whiteness_lags: int
    n_samples: int
    y_offset: float
    u_offset: float
    u0_fitted: bool = False
    candidates: dict = field(default_factory=dict)

    def model(self, max_states: int | None = None) -> Model:
        """The discrete model :func:`supervisor.models.sopdt_model` (exact ZOH) of these parameters.

        ``max_states`` None: as many delay states as the record could show (a design then checks
        the local unit's n <= N_MAX); an integer: at most that many.
        """
        return sopdt_model(self.gain, self.delay, self.T1, self.T2, self.dt,
                           max_states=self.n_samples + 4 if max_states is None else max_states)

    def predict(self, u) -> np.ndarray:
        """The model's output y_ss0 + K g(u - u0) for the input samples ``u`` (from the steady state)."""
        du = np.asarray(u, dtype=float) - self.u_offset
        return self.y_offset + self.gain * _unit_response(self.dt, du, self.delay, self.T1, self.T2)

    def to_dict(self) -> dict:
        """JSON-able: ``model`` {kind, gain, delay, T1, T2, dt}, ``fit_pct``, ``sigma`` and the statistics."""
        return {"model": {"kind": self.kind, **{k: getattr(self, k) for k in SOPDT_KEYS}},
                "fit_pct": self.fit_pct, "sigma": dict(self.sigma), "aic": self.aic,
                "whiteness": {"inside_pct": 100.0 * self.whiteness, "lags": self.whiteness_lags,
                              "ljung_box_p": self.ljung_box_p},
                "n_samples": self.n_samples,
                "offsets": {"y": self.y_offset, "u": self.u_offset, "u_fitted": self.u0_fitted},
                "candidates": dict(self.candidates)}


def _result(data: TraceData, kind: str, x) -> Identified:
    """Statistics and 1 sigma of the optimum x, mapped to (K, tau, T1, T2) by the delta method."""
    tau, T1, T2 = _physical(x, data.dt)
    X = _regressors(data, x)
    theta = _project(X, data.y)
    K, off, nlin = float(theta[0]), float(theta[1]), len(theta)
    r = data.y - X @ theta
    rss, p, n = float(r @ r), nlin + len(x), data.n
    cov = _covariance(data, np.asarray(x, float), theta, rss, p)
    sigma_q = math.sqrt(max(cov[nlin + 2, nlin + 2], 0.0)) if kind == "sopdt" else 0.0     # inf if singular
    G = _jacobian_physical(x, data.dt, sigma_q, nlin)
    with np.errstate(invalid="ignore"):                 # a singular J^T J: inf (not identifiable)
        var = np.diag(G @ cov @ G.T)
    sd = np.sqrt(np.where(np.isnan(var), math.inf, np.maximum(var, 0.0)))
    fit = 100.0 * (1.0 - math.sqrt(rss) / float(np.linalg.norm(data.y - data.y.mean())))
    aic = n * math.log(max(rss, 1e-300) / n) + 2 * p
    cand = {"aic": aic, "fit_pct": fit, **({"T2": T2, "q": float(x[2]), "sigma_q": sigma_q} if len(x) == 3 else {})}
    inside, lb_p, lags = _whiteness(r)
    u0 = data.u_first - (float(theta[2]) / K if data.free_u0 and K else 0.0)
    return Identified(kind=kind, gain=K, delay=tau, T1=T1, T2=T2, dt=data.dt,
                      sigma={k: float(v) for k, v in zip(("gain", "y_offset", "delay", "T1", "T2", "residence"), sd)},
                      fit_pct=fit, aic=aic, whiteness=inside, ljung_box_p=lb_p, whiteness_lags=lags, n_samples=n,
                      y_offset=off, u_offset=u0, u0_fitted=data.free_u0, candidates={kind: cand})


def _negligible_T2(s: Identified) -> bool:
    """T2 < 1 % of T1, or the second lag's weight q = 4 T1 T2 / (T1 + T2)^2 within 2 sigma of 0."""
    c = s.candidates["sopdt"]
    return s.T2 < T2_NEGLIGIBLE * s.T1 or c["q"] < Q_SIGMAS * c["sigma_q"]


def _check(best: Identified) -> Identified:
    """The error cases after the fit: no response, no settling, a poor fit (``docs/identify.md``)."""
    dead, record_s = not abs(best.gain) >= 3.0 * best.sigma["gain"], best.n_samples * best.dt
    if dead and best.fit_pct < FIT_MIN_PCT:
        raise IdentifyError(f"identify: expected a response to u, found none: gain {best.gain:.4g} is within "
                            f"3 sigma ({3 * best.sigma['gain']:.3g}) of 0 and the fit is {best.fit_pct:.1f} % "
                            "(a dead plant?)", "response")
    if best.T1 > SLOW_MAX * record_s:
        raise IdentifyError(f"identify: expected a response that settles, found a lag T1 = {best.T1:.4g} s "
                            f"> {SLOW_MAX:g} x the {record_s:g} s record (integrating or diverging?)", "fit")
    if best.fit_pct < FIT_MIN_PCT:
        raise IdentifyError(f"identify: expected a stable FOPDT/SOPDT to fit at least {FIT_MIN_PCT:g} %, "
                            f"found {best.fit_pct:.1f} % (unstable, oscillating or not a lag plant?)", "fit")
    if dead:
        raise IdentifyError(f"identify: expected a gain distinguishable from 0, found {best.gain:.4g} "
                            f"+- {best.sigma['gain']:.3g}", "response")
    return best


def identify(t_or_dt, u, y, structure: str = "auto", starts: int = 4, seed: int = 0) -> Identified:
    """Fit FOPDT and/or SOPDT models (3.1) to a trace by least squares on the exact ZOH model.

    Parameters
    ----------
    t_or_dt : float or array_like
        The sample time dt in seconds, or the sample instants (uniformly spaced).
    u, y : array_like
        Input (held over each sample) and output (sampled at the instants), equal lengths.
    structure : {"auto", "fopdt", "sopdt"}
        ``auto`` fits both and takes the smaller AIC, unless the SOPDT's T2 is negligible
        (T2 < 1 % of T1, or its weight q within 2 sigma of 0): then the FOPDT wins.
    starts : int
        Optimiser starts per structure: the 28 %/63 % step heuristic, then seeded perturbations.
    seed : int
        Seed of the perturbations.

    Returns
    -------
    Identified
        The chosen model; y_ss0 is always fitted, u0 only when the record starts in a transient
        (see :func:`_offsets`).

    Raises
    ------
    IdentifyError
        Too few samples, non-finite data, uneven times, constant u, no response, a response
        that does not settle, or a fit below ``FIT_MIN_PCT``.
    """
    if structure not in KINDS + ("auto",):
        raise IdentifyError(f"identify: structure: expected one of fopdt, sopdt, auto, found {structure!r}")
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise IdentifyError(f"identify: starts: expected an integer >= 1, found {starts!r}")
    data, rng = prepare(t_or_dt, u, y), np.random.default_rng(seed)
    kinds = KINDS if structure == "auto" else (structure,)
    data, x, fits = _offsets(data, kinds[0], starts, rng)
    for kind in kinds[1:]:
        x = _fit(data, kind, starts, rng, x)
        fits[kind] = _result(data, kind, x)
    best = fits[structure] if structure != "auto" else (
        fits["sopdt"] if fits["sopdt"].aic < fits["fopdt"].aic and not _negligible_T2(fits["sopdt"])
        else fits["fopdt"])
    return _check(dataclasses.replace(best, candidates={k: v.candidates[k] for k, v in fits.items()}))


def _offsets(data: TraceData, kind: str, starts: int, rng):
    """Fit ``kind`` at rest under u(0). If u moves within the first ``FLAT_START`` samples (a record
    that starts in a transient, like a bench trace), fit again with u0 free and keep that only if the
    likelihood ratio N ln(RSS_rest / RSS_free) exceeds ``LR_U0``. After a flat start u0 stays u(0):
    a step of the unseen input at sample 0, delayed, would mimic the recorded step."""
    x = _fit(data, kind, starts, rng)
    rest = _result(data, kind, x)
    if np.all(data.du[0, :FLAT_START] == 0.0):
        return data, x, {kind: rest}
    free_data = dataclasses.replace(data, free_u0=True)
    xf = _fit(free_data, kind, starts, rng, x)
    free = _result(free_data, kind, xf)
    if rest.aic - free.aic + 2.0 > LR_U0:
        return free_data, xf, {kind: free}
    return data, x, {kind: rest}


def write_toml(identified: Identified, path, source: str = "") -> None:
    """Write ``kind = "sopdt"`` with gain, delay, T1, T2, dt (T2 = 0 for a FOPDT); the fit as comments."""
    i, s = identified, identified.sigma
    lines = [f"# identified by `supervisor identify`{' from ' + source if source else ''}: {i.kind}, "
             f"fit {i.fit_pct:.2f} % (NRMSE), AIC {i.aic:.2f}, {i.n_samples} samples",
             f"# 1 sigma: gain {s['gain']:.3g}, delay {s['delay']:.3g} s, T1 {s['T1']:.3g} s, T2 {s['T2']:.3g} s",
             f"# offsets: y_ss0 = {i.y_offset!r}, u0 = {i.u_offset!r}", 'kind = "sopdt"',
             f'name = "identified {i.kind}"'] + [f"{k} = {float(getattr(i, k))!r}" for k in SOPDT_KEYS]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


def model_from_sopdt_toml(doc: dict, source: str) -> Model:
    """The :func:`sopdt_model` of a parsed TOML ``doc``: ``kind = "sopdt"``, gain, delay, T1, T2, dt, name (optional).

    Raises
    ------
    ModelError
        One line naming ``source`` and the key: wrong kind, a missing or unknown key, a value that
        is not a number, or out of range (gain != 0, delay >= 0, T1 > 0, T2 >= 0, dt > 0).
    """
    if doc.get("kind") != "sopdt":
        raise ModelError(f"{source}: kind: expected \"sopdt\", found {doc.get('kind')!r}")
    missing = [k for k in SOPDT_KEYS if k not in doc]
    extra = sorted(set(doc) - set(SOPDT_KEYS) - {"kind", "name"})
    if missing or extra:
        raise ModelError(f"{source}: expected keys kind, {', '.join(SOPDT_KEYS)} (and name), found "
                         + (f"no {missing[0]!r}" if missing else f"unknown key {extra[0]!r}"))
    values = [_toml_number(doc[k], k, source) for k in SOPDT_KEYS]
    name = doc.get("name", source)
    if not isinstance(name, str):
        raise ModelError(f"{source}: name: expected a string, found {name!r}")
    try:
        model = sopdt_model(*values)
    except ModelError as exc:
        raise ModelError(f"{source}: {exc}") from None
    return dataclasses.replace(model, name=name, note=f"loaded from {source}: {model.note}")
