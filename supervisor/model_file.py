"""Model files: a plant model (1.1) in TOML, read with one-line errors naming the file and the key.

Two forms: the state space (A, B, C, dt) and ``kind = "sopdt"`` (gain, delay, T1, T2, dt: the
plant (3.1) by :func:`supervisor.models.sopdt_model`), which ``supervisor identify -o`` writes.
A *plant* (``plant-sim --model``, ``supervisor bench --plant``, the robust check) may have a
dead time longer than the local unit's states hold: :func:`sopdt_plant`, ``load_toml(path, any_delay=True)``.

The format is read by :mod:`plant_sim.model_file` (plain data, ``ValueError``), the one reader,
since ``plant-sim`` must not import the supervisor; this module builds the :class:`Model` from it
and raises :class:`ModelError` with the same one-line message.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json

from plant_sim import model_file as plain
from plant_sim.zoh import sopdt_matrices

from .errors import ModelError
from .models import Model, check_model, sopdt_model

try:                                   # Python >= 3.11
    import tomllib
except ImportError:                    # Python 3.10: the same parser, as the package tomli
    import tomli as tomllib

__all__ = ["load_toml", "model_from_sopdt_toml", "sopdt_plant", "describe_toml", "write_sopdt_toml", "toml_number",
           "SOPDT_KEYS"]

SOPDT_KEYS = plain.SOPDT_KEYS       #: the numbers of a ``kind = "sopdt"`` file, in order
ABC_KEYS = plain.ABC_KEYS           #: the keys of a state-space file


@contextlib.contextmanager
def _model_errors(prefix: str = ""):
    """Re-raise the plain reader's ``ValueError`` as :class:`ModelError` (``prefix`` + the same message)."""
    try:
        yield
    except ValueError as exc:              # ModelError too (a ValueError): prefixed the same way
        raise ModelError(f"{prefix}{exc}") from None


def toml_number(value, key: str, source: str) -> float:
    """``value`` (a TOML integer or float, not a boolean) as a float; :class:`ModelError` naming ``key`` else."""
    with _model_errors():
        return plain.toml_number(value, key, source)


def sopdt_plant(gain: float, delay: float, T1: float, T2: float, dt: float) -> Model:
    """The exact ZOH plant (3.1) with a dead time of any length (a plant, not a design model).

    :func:`plant_sim.zoh.sopdt_matrices`, what ``plant-sim --model`` simulates: the computation of
    :func:`supervisor.models.sopdt_model` without the local unit's bound on the dead-time states
    (the same matrices where that bound holds). State order: [x1, (x2), u(l-1), ..., u(l-m)].

    Raises
    ------
    ModelError
        A value out of range, or overflow (one line).
    """
    with _model_errors():
        A, B, C = sopdt_matrices(gain, delay, T1, T2, dt)
    return Model(A=A, B=B, C=C, dt_s=float(dt), name=f"sopdt K={gain:g} tau={delay:g}s T1={T1:g}s T2={T2:g}s "
                 f"dt={dt:g}s", note=f"exact ZOH plant with {delay:g} s dead time ({A.shape[0] - (2 if T2 > 0 else 1)} "
                 "delayed-input states)")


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
        Naming the file and the key: unreadable file, TOML syntax error, a missing or unknown
        key (either form), a value that is not a finite number (the entry named, as
        ``A[0][1]``), wrong shapes (via :func:`check_model`) or sopdt values out of range.
    """
    source = str(path)
    with _model_errors():
        doc = plain.read_doc(path, source, toml=tomllib)
    return model_from_sopdt_toml(doc, source, any_delay) if "kind" in doc else _state_space(doc, source)


def describe_toml(path) -> dict:
    """What a model file says, JSON-able (:func:`plant_sim.model_file.describe`): ``path``, ``kind``
    ("sopdt" or "state space"), ``name``, ``params`` (gain, delay, T1, T2, dt; or A, B, C, dt)."""
    with _model_errors():
        return plain.describe(path)


def _state_space(doc: dict, source: str) -> Model:
    """The :class:`Model` of a parsed state-space ``doc`` (A, B, C, dt, name optional)."""
    with _model_errors():
        A, B, C, dt_s = plain.state_space_lists(doc, source)
        name = plain.toml_name(doc, source)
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
    with _model_errors():
        values = plain.sopdt_params(doc, source).values()
        name = plain.toml_name(doc, source)
    with _model_errors(f"{source}: "):
        model = (sopdt_plant if any_delay else sopdt_model)(*values)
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
