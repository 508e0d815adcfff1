"""ADC/DAC count scaling shared by the plant's I/O node and the supervisor.

A converter of ``bits`` bits maps an engineering value ``v`` to a count

    counts = clamp(zero + round(v / lsb), 0, 2**bits - 1)

with ``round`` half away from zero, and back by ``v = (counts - zero) * lsb``.
``zero`` is the count that stands for the engineering value 0; the local unit
only ever sees counts and ``zero`` (integers), never ``lsb``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ContractError


def round_half_away(x: float) -> int:
    """Round to the nearest integer, halves away from zero (C's ``lround``)."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


@dataclass(frozen=True)
class Converter:
    """One ADC or DAC channel: ``bits`` resolution, ``lsb`` units per count, ``zero`` count of 0."""

    bits: int
    lsb: float
    zero: int

    def __post_init__(self):
        if not isinstance(self.bits, int) or not 2 <= self.bits <= 16:
            raise ContractError(f"converter bits: expected an integer 2..16, found {self.bits!r}")
        if not (isinstance(self.lsb, (int, float)) and math.isfinite(self.lsb) and self.lsb > 0):
            raise ContractError(f"converter lsb: expected a finite number > 0, found {self.lsb!r}")
        if not isinstance(self.zero, int) or not 0 <= self.zero <= self.max_count:
            raise ContractError(
                f"converter zero: expected an integer count 0..{self.max_count}, found {self.zero!r}")

    @classmethod
    def from_range(cls, bits: int, lo: float, hi: float) -> "Converter":
        """Converter spanning ``[lo, hi]`` engineering units with ``2**bits`` counts (lo < 0 < hi or lo = 0)."""
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ContractError(f"converter range: expected finite lo < hi, found [{lo!r}, {hi!r}]")
        if not lo <= 0.0 < hi:
            raise ContractError(f"converter range: expected lo <= 0 < hi so that 0 is representable, found [{lo}, {hi}]")
        max_count = (1 << bits) - 1 if isinstance(bits, int) else 0
        lsb = (hi - lo) / max_count if max_count else float("nan")
        return cls(bits=bits, lsb=lsb, zero=round_half_away(-lo / lsb) if max_count else 0)

    @property
    def max_count(self) -> int:
        return (1 << self.bits) - 1

    @property
    def lo(self) -> float:
        return -self.zero * self.lsb

    @property
    def hi(self) -> float:
        return (self.max_count - self.zero) * self.lsb

    def to_counts(self, value: float) -> int:
        """Engineering value -> count, rounded half away from zero and clamped to the range."""
        if math.isnan(value):
            return self.zero
        q = value / self.lsb            # inf for a huge finite value: clamp it like an infinite one
        if math.isinf(q):
            return self.max_count if q > 0 else 0
        return min(max(self.zero + round_half_away(q), 0), self.max_count)

    def to_value(self, counts: int) -> float:
        """Count -> engineering value."""
        return (counts - self.zero) * self.lsb

    def as_dict(self) -> dict:
        return {"bits": self.bits, "lsb": self.lsb, "zero": self.zero}


SETPOINT_SHIFT = 16   # the Q-format set-points travel in to the loop (re-aligned to its Q sX there)


def setpoint_q(y0: float, y_lsb: float, x_shift: int = SETPOINT_SHIFT) -> int:
    """A set-point in engineering units as the loop holds it: ADC counts from zero, Q ``x_shift``.

    Converted once at the edge (start-up or a set-point message), never in the loop path.
    """
    if not math.isfinite(y0):
        raise ContractError(f"set-point: expected a finite number, found {y0!r}")
    q = y0 / y_lsb * (1 << x_shift)
    if not math.isfinite(q):
        raise ContractError(f"set-point: expected a value within the ADC range, found {y0!r}")
    return round_half_away(q)


def setpoint_value(y0_q: int, y_lsb: float, x_shift: int = SETPOINT_SHIFT) -> float:
    """The engineering value of a set-point in the loop's form (the inverse of :func:`setpoint_q`)."""
    return y0_q * y_lsb / (1 << x_shift)
