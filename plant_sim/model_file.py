"""Model files as plain data: a plant model (1.1) in TOML, read with one-line errors naming the file and the key.

Two forms: the state space (A, B, C, dt) and ``kind = "sopdt"`` (gain, delay, T1, T2, dt: the
plant (3.1)). This is the one reader of the format: ``plant-sim --model`` uses it directly (the
plant never imports the supervisor) and :mod:`supervisor.model_file` builds its ``Model`` from
what it returns. Errors are ``ValueError`` (the supervisor re-raises them as ``ModelError``).
"""
from __future__ import annotations

import math

import numpy as np

from .zoh import sopdt_matrices

try:                                   # Python >= 3.11
    import tomllib
except ImportError:                    # Python 3.10: the same parser, as the package tomli
    import tomli as tomllib

__all__ = ["read_doc", "toml_number", "toml_vector", "toml_name", "sopdt_params", "state_space_lists",
           "plant_matrices", "describe", "SOPDT_KEYS", "ABC_KEYS"]

SOPDT_KEYS = ("gain", "delay", "T1", "T2", "dt")     #: the numbers of a ``kind = "sopdt"`` file, in order
ABC_KEYS = ("A", "B", "C", "dt")                     #: the keys of a state-space file


def toml_number(value, key: str, source: str) -> float:
    """``value`` (a finite TOML integer or float, not a boolean) as a float; ``ValueError`` naming ``key`` else
    (TOML writes ``nan`` and ``inf``: the entry is named, as ``A[0][1]``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{source}: {key}: expected a number, found {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{source}: {key}: expected a finite number, found {value!r}")
    return float(value)


def toml_vector(doc: dict, key: str, source: str) -> list:
    """A list of numbers, also written as a column [[b1], [b2], ...] or a row [[c1, c2, ...]]."""
    value = doc[key]
    if not isinstance(value, list) or not value:
        raise ValueError(f"{source}: {key}: expected a non-empty list of numbers, found {value!r}")
    if all(isinstance(v, list) and len(v) == 1 for v in value):     # [[b1], [b2], ...]
        value = [v[0] for v in value]
    elif len(value) == 1 and isinstance(value[0], list):               # [[c1, c2, ...]]
        value = value[0]
    return [toml_number(v, f"{key}[{i}]", source) for i, v in enumerate(value)]


def toml_name(doc: dict, source: str) -> str:
    """The optional ``name`` (default: the file name)."""
    name = doc.get("name", source)
    if not isinstance(name, str):
        raise ValueError(f"{source}: name: expected a string, found {name!r}")
    return name


def read_doc(path, source: str | None = None, toml=None) -> dict:
    """The parsed TOML document of ``path``; ``toml`` the parser module (default this module's ``tomllib``)."""
    source, toml = str(path) if source is None else source, tomllib if toml is None else toml
    try:
        with open(path, "rb") as fh:
            return toml.load(fh)
    except OSError as exc:
        raise ValueError(f"{source}: expected a readable TOML file, found {exc.strerror or exc}") from None
    except toml.TOMLDecodeError as exc:
        raise ValueError(f"{source}: TOML syntax error: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{source}: expected a UTF-8 TOML file, found byte 0x{exc.object[exc.start]:02x} "
                         f"at offset {exc.start} that is not UTF-8") from None


def sopdt_params(doc: dict, source: str) -> dict:
    """gain, delay, T1, T2, dt (floats, in that order) of a ``kind = "sopdt"`` document; the values' ranges
    are checked where the model is built."""
    if doc.get("kind") != "sopdt":
        raise ValueError(f"{source}: kind: expected \"sopdt\", found {doc.get('kind')!r}")
    missing = [k for k in SOPDT_KEYS if k not in doc]
    extra = sorted(set(doc) - set(SOPDT_KEYS) - {"kind", "name"})
    if missing or extra:
        raise ValueError(f"{source}: expected keys kind, {', '.join(SOPDT_KEYS)} (and name), found "
                         + (f"no {missing[0]!r}" if missing else f"unknown key {extra[0]!r}"))
    return {k: toml_number(doc[k], k, source) for k in SOPDT_KEYS}


def state_space_lists(doc: dict, source: str) -> tuple[list, list, list, float]:
    """(A rows, B, C, dt) of a state-space document as numbers; shapes beyond A's are checked by the caller."""
    for key in ABC_KEYS:
        if key not in doc:
            raise ValueError(f"{source}: expected key {key!r} (or kind = \"sopdt\"), found keys {sorted(doc)}")
    extra = sorted(set(doc) - set(ABC_KEYS) - {"name"})
    if extra:
        raise ValueError(f"{source}: expected keys {', '.join(ABC_KEYS)} (and name; or kind = \"sopdt\"), found "
                         f"unknown key {extra[0]!r}")
    rows = doc["A"]
    if not isinstance(rows, list) or not rows or not all(isinstance(r, list) for r in rows):
        raise ValueError(f"{source}: A: expected a list of rows (lists of numbers), found {rows!r}")
    if len({len(r) for r in rows}) != 1:
        raise ValueError(f"{source}: A: expected rows of equal length, found lengths {[len(r) for r in rows]}")
    A = [[toml_number(v, f"A[{i}][{j}]", source) for j, v in enumerate(r)] for i, r in enumerate(rows)]
    return A, toml_vector(doc, "B", source), toml_vector(doc, "C", source), toml_number(doc["dt"], "dt", source)


def plant_matrices(path) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, str]:
    """(A, B, C, dt, name) of a model file read as a plant: a sopdt of any dead time (:mod:`plant_sim.zoh`),
    or a state space of consistent shapes and finite numbers; ``ValueError`` naming the file else."""
    source = str(path)
    doc = read_doc(path, source)
    name = toml_name(doc, source)
    try:
        if "kind" in doc:
            p = sopdt_params(doc, source)
            return (*sopdt_matrices(*p.values()), p["dt"], name)
        A, B, C, dt = state_space_lists(doc, source)
        A, B, C = np.array(A), np.array(B).reshape(-1, 1), np.array(C).reshape(1, -1)
    except ValueError as exc:
        raise ValueError(str(exc) if str(exc).startswith(source) else f"{source}: {exc}") from None
    n = A.shape[0]
    if A.shape != (n, n) or B.shape != (n, 1) or C.shape != (1, n):
        raise ValueError(f"{source}: expected A (n, n), B (n), C (n), found {A.shape}, {B.size}, {C.size}")
    if not all(np.all(np.isfinite(M)) for M in (A, B, C)) or not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"{source}: expected finite A, B, C and a finite dt > 0, found dt = {dt!r}")
    return A, B, C, dt, name


def describe(path) -> dict:
    """What a model file says, JSON-able: ``path``, ``kind`` ("sopdt" or "state space"), ``name`` and
    ``params`` (gain, delay, T1, T2, dt; or A, B, C, dt). The file is checked by :func:`plant_matrices` first."""
    A, B, C, dt, name = plant_matrices(path)
    doc = read_doc(path)
    if "kind" in doc:
        return {"path": str(path), "kind": "sopdt", "name": name, "params": sopdt_params(doc, str(path))}
    return {"path": str(path), "kind": "state space", "name": name,
            "params": {"A": A.tolist(), "B": B[:, 0].tolist(), "C": C[0].tolist(), "dt": dt}}
