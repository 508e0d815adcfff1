"""The robust check of a fixed design: closed-loop poles at the corners of the identified box.

The plant at each corner of the +-n_sigma box of (gain, delay, T1, T2) is the exact ZOH model of
(3.1) the identification fits (:func:`corner_plant`, :func:`supervisor.model_file.sopdt_plant`:
as many delayed-input states as the dead time needs). The loop is the chip's (2.14) in
velocity form with the observer (3.4) running on the *design* model, in float, without converters
or limits (:func:`closed_loop_matrix`); its eigenvalues decide. Method: ``docs/tuning.md``.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .model_file import sopdt_plant
from .models import Model

__all__ = ["Robust", "corners", "corner_plant", "closed_loop_matrix", "robust_check", "PARAMS", "MIN_FRACTION",
           "MAX_DELAY_SAMPLES"]

PARAMS = ("gain", "delay", "T1", "T2")      #: the box's axes (T2 is skipped for a FOPDT)
MIN_FRACTION = 1e-3     #: a corner's |gain| and T1 are clipped to at least this fraction of the nominal
MAX_DELAY_SAMPLES = 256     #: a corner with a longer dead time (or a non-finite value) counts as unstable


@dataclass(frozen=True)
class Robust:
    """The outcome of :func:`robust_check`.

    Attributes
    ----------
    ok : bool
        Every corner's closed-loop poles are strictly inside the unit circle.
    worst_corner : dict
        ``gain``, ``delay``, ``T1``, ``T2`` of the corner with the largest pole modulus.
    worst_margin : float
        1 - max |pole| at that corner: the worst pole's distance to the unit circle (< 0: unstable).
    disk_margin : float
        r - max |pole - alpha| of the *nominal* design (:attr:`supervisor.design.Design.disk_margin`,
        > 0). Not taken at the corners: off the nominal plant the observer's poles (3.4) no longer
        separate from the controller's, and the dead-beat ones at z = 0 (outside a disk that does
        not hold 0) split like the n-th root of the model error.
    worst_pole : complex
        The pole of largest modulus at the worst corner.
    n_sigma : float
    corners : int
        Corners checked (16 for an SOPDT, 8 for a FOPDT; 1 when n_sigma = 0).
    """

    ok: bool
    worst_corner: dict
    worst_margin: float
    disk_margin: float = math.nan
    worst_pole: complex = complex(math.nan)
    n_sigma: float = 2.0
    corners: int = 0

    def to_dict(self) -> dict:
        """JSON-able: ``ok``, ``worst_corner``, ``worst_margin`` (to the unit circle), ``disk_margin``,
        ``worst_pole`` [re, im], ``n_sigma``, ``corners``."""
        p = complex(self.worst_pole)
        return {"ok": bool(self.ok), "worst_corner": dict(self.worst_corner), "worst_margin": float(self.worst_margin),
                "margin_to": "unit circle", "disk_margin": float(self.disk_margin),
                "worst_pole": [p.real, p.imag], "n_sigma": float(self.n_sigma), "corners": int(self.corners)}


def corners(identified, n_sigma: float) -> list[dict]:
    """The corners of the box nominal +- n_sigma sigma (2^4, or 2^3 when T2 = 0), clipped to physical values.

    Clipping: delay >= 0, T2 >= 0, T1 and |gain| at least ``MIN_FRACTION`` of the nominal (the
    gain keeps its sign). A non-finite sigma (a parameter the data do not determine) gives a
    non-finite corner, which :func:`robust_check` counts as unstable.
    """
    nominal = {k: float(getattr(identified, k)) for k in PARAMS}
    axes = [k for k in PARAMS if not (k == "T2" and nominal["T2"] == 0.0)]
    out = []
    for signs in itertools.product((-1.0, 1.0), repeat=len(axes)) if n_sigma > 0 else [()]:
        c = dict(nominal)
        for k, s in zip(axes, signs):
            c[k] = nominal[k] + s * n_sigma * float(identified.sigma[k])
        out.append(_clip(c, nominal))
    return out


def _clip(c: dict, nominal: dict) -> dict:
    """delay, T2 >= 0; T1 and |gain| >= MIN_FRACTION of the nominal, the gain keeping its sign (inf, nan pass)."""
    sign, g0 = math.copysign(1.0, nominal["gain"]), abs(nominal["gain"])
    return {"gain": sign * max(sign * c["gain"], MIN_FRACTION * g0), "delay": max(c["delay"], 0.0),
            "T1": max(c["T1"], MIN_FRACTION * nominal["T1"]), "T2": max(c["T2"], 0.0)}


def _buildable(c: dict, dt: float) -> bool:
    """Finite values and a dead time of at most ``MAX_DELAY_SAMPLES`` samples."""
    return all(math.isfinite(v) for v in c.values()) and c["delay"] <= MAX_DELAY_SAMPLES * dt


def corner_plant(gain: float, delay: float, T1: float, T2: float, dt: float) -> Model:
    """A corner's exact ZOH plant (3.1), any dead time: :func:`supervisor.model_file.sopdt_plant`."""
    return sopdt_plant(gain, delay, T1, T2, dt)


