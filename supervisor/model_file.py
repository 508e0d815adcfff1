"""Model files: a plant model (1.1) in TOML, read with one-line errors naming the file and the key.

Two forms: the state space (A, B, C, dt) and ``kind = "sopdt"`` (gain, delay, T1, T2, dt: the
plant (3.1) by :func:`supervisor.models.sopdt_model`), which ``supervisor identify -o`` writes.
A *plant* (``plant-sim --model``, ``supervisor bench --plant``, the robust check) may have a
dead time longer than the local unit's states hold: :func:`sopdt_plant`, ``load_toml(path, any_delay=True)``.
"""
from __future__ import annotations

import dataclasses
import json
import math
from numbers import Real

import numpy as np

from .errors import ModelError
from .models import Model, check_model, sopdt_model

try:                                   # Python >= 3.11
    import tomllib
except ImportError:                    # Python 3.10: the same parser, as the package tomli
    import tomli as tomllib

__all__ = ["load_toml", "model_from_sopdt_toml", "sopdt_plant", "describe_toml", "write_sopdt_toml", "toml_number", "SOPDT_KEYS"]

SOPDT_KEYS = ("gain", "delay", "T1", "T2", "dt")     #: the numbers of a ``kind = "sopdt"`` file, in order
ABC_KEYS = ("A", "B", "C", "dt")                     #: the keys of a state-space file


def toml_number(value, key: str, source: str) -> float:
    """``value`` (a TOML integer or float, not a boolean) as a float; :class:`ModelError` naming ``key`` else."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{source}: {key}: expected a number, found {value!r}")
    return float(value)


def _toml_vector(doc: dict, key: str, source: str) -> list:
    value = doc[key]
    if not isinstance(value, list) or not value:
        raise ModelError(f"{source}: {key}: expected a non-empty list of numbers, found {value!r}")
    if all(isinstance(v, list) and len(v) == 1 for v in value):     # [[b1], [b2], ...]
        value = [v[0] for v in value]
    elif len(value) == 1 and isinstance(value[0], list):               # [[c1, c2, ...]]
        value = value[0]
    return [toml_number(v, f"{key}[{i}]", source) for i, v in enumerate(value)]


def _name(doc: dict, source: str) -> str:
    name = doc.get("name", source)
    if not isinstance(name, str):
        raise ModelError(f"{source}: name: expected a string, found {name!r}")
    return name


def _read(path, source: str) -> dict:
    """The parsed TOML document of ``path``."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ModelError(f"{source}: expected a readable TOML file, found {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"{source}: TOML syntax error: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ModelError(f"{source}: expected a UTF-8 TOML file, found byte 0x{exc.object[exc.start]:02x} "
                         f"at offset {exc.start} that is not UTF-8") from None


