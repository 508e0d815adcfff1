"""What to design, as a value: the plant model, the weights (1.3), the disk (2.6), the solver,
the observer (3.4), the converters, the output limits, the node and the version.

A :class:`DesignSpec` is frozen: a variant is ``dataclasses.replace(spec, r=0.2, alpha=0.8)``.
Construction checks the type of every field (one-line :class:`~supervisor.errors.ModelError`
naming the field) and the node id; the ranges of the numbers are checked by the library
functions that use them, when :func:`supervisor.pipeline.build` runs.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from numbers import Integral, Real
from pathlib import Path

from contract.frames import check_node
from contract.scaling import Converter

from .errors import ModelError
from .model_file import load_toml
from .models import Model, paper_model, sopdt_model

MODEL_KINDS = ("paper", "sopdt", "path")


def _fail(owner: str, name: str, expected: str, value) -> ModelError:
    return ModelError(f"{owner}: {name}: expected {expected}, found {value!r}")


def _check_fields(obj, owner: str) -> None:
    """Check and normalise every field by its declared kind (``metadata["kind"]``), in place."""
    for f in dataclasses.fields(obj):
        kind, value = f.metadata.get("kind"), getattr(obj, f.name)
        if kind == "real":
            if isinstance(value, bool) or not isinstance(value, Real):
                raise _fail(owner, f.name, "a number", value)
            value = float(value)
        elif kind in ("int", "int?"):
            if value is None and kind == "int?":
                continue
            if isinstance(value, bool) or not isinstance(value, Integral):
                raise _fail(owner, f.name, "an integer" + (" or None" if kind == "int?" else ""), value)
            value = int(value)
        elif kind in ("pair", "pair?"):
            if value is None and kind == "pair?":
                continue
            try:
                lo, hi = value
                value = (float(lo), float(hi))
            except (TypeError, ValueError):
                raise _fail(owner, f.name, "two numbers (lo, hi)" + (" or None" if kind == "pair?" else ""),
                            value) from None
        elif kind == "str" and not isinstance(value, str):
            raise _fail(owner, f.name, "a string", value)
        object.__setattr__(obj, f.name, value)


def _real(default: float):
    return field(default=default, metadata={"kind": "real"})


@dataclass(frozen=True)
class ModelSpec:
    """The plant model: the paper's (3.2), the exact ZOH of a SOPDT (3.1), or a TOML file.

    Parameters
    ----------
    kind : {"paper", "sopdt", "path"}
    path : str or None
        The TOML file (keys A, B, C, dt) when ``kind`` is "path".
    gain, delay_s, T1_s, T2_s, dt_s : float
        ``sopdt``: K e^(-tau s) / ((T1 s + 1)(T2 s + 1)) sampled every dt (T2 = 0: first order).
    """

    kind: str = field(default="paper", metadata={"kind": "str"})
    path: str | None = None
    gain: float = _real(1.0)
    delay_s: float = _real(0.3)
    T1_s: float = _real(1.5)
    T2_s: float = _real(1.2)
    dt_s: float = _real(1.0)

    def __post_init__(self):
        _check_fields(self, "model")
        if self.kind not in MODEL_KINDS:
            raise _fail("model", "kind", f"one of {MODEL_KINDS}", self.kind)
        if (self.kind == "path") != isinstance(self.path, (str, Path)):
            raise _fail("model", "path", "a file name for kind 'path' (and only then)", self.path)
        if self.path is not None:
            object.__setattr__(self, "path", str(self.path))

    @classmethod
    def parse(cls, text: str, **sopdt) -> "ModelSpec":
        """A ModelSpec from ``'paper'``, ``'sopdt'`` (with the ``sopdt`` parameters) or a PATH.toml."""
        if text in ("paper", "sopdt"):
            return cls(kind=text, **sopdt)
        if isinstance(text, (str, Path)) and (str(text).endswith(".toml") or Path(text).exists()):
            return cls(kind="path", path=str(text), **sopdt)
        raise ModelError(f"model: expected 'paper', 'sopdt' or a PATH.toml, found {text!r}")

    def load(self) -> Model:
        """The :class:`~supervisor.models.Model` this spec names (a file is read now)."""
        if self.kind == "paper":
            return paper_model()
        if self.kind == "sopdt":
            return sopdt_model(self.gain, self.delay_s, self.T1_s, self.T2_s, self.dt_s)
        return load_toml(self.path)


@dataclass(frozen=True)
class DesignSpec:
    """One design, from the model to the sealed integer gain set (:func:`supervisor.pipeline.build`).

    Parameters
    ----------
    model : ModelSpec
    q, h : float
        Weights of (1.3): q on (y0 - y)^2, h on du^2; Q~ = diag(q, 0, ..., 0) (2.3).
    r, alpha : float
        The disk |z - alpha| < r of (2.6); r = 1, alpha = 0 is the plain optimal PID.
    solver : {"schur", "iterate"}
        Stabilising DARE solution, or the paper's recursion (2.10) from P = 0.
    tol, max_iter : float, int
        ``iterate``: convergence tolerance and iteration cap.
    observer : str
        "paper" (f = [1, s, s^2] of (3.4), paper model only; deadbeat otherwise), "deadbeat", "kalman".
    damping : float
        The paper observer's s.
    adc_bits, y_range, dac_bits, u_range :
        The converters: resolution in bits and span (lo, hi) in engineering units.
    u_limits : (float, float) or None
        Output limits (None: the DAC span).
    u_safe : float
        Safe output after repeated faults.
    node : int
        Node id 1..127.
    version : int or None
        Gain-set version (None: UTC time in ms when quantised).
    """

    model: ModelSpec = ModelSpec()
    q: float = _real(1.0)
    h: float = _real(1.0)
    r: float = _real(1.0)
    alpha: float = _real(0.0)
    solver: str = field(default="schur", metadata={"kind": "str"})
    tol: float = _real(1e-12)
    max_iter: int = field(default=10000, metadata={"kind": "int"})
    observer: str = field(default="paper", metadata={"kind": "str"})
    damping: float = _real(0.632)
    adc_bits: int = field(default=12, metadata={"kind": "int"})
    y_range: tuple[float, float] = field(default=(-2.0, 4.0), metadata={"kind": "pair"})
    dac_bits: int = field(default=12, metadata={"kind": "int"})
    u_range: tuple[float, float] = field(default=(-2.0, 2.0), metadata={"kind": "pair"})
    u_limits: tuple[float, float] | None = field(default=None, metadata={"kind": "pair?"})
    u_safe: float = _real(0.0)
    node: int = field(default=1, metadata={"kind": "int"})
    version: int | None = field(default=None, metadata={"kind": "int?"})

    def __post_init__(self):
        if not isinstance(self.model, ModelSpec):
            raise _fail("design spec", "model", "a ModelSpec", self.model)
        _check_fields(self, "design spec")
        check_node(self.node)

    @property
    def adc(self) -> Converter:
        """The ADC: ``adc_bits`` over ``y_range``."""
        return Converter.from_range(self.adc_bits, *self.y_range)

    @property
    def dac(self) -> Converter:
        """The DAC: ``dac_bits`` over ``u_range``."""
        return Converter.from_range(self.dac_bits, *self.u_range)

    def output_limits(self) -> tuple[float, float]:
        """(u_min, u_max): ``u_limits``, or the DAC span."""
        if self.u_limits is not None:
            return self.u_limits
        dac = self.dac
        return dac.lo, dac.hi