def closed_loop_matrix(plant: Model, model: Model, K, f) -> np.ndarray:
    """M with s(l+1) = M s(l), s(l) = [x_plant(l), xhat(l-1), u(l-1)], set-point 0.

    The controller is the chip's: x0 = A xhat(l-1) + B u(l-1), xhat(l) = x0 + f (y(l) - C x0)
    (3.4) on the design ``model``; u(l) = u(l-1) - K1 y(l) - K[1:] (xhat(l) - xhat(l-1)) (2.14);
    the plant x(l+1) = Ap x(l) + Bp u(l). With plant = model its eigenvalues are those of
    Abar - Bbar K and of the observer, (I - f C) A (the separation principle).
    """
    A, B, C = model.A, model.B, model.C
    K = np.asarray(K, dtype=float).reshape(-1)
    f = np.asarray(f, dtype=float).reshape(-1, 1)
    k1, Kx = K[0], K[1:].reshape(1, -1)
    G = np.eye(model.n) - f @ C
    xh = np.hstack([f @ plant.C, G @ A, G @ B])                          # xhat(l) row block
    prev = np.hstack([np.zeros((model.n, plant.n)), np.eye(model.n), np.zeros((model.n, 1))])
    u = np.hstack([-k1 * plant.C, np.zeros((1, model.n)), np.ones((1, 1))]) - Kx @ (xh - prev)
    xp = np.hstack([plant.A, np.zeros((plant.n, model.n + 1))]) + plant.B @ u
    return np.vstack([xp, xh, u])


def robust_check(result, identified, n_sigma: float = 2.0) -> Robust:
    """Check ``result``'s float design (K, f, model) at every corner of the +-n_sigma box.

    Parameters
    ----------
    result : supervisor.pipeline.Result
        The design (its ``design.K``, ``f``, ``model``, disk).
    identified : supervisor.identify.Identified
        Nominal parameters and ``sigma``.
    n_sigma : float

    Returns
    -------
    Robust
        ``ok`` when 1 - max |pole| > 0 at every corner.
    """
    worst = None
    box = corners(identified, n_sigma)
    for c in box:
        poles = np.array([complex(math.inf)])              # a corner too extreme to build: unstable
        if _buildable(c, float(identified.dt)):
            try:
                plant = corner_plant(c["gain"], c["delay"], c["T1"], c["T2"], float(identified.dt))
                poles = np.linalg.eigvals(closed_loop_matrix(plant, result.model, result.design.K, result.f))
            except (ValueError, np.linalg.LinAlgError):    # ModelError: e.g. overflow in e^(Ac t)
                pass
        p = complex(poles[int(np.argmax(np.abs(poles)))])
        if worst is None or abs(p) > abs(worst[1]):
            worst = (c, p)
    c, p = worst
    margin = 1.0 - abs(p)
    return Robust(ok=bool(margin > 0.0), worst_corner=c, worst_margin=float(margin),
                  disk_margin=result.design.disk_margin,
                  worst_pole=p, n_sigma=float(n_sigma), corners=len(box))
