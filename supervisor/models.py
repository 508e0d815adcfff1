"""Discrete SISO plant models (1.1): x(l+1) = A x(l) + B u(l), y(l) = C x(l).

* :func:`paper_model` -- the model (3.2) exactly as the paper prints it;
* :func:`sopdt_model` -- the exact zero-order-hold (ZOH) discretisation of the
  plant (3.1), K e^(-tau s) / ((T1 s + 1)(T2 s + 1)), with as many samples of dead time
  as the local unit's N_MAX states hold;
* :func:`supervisor.model_file.load_toml` -- a model from a TOML file.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Real

import numpy as np

from contract.gainset import N_MAX
from plant_sim import zoh

from .errors import ModelError

__all__ = ["Model", "check_model", "paper_model", "is_paper_model", "sopdt_model", "dc_gain"]

#: A dead time within this fraction of a sample of a whole number of samples is rounded to it.
DELAY_SNAP = zoh.DELAY_SNAP


def _as_matrix(value, key: str, source: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"{source}: {key}: expected numbers, found {value!r}") from None
    if arr.dtype == object:
        raise ModelError(f"{source}: {key}: expected numbers, found {value!r}")
    return arr


def check_model(A, B, C, dt_s, source: str = "model"):
    """Validate and normalise a SISO model (1.1).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, 1) or (n,)
        The single input column.
    C : array_like, shape (1, n) or (n,)
        The single output row.
    dt_s : float
        Sample time in seconds, finite and > 0.
    source : str
        Where the model came from (a file name); starts every error message.

    Returns
    -------
    A, B, C, dt_s : ndarray (n, n), ndarray (n, 1), ndarray (1, n), float

    Raises
    ------
    ModelError
        Naming the culprit, e.g. ``"m.toml: B: expected shape (3, 1) (one input), found (3, 2)"``.
    """
    A = _as_matrix(A, "A", source)
    B = _as_matrix(B, "B", source)
    C = _as_matrix(C, "C", source)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise ModelError(f"{source}: A: expected a square matrix (n, n), found shape {A.shape}")
    n = A.shape[0]
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    if B.shape != (n, 1):
        raise ModelError(f"{source}: B: expected shape ({n}, 1) (one input), found {B.shape}")
    if C.ndim == 1:
        C = C.reshape(1, -1)
    if C.shape != (1, n):
        raise ModelError(f"{source}: C: expected shape (1, {n}) (one output), found {C.shape}")
    for key, arr in (("A", A), ("B", B), ("C", C)):
        if not np.all(np.isfinite(arr)):
            raise ModelError(f"{source}: {key}: expected finite numbers, found {arr.tolist()}")
    if isinstance(dt_s, bool) or not isinstance(dt_s, Real) or not math.isfinite(dt_s) or dt_s <= 0:
        raise ModelError(f"{source}: dt: expected a finite number of seconds > 0, found {dt_s!r}")
    return A, B, C, float(dt_s)


@dataclass(frozen=True, eq=False)
class Model:
    """A discrete SISO plant (1.1), validated on construction (arrays become read-only).

    Attributes
    ----------
    A : ndarray (n, n)
    B : ndarray (n, 1)
    C : ndarray (1, n)
    dt_s : float
        Sample time, seconds.
    name, note : str
        A short label and a free-text remark (provenance, caveats).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt_s: float
    name: str = "model"
    note: str = field(default="")

    def __post_init__(self):
        A, B, C, dt_s = check_model(self.A, self.B, self.C, self.dt_s, self.name)
        for key, arr in (("A", A), ("B", B), ("C", C)):
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)
        object.__setattr__(self, "dt_s", dt_s)

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    def as_dict(self) -> dict:
        """JSON-able dict in the :func:`supervisor.model_file.load_toml` layout: A rows, B column and C row as flat lists, dt."""
        return {"A": self.A.tolist(), "B": self.B[:, 0].tolist(), "C": self.C[0].tolist(), "dt": self.dt_s}


def dc_gain(model: Model) -> float:
    """Static gain C (I - A)^-1 B of the discrete model (condition 3 of section 2 needs it != 0)."""
    try:
        return float((model.C @ np.linalg.solve(np.eye(model.n) - model.A, model.B))[0, 0])
    except np.linalg.LinAlgError:
        raise ModelError(f"{model.name}: DC gain: expected I - A invertible, found a pole at z = 1") from None


