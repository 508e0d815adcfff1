/*
 * fixed.h - the fixed-point primitives of the local unit (twin of local_unit/fixed.py).
 *
 * Values are int32, accumulators int64. Every operation that could leave its type
 * saturates (never wraps), and a right shift rounds half up:
 *
 *     rshift_round(v, s) = floor((v + 2^(s-1)) / 2^s)      (s > 0)
 *
 * All of it is defined behaviour in C99: no signed overflow, no left shift of a
 * negative value, no right shift of a negative value (floor division is written
 * out), no shift by the width of the type or more.
 *
 * loop.c sums and shifts without the int64 saturation, which the int64 bound check of every set it runs
 * makes unreachable there (see loop.c): the unit links fx_mul and fx_sat32 alone from here (the rest is the
 * twin of local_unit/fixed.py for the host tests and the selftest).
 */
#ifndef FW_FIXED_H
#define FW_FIXED_H

#include <stdint.h>

#define FX_INT32_MAX ((int32_t)0x7FFFFFFF)
#define FX_INT32_MIN (-FX_INT32_MAX - 1)
#define FX_INT64_MAX ((int64_t)0x7FFFFFFFFFFFFFFFLL)
#define FX_INT64_MIN (-FX_INT64_MAX - 1)

/* u as int64, u as int32, without an implementation-defined conversion (GCC compiles each to nothing). */
static inline int64_t fx_s64(uint64_t u)
{
    return u >> 63 ? -(int64_t)~u - 1 : (int64_t)u;
}

static inline int32_t fx_s32(uint32_t u)
{
    return u >> 31 ? -(int32_t)~u - 1 : (int32_t)u;
}

/* Saturate to int32 (__SSAT(v, 32)). */
int32_t fx_sat32(int64_t v);

/* a + b saturated to int64 (a saturating 64-bit add). */
int64_t fx_add64(int64_t a, int64_t b);

/* a - b saturated to int64. */
int64_t fx_sub64(int64_t a, int64_t b);

/* a*b of two int32, exact in int64 (four 16 x 16 products: the M0's MULS is 32 x 32 -> 32). */
int64_t fx_mul(int32_t a, int32_t b);

/* acc + a*b, saturated to int64 (the int32 x int32 product itself always fits). */
int64_t fx_mac(int64_t acc, int32_t a, int32_t b);

/* acc - a*b, saturated to int64. */
int64_t fx_msub(int64_t acc, int32_t a, int32_t b);

/* v shifted right by s bits rounding half up; s < 0 shifts left, saturated to int64. */
int64_t fx_rshift_round(int64_t v, int s);

/* Re-express a Q from_shift value in Q to_shift (left shift exact and saturated, right shift rounded). */
int64_t fx_align(int64_t v, int from_shift, int to_shift);

/* Clamp v into [lo, hi]. */
int64_t fx_clamp(int64_t v, int64_t lo, int64_t hi);

#endif
