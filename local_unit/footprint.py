"""RAM footprint of the chip: its state and parameters laid out as C structs (goal: within 1 KiB).

The layouts mirror :class:`local_unit.loop.LoopQ31` (arrays sized for ``N_MAX``) and the
counters and E2E state of :class:`local_unit.unit.Unit`, with the C types the chip would
use; ``ctypes`` computes sizes, offsets and padding exactly as a C compiler for a 32-bit
target with natural alignment does (int64 aligned to 8, as on ARM EABI). The chip keeps a
second coefficient block so that a gain set received mid-sample can wait for its sample
boundary (``Unit.inbox``); state is not duplicated.
"""
from __future__ import annotations

import ctypes as ct

from contract.gainset import N_MAX

from .unit import FAULT_KINDS

RAM_GOAL = 1024


class Coefficients(ct.Structure):
    """Parameters of one gain set (what ``loop._load_coefficients`` fills)."""
    _fields_ = [("A", ct.c_int32 * (N_MAX * N_MAX)), ("B", ct.c_int32 * N_MAX), ("C", ct.c_int32 * N_MAX),
                ("F", ct.c_int32 * N_MAX), ("K", ct.c_int32 * (N_MAX + 1)),
                ("u_min_q", ct.c_int32), ("u_max_q", ct.c_int32), ("version", ct.c_uint64),
                ("adc_zero", ct.c_uint16), ("dac_zero", ct.c_uint16), ("u_safe", ct.c_uint16),
                ("n", ct.c_uint8), ("sA", ct.c_int8), ("sB", ct.c_int8), ("sC", ct.c_int8), ("sF", ct.c_int8),
                ("sK", ct.c_int8), ("sX", ct.c_int8), ("sU", ct.c_int8)]


class LoopQ31(ct.Structure):
    """The loop instance: coefficients plus the state (2.14) and (3.4) carry between samples."""
    _fields_ = [("coef", Coefficients), ("xhat", ct.c_int32 * N_MAX), ("x0", ct.c_int32 * N_MAX),
                ("u_q", ct.c_int32), ("dac_prev", ct.c_int32), ("y0_q", ct.c_int32)]


class UnitState(ct.Structure):
    """The sample state machine: sample numbers, fault counters, E2E receiver, mode."""
    _fields_ = [("open_sample", ct.c_uint32), ("last_sample", ct.c_uint32),
                ("faults", ct.c_uint16 * len(FAULT_KINDS)), ("e2e_lost", ct.c_uint16),
                ("node", ct.c_uint8), ("fault_limit", ct.c_uint8), ("consecutive", ct.c_uint8),
                ("mode", ct.c_uint8), ("flags", ct.c_uint8),        # bit0 sample open, bit1 e2e seen, bit2 staged
                ("e2e_last", ct.c_uint8), ("e2e_max_delta", ct.c_uint8), ("dac_counter", ct.c_uint8)]


class Chip(ct.Structure):
    """Everything the chip keeps in RAM for one loop."""
    _fields_ = [("loop", LoopQ31), ("staged", Coefficients), ("unit", UnitState)]


def _rows(struct, prefix=""):
    rows, end = [], 0
    for name, ctype in struct._fields_:
        desc = getattr(struct, name)
        if desc.offset > end:
            rows.append((f"{prefix}(padding)", "", desc.offset - end))
        if isinstance(ctype, type) and issubclass(ctype, ct.Structure):
            rows += _rows(ctype, f"{prefix}{name}.")
        else:
            rows.append((f"{prefix}{name}", _ctype_name(ctype), desc.size))
        end = desc.offset + desc.size
    if ct.sizeof(struct) > end:
        rows.append((f"{prefix}(tail padding)", "", ct.sizeof(struct) - end))
    return rows


def _ctype_name(ctype) -> str:
    if issubclass(ctype, ct.Array):
        return f"{_ctype_name(ctype._type_)}[{ctype._length_}]"
    return {ct.c_int32: "int32_t", ct.c_uint32: "uint32_t", ct.c_uint64: "uint64_t", ct.c_uint16: "uint16_t",
            ct.c_uint8: "uint8_t", ct.c_int8: "int8_t"}.get(ctype, ctype.__name__)


def table() -> list[tuple[str, str, int]]:
    """(field, C type, bytes) for every field and padding run of :class:`Chip`, in layout order."""
    return _rows(Chip)


def total() -> int:
    """``sizeof(Chip)`` in bytes."""
    return ct.sizeof(Chip)


def report() -> str:
    """The table as text, with per-struct subtotals and the total against the 1 KiB goal."""
    lines = [f"{'field':<28} {'C type':<12} {'bytes':>5}"]
    for name, ctype, size in table():
        lines.append(f"{name:<28} {ctype:<12} {size:>5}")
    lines.append("-" * 47)
    for label, struct in (("LoopQ31 (parameters+state)", LoopQ31), ("staged Coefficients", Coefficients),
                          ("UnitState", UnitState)):
        lines.append(f"{label:<41} {ct.sizeof(struct):>5}")
    verdict = "within" if total() <= RAM_GOAL else "OVER"
    lines.append(f"{f'total (N_MAX={N_MAX}), {verdict} {RAM_GOAL} B':<41} {total():>5}")
    return "\n".join(lines)
