"""The unit's fault counters: a closed set of kinds and one int32 counter each, never wrapping.

The names (lower case) are the JSON keys of telemetry, state and ``supervisor bench`` output::

    timeout crc repeated wrong_sequence length field unknown_id late sensor lost
    bus_error send_error rejected_gainset remote lease

Each bad frame is counted once, under the first check it fails, in the order the unit
checks: error frame (``bus_error``), remote frame (``remote``), extended or unknown
identifier (``unknown_id``), length, CRC, reserved fields, sample number (``late``; a copy
of the last frame taken: ``repeated``), E2E counter (``wrong_sequence``), converter status
(``sensor``). ``lease`` is not a frame's: it counts the manual leases that ran out
(:mod:`local_unit.manual`), at the sample that closed them.

The counters live in an ``array('i')`` indexed by :class:`Fault`, as a C array indexed by
an enum would; :class:`FaultCounts` reads them by name for the edges.
"""
from __future__ import annotations

from array import array
from collections.abc import Mapping
from enum import IntEnum

from .fixed import INT32_MAX


class Fault(IntEnum):
    """What went wrong, one counter each (the index into the counter array)."""
    TIMEOUT = 0            # a sample closed at its deadline with no ADC frame for it
    CRC = 1                # E2E CRC mismatch (checked before the reserved fields)
    REPEATED = 2           # a copy of the last frame taken (same sample, same alive counter)
    WRONG_SEQUENCE = 3     # E2E: the alive counter jumped too far
    LENGTH = 4             # a frame of the wrong data length
    FIELD = 5              # a reserved bit or value outside the contract
    UNKNOWN_ID = 6         # an identifier this contract does not have
    LATE = 7               # a SYNC or ADC frame of a past sample, or an ADC frame of a sample not open
    SENSOR = 8             # the ADC said sensor fault or overrange, or a count beyond the converter (not a timeout)
    LOST = 9               # E2E: frames lost between two accepted ones (the receiver's total)
    BUS_ERROR = 10         # an error frame, or the bus failed on receive
    SEND_ERROR = 11        # a frame the bus would not take (dropped, never retried)
    REJECTED_GAINSET = 12  # a gain set refused, by the link or at the sample boundary
    REMOTE = 13            # a remote (RTR) frame: the contract has none
    LEASE = 14             # a manual lease ran out: the unit holds its output (control "hold")

    @property
    def key(self) -> str:
        """The name in JSON output (``'wrong_sequence'``)."""
        return self.name.lower()


FAULT_KINDS = tuple(f.key for f in Fault)


def new_counters() -> array:
    """One zeroed int32 counter per :class:`Fault`."""
    return array("i", bytes(4 * len(Fault)))


def bump(counters: array, fault: Fault) -> None:
    """Count one ``fault``, saturating at INT32_MAX (``__QADD(c, 1)``)."""
    if counters[fault] < INT32_MAX:
        counters[fault] += 1


class FaultCounts(Mapping):
    """The counters by name (read-only): ``counts["timeout"]``, ``dict(counts)`` has every name."""

    __slots__ = ("_counters",)

    def __init__(self, counters: array):
        self._counters = counters

    def __getitem__(self, name) -> int:
        if isinstance(name, Fault):
            return self._counters[name]
        try:
            return self._counters[Fault[str(name).upper()]]
        except KeyError:
            raise KeyError(name) from None

    def __iter__(self):
        return iter(FAULT_KINDS)

    def __len__(self) -> int:
        return len(FAULT_KINDS)

    def nonzero(self) -> dict:
        """``{name: count}`` of the counters that are not zero."""
        return {k: c for k, c in zip(FAULT_KINDS, self._counters) if c}
