"""Model files: a plant model (1.1) in TOML, read with one-line errors naming the file and the key."""
from __future__ import annotations

from .errors import ModelError
from .models import Model, check_model

try:                                   # Python >= 3.11
    import tomllib
except ImportError:                    # Python 3.10: the same parser, as the package tomli
    import tomli as tomllib

__all__ = ["load_toml"]


def _toml_number(value, key: str, source: str) -> float:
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
    return [_toml_number(v, f"{key}[{i}]", source) for i, v in enumerate(value)]


def load_toml(path) -> Model:
    """Read a model from a TOML file.

    Layout::

        name = "paper (3.2)"          # optional
        dt = 1.0                      # seconds
        A = [[0, 1, 0], [0, 0, 1], [0, 0, 0.632]]   # list of rows
        B = [0.968, 0.264, 0.235]     # the input column
        C = [1, 0, 0]                 # the output row

    Raises
    ------
    ModelError
        Naming the file and the key: unreadable file, TOML syntax error, missing key,
        a value that is not a number, or wrong shapes (via :func:`check_model`).
    """
    source = str(path)
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except OSError as exc:
        raise ModelError(f"{source}: expected a readable TOML file, found {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"{source}: TOML syntax error: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ModelError(f"{source}: expected a UTF-8 TOML file, found byte 0x{exc.object[exc.start]:02x} "
                         f"at offset {exc.start} that is not UTF-8") from None
    for key in ("A", "B", "C", "dt"):
        if key not in doc:
            raise ModelError(f"{source}: expected key {key!r}, found keys {sorted(doc)}")
    rows = doc["A"]
    if not isinstance(rows, list) or not rows or not all(isinstance(r, list) for r in rows):
        raise ModelError(f"{source}: A: expected a list of rows (lists of numbers), found {rows!r}")
    if len({len(r) for r in rows}) != 1:
        raise ModelError(f"{source}: A: expected rows of equal length, found lengths {[len(r) for r in rows]}")
    A = [[_toml_number(v, f"A[{i}][{j}]", source) for j, v in enumerate(r)] for i, r in enumerate(rows)]
    B = _toml_vector(doc, "B", source)
    C = _toml_vector(doc, "C", source)
    dt_s = _toml_number(doc["dt"], "dt", source)
    name = doc.get("name", source)
    if not isinstance(name, str):
        raise ModelError(f"{source}: name: expected a string, found {name!r}")
    A, B, C, dt_s = check_model(A, B, C, dt_s, source)
    return Model(A=A, B=B, C=C, dt_s=dt_s, name=name, note=f"loaded from {source}")
