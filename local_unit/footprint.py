"""RAM footprint of the chip: its state and parameters laid out as C structs (goal: within 1 KiB).

The layouts mirror :class:`local_unit.loop.LoopQ31` (arrays sized for ``N_MAX``), the
counters and E2E state of :class:`local_unit.unit.Unit` (fault counters int32, one per
:class:`~local_unit.faults.Fault`), and the buffers it shares with its link
(:mod:`local_unit.rings`), with the C types the chip would use; ``ctypes`` computes sizes,
offsets and padding exactly as a C compiler for a 32-bit target with natural alignment
does (int64 aligned to 8, as on ARM EABI).

:class:`Chip` is the control state, the 1 KiB goal: the loop, a second coefficient block
so that a gain set received mid-sample can wait for its sample boundary (the chip stages
one gain set at a time; the PC build lets up to ``STAGE_CAPACITY`` wait, their blocks in
the ``GainSet`` objects) and the unit's state, manual mode included. :class:`LinkBuffers` are the ack queue, the
staged items and the newest record (what telemetry sends; the PC build keeps
``RECORD_CAPACITY`` records for traces); they are reported apart and in the total.
"""
from __future__ import annotations

import ctypes as ct

from contract.gainset import N_MAX

from .faults import Fault
from .unit import ACK_CAPACITY, STAGE_CAPACITY

RAM_GOAL = 1024
CHIP_RECORDS = 1          # records a chip keeps: the newest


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
    """The sample state machine: sample numbers, fault counters, E2E receiver, producer resync, mode, manual mode.

    The manual mode (:class:`~local_unit.manual.Manual`) is ``lease`` (samples left),
    ``manual_dac`` (the manual output, absolute DAC counts) and its control state, kept in the
    ``mode`` byte above the fault mode as a record's mode byte keeps it; its lapses are the
    ``LEASE`` fault counter. The two 4-bit E2E alive counters share a byte. Both packings keep
    the control state within 1 KiB.
    """
    _fields_ = [("open_sample", ct.c_uint32), ("last_sample", ct.c_uint32), ("adc_sample", ct.c_uint32),
                ("rejected_seen", ct.c_int32), ("faults", ct.c_int32 * len(Fault)), ("e2e_lost", ct.c_uint32),
                ("lease", ct.c_int32), ("resync_s16", ct.c_uint16), ("manual_dac", ct.c_uint16),
                ("node", ct.c_uint8), ("fault_limit", ct.c_uint8), ("consecutive", ct.c_uint8),
                ("mode", ct.c_uint8),         # bits 0-1 the fault mode, bits 2-3 the control (auto, manual, hold)
                ("flags", ct.c_uint8),        # bit0 sample open, bit1 e2e seen, bit2 adc taken, bit3 fresh (no history)
                ("alive", ct.c_uint8),        # bits 0-3 the last ADC alive counter, bits 4-7 the next DAC one
                ("e2e_max_delta", ct.c_uint8), ("resync_run", ct.c_uint8)]


class Chip(ct.Structure):
    """The control state the chip keeps in RAM for one loop (the 1 KiB goal)."""
    _fields_ = [("loop", LoopQ31), ("staged", Coefficients), ("unit", UnitState)]


class AckSlot(ct.Structure):
    """One :class:`~local_unit.unit.AckRecord` (token: a handle into the link's request table)."""
    _fields_ = [("value", ct.c_int64), ("sample", ct.c_uint32), ("token", ct.c_uint16),
                ("reason", ct.c_uint8), ("ok", ct.c_uint8)]


class StagedSlot(ct.Structure):
    """One :class:`~local_unit.unit.Staged` item (a gain set's coefficients wait in ``Chip.staged``)."""
    _fields_ = [("q16", ct.c_int32), ("apply_at", ct.c_uint32), ("token", ct.c_uint16),
                ("kind", ct.c_uint8), ("flags", ct.c_uint8)]                 # bit0 apply_at set


class RecordSlot(ct.Structure):
    """One slot of the record ring (:class:`~local_unit.rings.RecordRing`)."""
    _fields_ = [("version", ct.c_int64), ("sample", ct.c_uint32), ("setpoint", ct.c_int32),
                ("faults", ct.c_int32 * len(Fault)), ("adc", ct.c_int16), ("dac", ct.c_uint16),
                ("mode", ct.c_int8)]


class LinkBuffers(ct.Structure):
    """What the loop and its link share: ack queue, staged items, the newest record."""
    _fields_ = [("acks", AckSlot * ACK_CAPACITY), ("ack_dropped", ct.c_uint32), ("ack_head", ct.c_uint8),
                ("ack_count", ct.c_uint8), ("staged_count", ct.c_uint8), ("record_head", ct.c_uint8),
                ("staged", StagedSlot * STAGE_CAPACITY), ("records", RecordSlot * CHIP_RECORDS)]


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
    return {ct.c_int32: "int32_t", ct.c_uint32: "uint32_t", ct.c_uint64: "uint64_t", ct.c_int64: "int64_t",
            ct.c_uint16: "uint16_t", ct.c_int16: "int16_t", ct.c_uint8: "uint8_t",
            ct.c_int8: "int8_t"}.get(ctype, ctype.__name__)


def table() -> list[tuple[str, str, int]]:
    """(field, C type, bytes) for every field and padding run of :class:`Chip`, then :class:`LinkBuffers`."""
    return _rows(Chip) + _rows(LinkBuffers, "link.")


def control() -> int:
    """``sizeof(Chip)``: the control state, against the 1 KiB goal."""
    return ct.sizeof(Chip)


def total() -> int:
    """``sizeof(Chip) + sizeof(LinkBuffers)``: every byte the unit keeps."""
    return ct.sizeof(Chip) + ct.sizeof(LinkBuffers)


def report() -> str:
    """The table as text, with per-struct subtotals, the control state against the goal, and the total."""
    lines = [f"{'field':<28} {'C type':<14} {'bytes':>5}"]
    for name, ctype, size in table():
        lines.append(f"{name:<28} {ctype:<14} {size:>5}")
    lines.append("-" * 49)
    for label, struct in (("LoopQ31 (parameters+state)", LoopQ31), ("staged Coefficients", Coefficients),
                          ("UnitState", UnitState)):
        lines.append(f"{label:<43} {ct.sizeof(struct):>5}")
    verdict = "within" if control() <= RAM_GOAL else "OVER"
    lines.append(f"{f'control state (N_MAX={N_MAX}), {verdict} {RAM_GOAL} B':<43} {control():>5}")
    lines.append(f"{f'link buffers ({ACK_CAPACITY} acks, {STAGE_CAPACITY} staged, {CHIP_RECORDS} record)':<43} "
                 f"{ct.sizeof(LinkBuffers):>5}")
    lines.append(f"{'total':<43} {total():>5}")
    return "\n".join(lines)
