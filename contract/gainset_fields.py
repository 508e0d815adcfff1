"""The field checks of a gain-set document (:mod:`contract.gainset`): integers, coefficient blocks,
converters, Q-format headroom and the loop's accumulator bounds (:mod:`contract.bounds`).

Each check raises :class:`contract.errors.GainSetError` naming the field, what was expected and
what was found. Standard library only.
"""
from __future__ import annotations

import math

from . import bounds
from .errors import GainSetError
from .reasons import Reason

INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1
SHIFT_MAX = 30            # a Q-format beyond this cannot hold a useful int32


def read_int(doc, key, lo, hi, where=None):
    v = doc.get(key) if isinstance(doc, dict) else None
    name = f"{where}.{key}" if where else key
    if isinstance(v, bool) or not isinstance(v, int):
        raise GainSetError(f"gain set: expected integer '{name}', found {type(v).__name__} {v!r}"[:200],
                           reason=Reason.MALFORMED)
    if not lo <= v <= hi:
        raise GainSetError(f"gain set: '{name}' must be in [{lo}, {hi}], found {v}", reason=Reason.OVERFLOW)
    return v


def read_coeffs(doc, key, length, rows=None):
    """Read a {"q": [...], "shift": s} block; ``rows`` means a rows x length matrix, flattened."""
    blk = doc.get(key)
    if not isinstance(blk, dict):
        raise GainSetError(f"gain set: expected object '{key}' with 'q' and 'shift', found {type(blk).__name__}",
                           reason=Reason.MALFORMED)
    shift = read_int(blk, "shift", 0, SHIFT_MAX, key)
    q = blk.get("q")
    flat = q
    if rows is not None:
        if not isinstance(q, list) or len(q) != rows or not all(isinstance(r, list) for r in q):
            raise GainSetError(f"gain set: '{key}.q' must be {rows} rows, found {shape(q)}", reason=Reason.DIMENSIONS)
        flat = [v for r in q for v in r]
        if any(len(r) != length for r in q):
            raise GainSetError(f"gain set: '{key}.q' must be {rows}x{length}, found {shape(q)}", reason=Reason.DIMENSIONS)
        length = rows * length
    if not isinstance(flat, list) or len(flat) != length:
        raise GainSetError(f"gain set: '{key}.q' must have {length} entries, found {shape(q)}", reason=Reason.DIMENSIONS)
    for v in flat:
        if isinstance(v, bool) or not isinstance(v, int):
            raise GainSetError(f"gain set: '{key}.q' must hold integers, found {v!r}"[:200], reason=Reason.MALFORMED)
        if not INT32_MIN <= v <= INT32_MAX:
            raise GainSetError(f"gain set: '{key}.q' entry {v} does not fit int32", reason=Reason.OVERFLOW)
    return tuple(flat), shift


def shape(q):
    if isinstance(q, list):
        return f"{len(q)}x{len(q[0])}" if q and isinstance(q[0], list) else f"{len(q)} entries"
    return type(q).__name__


def check_accumulators(**gain_set) -> None:
    """Refuse a set for which an intermediate of the loop can leave int64 (or an int32 negation), naming it.

    The bounds, for any int32 state and any converter count in range, are derived term by
    term in :mod:`contract.bounds`, mirroring ``local_unit.loop``.
    """
    term = bounds.first_overflow(**gain_set)
    if term is not None:
        kind = "int64" if term.limit == bounds.INT64_MAX else "int32"
        raise GainSetError(f"gain set: {term.name} can reach 2^{math.log2(term.bound):.1f}, beyond {kind}",
                           reason=Reason.OVERFLOW)


def read_io(doc: dict) -> dict:
    """The converters and output limits of ``io``, as the GainSet fields they become."""
    io = doc.get("io")
    if not isinstance(io, dict) or not isinstance(io.get("adc"), dict) or not isinstance(io.get("dac"), dict):
        raise GainSetError("gain set: expected object 'io' with 'adc' and 'dac'", reason=Reason.MALFORMED)
    adc_bits = read_int(io["adc"], "bits", 2, 16, "io.adc")
    dac_bits = read_int(io["dac"], "bits", 2, 16, "io.dac")
    dac_max = (1 << dac_bits) - 1
    out = {"adc_bits": adc_bits, "adc_zero": read_int(io["adc"], "zero", 0, (1 << adc_bits) - 1, "io.adc"),
           "dac_bits": dac_bits, "dac_zero": read_int(io["dac"], "zero", 0, dac_max, "io.dac")}
    out["u_min"] = read_int(io, "u_min_counts", 0, dac_max, "io")
    out["u_max"] = read_int(io, "u_max_counts", out["u_min"], dac_max, "io")
    out["u_safe"] = read_int(io, "u_safe_counts", out["u_min"], out["u_max"], "io")
    for side, field in (("adc", "y_lsb"), ("dac", "u_lsb")):
        v = io[side].get("lsb")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            raise GainSetError(f"gain set: expected 'io.{side}.lsb' > 0, found {v!r}"[:200], reason=Reason.MALFORMED)
        out[field] = float(v)
    return out


def check_headroom(sX: int, sU: int, sK: int, adc_bits: int, dac_bits: int) -> None:
    """The loop's own int32 quantities must have headroom in their Q-formats."""
    if ((1 << adc_bits) << sX) > INT32_MAX >> 1:
        raise GainSetError(f"gain set: q_format.x = {sX} leaves no int32 headroom for {adc_bits}-bit ADC counts",
                           reason=Reason.OVERFLOW)
    if ((1 << dac_bits) << sU) > INT32_MAX >> 1:
        raise GainSetError(f"gain set: q_format.u = {sU} leaves no int32 headroom for {dac_bits}-bit DAC counts",
                           reason=Reason.OVERFLOW)
    if sK + sX < sU:
        raise GainSetError(f"gain set: K.shift + q_format.x = {sK + sX} must be >= q_format.u = {sU}",
                           reason=Reason.OVERFLOW)