def sopdt_plant(gain: float, delay: float, T1: float, T2: float, dt: float) -> Model:
    """The exact ZOH plant (3.1) with a dead time of any length (a plant, not a design model).

    As the identification's response (:func:`supervisor.identify_fit.unit_response`) does it:
    the k = floor(delay / dt) whole samples are a shift register in front of
    ``sopdt_model(gain, delay - k dt, T1, T2, dt)``, whose own delay is under one sample.
    State order: [the sopdt model's states, u(l-1), ..., u(l-k)]; k = 0 is that model itself.

    Raises
    ------
    ModelError
        As :func:`supervisor.models.sopdt_model` (values out of range, overflow), delay included.
    """
    real = all(isinstance(v, Real) and not isinstance(v, bool) and math.isfinite(v) for v in (delay, dt))
    k = int(delay // dt) if real and delay > 0 and dt > 0 else 0    # else sopdt_model says what is wrong
    inner = sopdt_model(gain, max(delay - k * dt, 0.0) if k else delay, T1, T2, dt)
    if k == 0:
        return inner
    n = inner.n
    A, B, C = np.zeros((n + k, n + k)), np.zeros((n + k, 1)), np.zeros((1, n + k))
    A[:n, :n], A[:n, n + k - 1:] = inner.A, inner.B      # the model sees u(l-k)
    B[n, 0] = 1.0                                        # register 1 <- u(l)
    for i in range(1, k):
        A[n + i, n + i - 1] = 1.0                        # register i+1 <- register i
    C[0, :n] = inner.C[0]
    return Model(A=A, B=B, C=C, dt_s=float(dt), name=f"sopdt K={gain:g} tau={delay:g}s T1={T1:g}s T2={T2:g}s "
                 f"dt={dt:g}s", note=f"exact ZOH plant: {k} whole samples of dead time as a shift register "
                 f"before {inner.note}")


def load_toml(path, any_delay: bool = False) -> Model:
    """Read a model from a TOML file, in either of two forms.

    The state space (1.1), without a ``kind`` key::

        name = "paper (3.2)"          # optional
        dt = 1.0                      # seconds
        A = [[0, 1, 0], [0, 0, 1], [0, 0, 0.632]]   # list of rows
        B = [0.968, 0.264, 0.235]     # the input column
        C = [1, 0, 0]                 # the output row

    The plant (3.1) K e^(-tau s) / ((T1 s + 1)(T2 s + 1)), as ``supervisor identify -o`` writes it,
    read into :func:`supervisor.models.sopdt_model` (see :func:`model_from_sopdt_toml`)::

        kind = "sopdt"
        name = "oven"                 # optional
        gain = 1.5                    # K
        delay = 0.3                   # tau, seconds
        T1 = 2.0                      # seconds
        T2 = 0.5                      # seconds; 0 for first order
        dt = 0.25                     # seconds

    ``any_delay``: a sopdt file is read as a plant, :func:`sopdt_plant` (any dead time); else as a
    design model, which the local unit's n <= N_MAX states bound.

    Raises
    ------
    ModelError
        Naming the file and the key: unreadable file, TOML syntax error, missing or (sopdt)
        unknown key, a value that is not a number, wrong shapes (via :func:`check_model`) or
        sopdt values out of range.
    """
    source = str(path)
    doc = _read(path, source)
    return model_from_sopdt_toml(doc, source, any_delay) if "kind" in doc else _state_space(doc, source)


def describe_toml(path) -> dict:
    """What a model file says, JSON-able: ``path``, ``kind`` ("sopdt" or "state space"), ``name`` and
    ``params`` (gain, delay, T1, T2, dt; or A, B, C, dt). The file is checked by :func:`load_toml` first."""
    model = load_toml(path, any_delay=True)
    doc = _read(path, str(path))
    if "kind" in doc:
        return {"path": str(path), "kind": "sopdt", "name": model.name,
                "params": {k: toml_number(doc[k], k, str(path)) for k in SOPDT_KEYS}}
    return {"path": str(path), "kind": "state space", "name": model.name, "params": model.as_dict()}


def _state_space(doc: dict, source: str) -> Model:
    """The :class:`Model` of a parsed state-space ``doc`` (A, B, C, dt, name optional)."""
    for key in ABC_KEYS:
        if key not in doc:
            raise ModelError(f"{source}: expected key {key!r} (or kind = \"sopdt\"), found keys {sorted(doc)}")
    rows = doc["A"]
    if not isinstance(rows, list) or not rows or not all(isinstance(r, list) for r in rows):
        raise ModelError(f"{source}: A: expected a list of rows (lists of numbers), found {rows!r}")
    if len({len(r) for r in rows}) != 1:
        raise ModelError(f"{source}: A: expected rows of equal length, found lengths {[len(r) for r in rows]}")
    A = [[toml_number(v, f"A[{i}][{j}]", source) for j, v in enumerate(r)] for i, r in enumerate(rows)]
    B = _toml_vector(doc, "B", source)
    C = _toml_vector(doc, "C", source)
    dt_s = toml_number(doc["dt"], "dt", source)
    name = _name(doc, source)
    A, B, C, dt_s = check_model(A, B, C, dt_s, source)
    return Model(A=A, B=B, C=C, dt_s=dt_s, name=name, note=f"loaded from {source}")


def model_from_sopdt_toml(doc: dict, source: str, any_delay: bool = False) -> Model:
    """The :func:`sopdt_model` of a parsed TOML ``doc``: ``kind = "sopdt"``, gain, delay, T1, T2, dt, name (optional).

    ``any_delay``: :func:`sopdt_plant` instead (a plant's dead time of any length).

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
    values = [toml_number(doc[k], k, source) for k in SOPDT_KEYS]
    name = _name(doc, source)
    try:
        model = (sopdt_plant if any_delay else sopdt_model)(*values)
    except ModelError as exc:
        raise ModelError(f"{source}: {exc}") from None
    return dataclasses.replace(model, name=name, note=f"loaded from {source}: {model.note}")


def _toml_string(text: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's, and DEL must be escaped too."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def write_sopdt_toml(path, gain: float, delay: float, T1: float, T2: float, dt: float,
                     name: str, comments=()) -> None:
    """Write a ``kind = "sopdt"`` file that :func:`load_toml` reads back bit for bit.

    Parameters
    ----------
    path : str or path-like
    gain, delay, T1, T2, dt : float
        K, tau (s), T1 (s), T2 (s; 0 for first order), sample time (s), written with ``repr``.
    name : str
    comments : iterable of str
        Lines written first, each as a ``#`` comment.
    """
    lines = [f"# {line}" for text in comments for line in str(text).splitlines()]
    lines += ['kind = "sopdt"', f"name = {_toml_string(name)}"]
    lines += [f"{k} = {float(v)!r}" for k, v in zip(SOPDT_KEYS, (gain, delay, T1, T2, dt))]
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
