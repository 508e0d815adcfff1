"""The exact zero-order-hold discretisation of the plant (3.1), with a dead time of any length.

Any length up to :data:`MAX_DELAY_SAMPLES` (2000 samples): the delay registers are states of a
dense A, so a longer one is refused in one line before a matrix is built.

    W(s) = K e^(-tau s) / ((T1 s + 1)(T2 s + 1)),   T2 = 0: first order.

The dead time tau = d dt + theta (d whole samples, 0 <= theta < dt) is handled by the modified
z-transform / augmented-state method: over one sample the lag sees u(l-d-1) for theta seconds and
u(l-d) for the remaining dt - theta, so

    xc(l+1) = Phi xc(l) + Gamma0 u(l-d) + Gamma1 u(l-d-1),
    Phi = e^(Ac dt), Gamma0 = int_0^(dt-theta) e^(Ac s) ds Bc,
    Gamma1 = e^(Ac (dt-theta)) int_0^theta e^(Ac s) ds Bc,

and the delayed inputs u(l-1), ..., u(l-m) (m = d + [theta > 0]) are extra states (a shift
register). State order: [x1 (= y), x2 (if T2 > 0), u(l-1), ..., u(l-m)].

This is the plant's physics, for ``plant-sim --model`` (which never imports the supervisor) and
for the supervisor's plants (:func:`supervisor.model_file.sopdt_plant`: ``bench --plant``, the
robust check). :func:`supervisor.models.sopdt_model`, the *design* model, is the same computation
bounded by the local unit's n <= N_MAX states; a test holds the two to the same matrices.
"""
from __future__ import annotations

import math
from numbers import Real

import numpy as np
import scipy.linalg

__all__ = ["sopdt_matrices", "check_sopdt", "delay_split", "lag", "with_delay_registers", "DELAY_SNAP",
           "MAX_DELAY_SAMPLES"]

#: A dead time within this fraction of a sample of a whole number of samples is rounded to it.
DELAY_SNAP = 1e-9

#: The longest dead time, in samples, of a plant built here: its shift register makes A dense
#: (m + 2) x (m + 2), 32 MB of float64 and 4 M multiply-adds a sample at this bound.
MAX_DELAY_SAMPLES = 2000


def check_sopdt(gain, delay_s, T1_s, T2_s, dt_s) -> None:
    """``ValueError`` (one line) unless every value is a finite real, K != 0, tau >= 0, T1 > 0, T2 >= 0, dt > 0."""
    for key, v in (("gain", gain), ("delay_s", delay_s), ("T1_s", T1_s), ("T2_s", T2_s), ("dt_s", dt_s)):
        if isinstance(v, bool) or not isinstance(v, Real) or not math.isfinite(v):
            raise ValueError(f"sopdt: {key}: expected a finite number, found {v!r}")
    if gain == 0:
        raise ValueError("sopdt: gain: expected K != 0, found 0")
    if delay_s < 0 or T1_s <= 0 or T2_s < 0 or dt_s <= 0:
        raise ValueError(f"sopdt: expected delay_s >= 0, T1_s > 0, T2_s >= 0, dt_s > 0, "
                         f"found {delay_s}, {T1_s}, {T2_s}, {dt_s}")


def _zoh_integral(Ac: np.ndarray, Bc: np.ndarray, t_s: float):
    """(e^(Ac t), int_0^t e^(Ac s) ds Bc) from one block matrix exponential."""
    n = Ac.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = Ac, Bc
    with np.errstate(all="ignore"):
        E = scipy.linalg.expm(M * t_s)
    if not np.all(np.isfinite(E)):
        raise ValueError(f"sopdt: expected a finite discretisation, found overflow in e^(Ac t) for t = {t_s:g} s "
                         f"(time constants or gain too extreme: max |Ac t| = {np.max(np.abs(M)) * t_s:.3g})")
    return E[:n, :n], E[:n, n:]


def delay_split(delay_s: float, dt_s: float) -> tuple[int, float]:
    """tau = d dt + theta with 0 <= theta < dt; theta within ``DELAY_SNAP`` of 0 or dt snaps to a whole sample."""
    d = math.floor(delay_s / dt_s)
    theta = delay_s - d * dt_s
    if theta < DELAY_SNAP * dt_s:
        theta = 0.0
    elif dt_s - theta < DELAY_SNAP * dt_s:
        d, theta = d + 1, 0.0
    return d, theta


def lag(gain: float, T1_s: float, T2_s: float) -> tuple:
    """(Ac, Bc) of the continuous lag: second order with y = x1 if T2 > 0, else first order."""
    if T2_s > 0:   # x1' = (-x1 + x2)/T1, x2' = (-x2 + K u)/T2, y = x1
        return np.array([[-1.0 / T1_s, 1.0 / T1_s], [0.0, -1.0 / T2_s]]), np.array([[0.0], [gain / T2_s]])
    return np.array([[-1.0 / T1_s]]), np.array([[gain / T1_s]])   # x1' = (-x1 + K u)/T1


def with_delay_registers(Ac, Bc, dt_s: float, d: int, theta: float) -> tuple:
    """(A, B): the ZOH lag fed by u(l-d) and u(l-d-1), plus the shift register of delayed inputs."""
    nc = Ac.shape[0]
    Phi, _ = _zoh_integral(Ac, Bc, dt_s)
    Phi_rest, Gamma0 = _zoh_integral(Ac, Bc, dt_s - theta)
    m = d + (1 if theta > 0 else 0)
    A, B = np.zeros((nc + m, nc + m)), np.zeros((nc + m, 1))
    A[:nc, :nc] = Phi
    if d == 0:
        B[:nc] = Gamma0
    else:
        A[:nc, nc + d - 1:nc + d] = Gamma0           # u(l-d) is register d
    if theta > 0:
        A[:nc, nc + d:nc + d + 1] += Phi_rest @ _zoh_integral(Ac, Bc, theta)[1]   # u(l-d-1): register d+1
    if m:
        B[nc, 0] = 1.0                               # register 1 <- u(l)
        for i in range(1, m):
            A[nc + i, nc + i - 1] = 1.0              # register i+1 <- register i
    return A, B


def sopdt_matrices(gain: float, delay_s: float, T1_s: float, T2_s: float = 0.0,
                   dt_s: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the exact ZOH plant (3.1), any dead time (see the module text), C = [1, 0, ...].

    Raises
    ------
    ValueError
        A value out of range (:func:`check_sopdt`), a dead time of more than
        :data:`MAX_DELAY_SAMPLES` samples, or an overflow in the matrix exponential.
    """
    check_sopdt(gain, delay_s, T1_s, T2_s, dt_s)
    d, theta = delay_split(delay_s, dt_s)
    if d + (theta > 0) > MAX_DELAY_SAMPLES:
        raise ValueError(f"sopdt: delay_s: expected a dead time of at most {MAX_DELAY_SAMPLES} samples "
                         f"(MAX_DELAY_SAMPLES), found {delay_s:g} s = {delay_s / dt_s:.4g} samples of dt_s = {dt_s:g} s")
    Ac, Bc = lag(gain, T1_s, T2_s)
    A, B = with_delay_registers(Ac, Bc, dt_s, d, theta)
    C = np.zeros((1, A.shape[0]))
    C[0, 0] = 1.0
    return A, B, C
