/*
 * fixed.c - fixed-point primitives, bit-exact with local_unit/fixed.py.
 *
 * Python's integers are unbounded, so its intermediate sums cannot overflow; here
 * each sum saturates at int64 instead, as local_unit's sat64 does. The two agree wherever
 * the result is then shifted, clamped or saturated to int32: a sum that ran past int64
 * lands on the same side of every such limit either way. The download's bound check
 * (sdo.c) and loop.c sum and shift plainly instead (the check makes int64 unreachable there,
 * see loop.c): the unit takes only fx_mul and fx_sat32 from here.
 */
#include "fixed.h"

/* noinline: with fewer callers GCC copies it into each (+36 B measured on core.elf) */
__attribute__((noinline)) int32_t fx_sat32(int64_t v)
{
    uint32_t lo = (uint32_t)((uint64_t)v & 0xFFFFFFFFu), hi = (uint32_t)((uint64_t)v >> 32);

    if (hi != 0u - (lo >> 31)) {                        /* v is in int32 iff hi is lo's sign spread */
        lo = 0x7FFFFFFFu + (hi >> 31);                  /* INT32_MAX, or INT32_MIN for a negative v */
    }
    return fx_s32(lo);
}

static uint32_t high(uint64_t v)
{
    return (uint32_t)(v >> 32);
}

/* r = a + b or a - b modulo 2^64; it overflowed iff bit 31 of (ah ^ rh) & same is set (ah, rh: the high
 * words of a and r), where same has bit 31 set when the signs of the operands allow an overflow. */
static inline __attribute__((always_inline)) int64_t sat_wrap(uint64_t r, uint32_t ah, uint32_t same)
{
    if (((ah ^ high(r)) & same) >> 31) {
        uint32_t neg = ah >> 31;

        r = (uint64_t)(0x7FFFFFFFu + neg) << 32 | (neg - 1u);      /* INT64_MAX, or INT64_MIN for a negative a */
    }
    return fx_s64(r);
}

int64_t fx_add64(int64_t a, int64_t b)
{
    uint32_t lo = (uint32_t)(uint64_t)a + (uint32_t)(uint64_t)b;
    uint32_t hi = high((uint64_t)a) + high((uint64_t)b) + (lo < (uint32_t)(uint64_t)b);     /* the carry */

    return sat_wrap((uint64_t)hi << 32 | lo, high((uint64_t)a), ~(high((uint64_t)a) ^ high((uint64_t)b)));
}

int64_t fx_sub64(int64_t a, int64_t b)
{
    return sat_wrap((uint64_t)a - (uint64_t)b, high((uint64_t)a), high((uint64_t)a) ^ high((uint64_t)b));
}

int64_t fx_mul(int32_t a, int32_t b)
{
    uint32_t ua = a < 0 ? 0u - (uint32_t)a : (uint32_t)a;        /* |a| <= 2^31 */
    uint32_t ub = b < 0 ? 0u - (uint32_t)b : (uint32_t)b;
    uint32_t al = ua & 0xFFFFu, ah = ua >> 16, bl = ub & 0xFFFFu, bh = ub >> 16;
    uint32_t mid = al * bh + ah * bl;            /* ah, bh <= 2^15: each < 2^31, the sum fits */
    uint32_t lo = al * bl + (mid << 16);
    uint32_t hi = ah * bh + (mid >> 16) + (lo < (mid << 16));      /* the carry out of lo */
    uint64_t m = ((uint64_t)hi << 32) | lo;                         /* |a b| <= 2^62 */

    return (a < 0) != (b < 0) ? -(int64_t)m : (int64_t)m;
}

int64_t fx_mac(int64_t acc, int32_t a, int32_t b)
{
    return fx_add64(acc, fx_mul(a, b));
}

int64_t fx_msub(int64_t acc, int32_t a, int32_t b)
{
    return fx_add64(acc, -fx_mul(a, b));           /* |a*b| <= 2^62: the negation fits */
}

/* v * 2^k saturated to int64, 0 <= k <= 63: in range iff the k + 1 top bits of v are all equal, i.e. iff
 * t = v ^ (its sign spread) is below 2^(63 - k) (k = 0: always, v itself). A k past 63 saturates as 63
 * does (only 0 and -1 are in range: -1 * 2^63 is INT64_MIN itself, -2^k saturates to it). */
static int64_t lsl_sat64(uint64_t u, int k)
{
    uint64_t neg = 0u - (u >> 63);                       /* all ones for a negative v */

    if ((u ^ neg) >> (63 - k)) {
        return fx_s64(neg ^ 0x7FFFFFFFFFFFFFFFull);         /* INT64_MAX, or INT64_MIN for a negative v */
    }
    return fx_s64(u << k);                                  /* in range: exact */
}

int64_t fx_rshift_round(int64_t v, int s)
{
    uint64_t u, neg;

    if (s <= 0) {
        return lsl_sat64((uint64_t)v, s < -63 ? 63 : -s);   /* no -s for s = INT_MIN */
    }
    if (s >= 64) {
        return 0;     /* v + 2^(s-1) saturates (v >= 0) or stays in [0, 2^63): floor is 0 */
    }
    u = (uint64_t)fx_add64(v, fx_s64((uint64_t)1 << (s - 1)));
    neg = 0u - (u >> 63);                                /* all ones for a negative sum */
    return fx_s64(((u ^ neg) >> s) ^ neg);                  /* floor(sum / 2^s): no shift of a negative value */
}

int64_t fx_align(int64_t v, int from_shift, int to_shift)
{
    return fx_rshift_round(v, from_shift - to_shift);
}

int64_t fx_clamp(int64_t v, int64_t lo, int64_t hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}
