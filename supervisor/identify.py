"""System identification: FOPDT / SOPDT models (3.1) fitted to a recorded trace by least squares.

The model structure is :func:`supervisor.models.sopdt_model` itself (the exact ZOH of
K e^(-tau s) / ((T1 s + 1)(T2 s + 1)), fractional dead time included), so for the
piecewise-constant u of a trace the simulated output is exact. Offsets: before the record the
plant is in steady state y_ss0 under an input u0, both fitted, so the data may start anywhere
(at rest under u(0), or with the first input applied at sample 0 as ``supervisor bench`` records it).
Method, parameterisation, uncertainties, structure choice and error cases: ``docs/identify.md``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .errors import SupervisorError
from .identify_fit import (TraceData, best_fit, bounds, covariance, jacobian_physical, output_error, physical,
                           project, regressors, step_sigma, step_start, unit_response, whiteness)
from .model_file import SOPDT_KEYS, write_sopdt_toml
from .models import Model, sopdt_model

__all__ = ["IdentifyError", "Identified", "TraceData", "prepare", "output_error", "bounds", "step_start", "identify",
           "write_toml", "KINDS", "MIN_SAMPLES", "FIT_MIN_PCT"]

KINDS = ("fopdt", "sopdt")
MIN_SAMPLES = 20        #: fewer samples than this are refused
FIT_MIN_PCT = 50.0      #: a best fit below this: no stable FOPDT/SOPDT describes the data
SLOW_MAX = 10.0         #: a fitted T1 over this many record lengths: the response does not settle
T2_NEGLIGIBLE = 0.01    #: under ``auto`` an SOPDT with T2 < this * T1 loses to the FOPDT
Q_SIGMAS = 2.0         #: ... and so does one whose second-lag weight q is within this many sigma of 0
FLAT_START = 3         #: u constant over this many first samples: the record starts at rest under u(0)
LR_U0 = 10.83          #: chi2(1) at p = 0.001: the likelihood ratio that frees u0 (a transient at the start)


class IdentifyError(SupervisorError, ValueError):
    """The trace cannot be identified; ``reason`` is one of data, excitation, response, fit."""

    def __init__(self, message: str, reason: str = "data"):
        super().__init__(message)
        self.reason = reason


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
        1 sigma of ``gain``, ``delay``, ``T1``, ``T2``, ``residence`` (tau + T1 + T2), ``y_offset``;
        ``step``: of the unit-step response at its worst sample, as a share of |gain|
        (:func:`supervisor.identify_fit.step_sigma`).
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

    def model(self) -> Model:
        """The discrete model :func:`supervisor.models.sopdt_model` (exact ZOH) of these parameters;
        :class:`~supervisor.errors.ModelError` for a dead time longer than the local unit holds."""
        return sopdt_model(self.gain, self.delay, self.T1, self.T2, self.dt)

    def predict(self, u) -> np.ndarray:
        """The model's output y_ss0 + K g(u - u0) for the input samples ``u`` (from the steady state)."""
        du = np.asarray(u, dtype=float) - self.u_offset
        return self.y_offset + self.gain * unit_response(self.dt, du, self.delay, self.T1, self.T2)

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
    tau, T1, T2 = physical(x, data.dt)
    X = regressors(data, x)
    theta = project(X, data.y)
    K, off, nlin = float(theta[0]), float(theta[1]), len(theta)
    r = data.y - X @ theta
    rss, p, n = float(r @ r), nlin + len(x), data.n
    cov = covariance(data, np.asarray(x, float), theta, rss, p)
    sigma_q = math.sqrt(max(cov[nlin + 2, nlin + 2], 0.0)) if kind == "sopdt" else 0.0     # inf if singular
    G = jacobian_physical(x, data.dt, sigma_q, nlin)
    with np.errstate(invalid="ignore"):                 # a singular J^T J: inf (not identifiable)
        var = np.diag(G @ cov @ G.T)
    sd = np.sqrt(np.where(np.isnan(var), math.inf, np.maximum(var, 0.0)))
    fit = 100.0 * (1.0 - math.sqrt(rss) / float(np.linalg.norm(data.y - data.y.mean())))
    aic = n * math.log(max(rss, 1e-300) / n) + 2 * p
    cand = {"aic": aic, "fit_pct": fit, **({"T2": T2, "q": float(x[2]), "sigma_q": sigma_q} if len(x) == 3 else {})}
    inside, lb_p, lags = whiteness(r)
    u0 = data.u_first - (float(theta[2]) / K if data.free_u0 and K else 0.0)
    return Identified(kind=kind, gain=K, delay=tau, T1=T1, T2=T2, dt=data.dt,
                      sigma={**{k: float(v) for k, v in zip(("gain", "y_offset", "delay", "T1", "T2", "residence"), sd)},
                             "step": step_sigma(data, x, K, cov)},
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
        (``docs/identify.md``, "Offsets").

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
        x = best_fit(data, kind, starts, rng, x)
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
    x = best_fit(data, kind, starts, rng)
    rest = _result(data, kind, x)
    if np.all(data.du[0, :FLAT_START] == 0.0):
        return data, x, {kind: rest}
    free_data = dataclasses.replace(data, free_u0=True)
    xf = best_fit(free_data, kind, starts, rng, x)
    free = _result(free_data, kind, xf)
    if rest.aic - free.aic + 2.0 > LR_U0:
        return free_data, xf, {kind: free}
    return data, x, {kind: rest}



def write_toml(identified: Identified, path, source: str = "") -> None:
    """Write ``kind = "sopdt"`` with gain, delay, T1, T2, dt (T2 = 0 for a FOPDT); the fit as comments.

    The file is :func:`supervisor.model_file.write_sopdt_toml`'s, read back by
    :func:`supervisor.model_file.load_toml` (so ``supervisor design --model`` takes it).
    """
    i, s = identified, identified.sigma
    comments = [f"identified by `supervisor identify`{' from ' + source if source else ''}: {i.kind}, "
                f"fit {i.fit_pct:.2f} % (NRMSE), AIC {i.aic:.2f}, {i.n_samples} samples",
                f"1 sigma: gain {s['gain']:.3g}, delay {s['delay']:.3g} s, T1 {s['T1']:.3g} s, T2 {s['T2']:.3g} s",
                f"offsets: y_ss0 = {i.y_offset!r}, u0 = {i.u_offset!r}"]
    write_sopdt_toml(path, i.gain, i.delay, i.T1, i.T2, i.dt, name=f"identified {i.kind}", comments=comments)