def paper_model() -> Model:
    """The discrete model (3.2) exactly as printed in the paper (dt = 1 s).

    A = [[0, 1, 0], [0, 0, 1], [0, 0, 0.632]], b = [0.968, 0.264, 0.235]^T, c = (1 0 0).
    This is *not* the ZOH model of (3.1): its eigenvalues are 0, 0, 0.632 and its
    DC gain is 1.8706 (see :func:`sopdt_model` for the exact discretisation).
    """
    return Model(
        A=np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.632]]),
        B=np.array([[0.968], [0.264], [0.235]]),
        C=np.array([[1.0, 0.0, 0.0]]),
        dt_s=1.0,
        name="paper (3.2)",
        note="the paper's model (3.2) as printed; NOT the ZOH model of (3.1): "
             "eigenvalues 0, 0, 0.632, DC gain 1.8706 (the ZOH model has DC gain 1)",
    )


def is_paper_model(model: Model) -> bool:
    """True for the paper's model (3.2) itself: a name starting with "paper", n = 3, its A and C."""
    ref = paper_model()
    return (model.name.startswith("paper") and model.n == ref.n
            and np.allclose(model.A, ref.A, rtol=0, atol=1e-12) and np.allclose(model.C, ref.C, rtol=0, atol=1e-12))


def _delay_samples(delay_s: float, dt_s: float, m_max: int) -> tuple[int, float]:
    """tau = d dt + theta (0 <= theta < dt), refused before anything is built if d + [theta > 0] > m_max."""
    samples = delay_s / dt_s
    too_long = ModelError(f"sopdt: delay_s: expected a dead time of at most {m_max} samples of dt_s = {dt_s:g} s "
                          f"(the local unit holds n <= {N_MAX} states), found {delay_s:g} s = {samples:.4g} samples")
    if not samples <= m_max + 1:            # also inf
        raise too_long
    d = math.floor(samples)
    theta = delay_s - d * dt_s
    if theta < DELAY_SNAP * dt_s:
        theta = 0.0
    elif dt_s - theta < DELAY_SNAP * dt_s:
        d, theta = d + 1, 0.0
    if d + (1 if theta > 0 else 0) > m_max:
        raise too_long
    return d, theta


def sopdt_model(gain: float, delay_s: float, T1_s: float, T2_s: float = 0.0, dt_s: float = 1.0) -> Model:
    """Exact ZOH discretisation of (3.1): W(s) = K e^(-tau s) / ((T1 s + 1)(T2 s + 1)).

    ``T2_s = 0`` gives first order plus dead time; ``T1_s == T2_s`` is allowed.
    The dead time tau = d dt + theta (d whole samples, 0 <= theta < dt) is handled by
    the modified z-transform / augmented-state method: over one sample the lag sees
    u(l-d-1) for theta seconds and u(l-d) for the remaining dt - theta, so

        xc(l+1) = Phi xc(l) + Gamma0 u(l-d) + Gamma1 u(l-d-1),
        Phi = e^(Ac dt), Gamma0 = int_0^(dt-theta) e^(Ac s) ds Bc,
        Gamma1 = e^(Ac (dt-theta)) int_0^theta e^(Ac s) ds Bc,

    and the delayed inputs u(l-1), ..., u(l-m) (m = d + [theta > 0]) are extra states
    (a shift register, eigenvalues 0). State order: [x1 (= y), x2 (if T2 > 0), u(l-1), ..., u(l-m)].

    Parameters
    ----------
    gain : float
        Static gain K (nonzero).
    delay_s : float
        Dead time tau >= 0, seconds.
    T1_s, T2_s : float
        Time constants, seconds; T1 > 0, T2 >= 0.
    dt_s : float
        Sample time, seconds.

    Raises
    ------
    ModelError
        A value that is not finite or out of range, or a dead time of more samples than
        the local unit's n <= N_MAX states can hold (checked before any matrix is built).
    """
    try:                                   # the plant's own checks and discretisation: one source for both
        zoh.check_sopdt(gain, delay_s, T1_s, T2_s, dt_s)
    except ValueError as exc:
        raise ModelError(str(exc)) from None
    Ac, Bc = zoh.lag(gain, T1_s, T2_s)
    d, theta = _delay_samples(delay_s, dt_s, N_MAX - Ac.shape[0])
    try:
        A, B = zoh.with_delay_registers(Ac, Bc, dt_s, d, theta)
    except ValueError as exc:              # e^(Ac t) overflowed
        raise ModelError(str(exc)) from None
    C = np.zeros((1, A.shape[0]))
    C[0, 0] = 1.0
    order = "second" if T2_s > 0 else "first"
    return Model(A=A, B=B, C=C, dt_s=float(dt_s),
                 name=f"sopdt K={gain:g} tau={delay_s:g}s T1={T1_s:g}s T2={T2_s:g}s dt={dt_s:g}s",
                 note=f"exact ZOH discretisation of a {order}-order lag with {delay_s:g} s dead time "
                      f"({d} whole samples + {theta:g} s fractional, {A.shape[0] - Ac.shape[0]} delayed-input states)")
