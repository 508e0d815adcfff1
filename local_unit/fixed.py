"""Fixed-point primitives of the local unit, as a 32-bit MCU without an FPU has them.

Values are int32, accumulators int64. Every operation that could leave its type
saturates (never wraps), and a right shift rounds half up:

    rshift_round(v, s) = (v + 2**(s-1)) >> s      (arithmetic shift, s > 0)

which is what ``(acc + (1LL << (s - 1))) >> s`` does in C on a two's-complement target.
"""
from __future__ import annotations

INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1
INT64_MIN = -(1 << 63)
INT64_MAX = (1 << 63) - 1


def sat32(v: int) -> int:
    """Saturate to int32 (``__SSAT(v, 32)``)."""
    return INT32_MAX if v > INT32_MAX else INT32_MIN if v < INT32_MIN else v


def sat64(v: int) -> int:
    """Saturate to int64 (a saturating 64-bit add on the chip)."""
    return INT64_MAX if v > INT64_MAX else INT64_MIN if v < INT64_MIN else v


def mac(acc: int, a: int, b: int) -> int:
    """int64 multiply-accumulate ``acc + a*b`` of two int32 operands, saturated."""
    return sat64(acc + a * b)


def rshift_round(v: int, s: int) -> int:
    """Shift ``v`` right by ``s`` bits rounding half up; a negative ``s`` shifts left, saturated to int64."""
    if s > 0:
        return (sat64(v + (1 << (s - 1)))) >> s
    if s < 0:
        return sat64(v << -s) if -s < 64 else (0 if v == 0 else (INT64_MAX if v > 0 else INT64_MIN))
    return v


def align(v: int, from_shift: int, to_shift: int) -> int:
    """Re-express a Q``from_shift`` value in Q``to_shift`` (left shift exact, right shift rounded), int64."""
    return rshift_round(v, from_shift - to_shift)


def clamp(v: int, lo: int, hi: int) -> int:
    """Clamp ``v`` into ``[lo, hi]``."""
    return lo if v < lo else hi if v > hi else v
