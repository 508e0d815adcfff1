/*
 * fixed.c - fixed-point primitives, bit-exact with local_unit/fixed.py.
 *
 * Python's integers are unbounded, so its intermediate sums cannot overflow; here
 * each sum saturates at int64 instead. The two agree wherever the result is then
 * shifted, clamped or saturated to int32 (every use in loop.c): a sum that ran past
 * int64 lands on the same side of every such limit either way.
 */
#include "fixed.h"

int32_t fx_sat32(int64_t v)
{
    if (v > FX_INT32_MAX) {
        return FX_INT32_MAX;
    }
    if (v < FX_INT32_MIN) {
        return FX_INT32_MIN;
    }
    return (int32_t)v;
}

int64_t fx_add64(int64_t a, int64_t b)
{
    if (b > 0 && a > FX_INT64_MAX - b) {
        return FX_INT64_MAX;
    }
    if (b < 0 && a < FX_INT64_MIN - b) {
        return FX_INT64_MIN;
    }
    return a + b;
}

int64_t fx_sub64(int64_t a, int64_t b)
{
    if (b < 0 && a > FX_INT64_MAX + b) {
        return FX_INT64_MAX;
    }
    if (b > 0 && a < FX_INT64_MIN + b) {
        return FX_INT64_MIN;
    }
    return a - b;
}

int64_t fx_mul(int32_t a, int32_t b)
{
    uint32_t ua = a < 0 ? 0u - (uint32_t)a : (uint32_t)a;        /* |a| <= 2^31 */
    uint32_t ub = b < 0 ? 0u - (uint32_t)b : (uint32_t)b;
    uint32_t al = ua & 0xFFFFu, ah = ua >> 16, bl = ub & 0xFFFFu, bh = ub >> 16;
    uint32_t ll = al * bl, lh = al * bh, hl = ah * bl;
    uint32_t mid = (ll >> 16) + (lh & 0xFFFFu) + (hl & 0xFFFFu);  /* < 3 * 2^16 */
    uint32_t hi = ah * bh + (lh >> 16) + (hl >> 16) + (mid >> 16);
    uint64_t m = ((uint64_t)hi << 32) | ((mid << 16) | (ll & 0xFFFFu));   /* |a b| <= 2^62 */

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

/* floor(v / 2^s) for 0 < s < 64, without shifting a negative value. */
static int64_t asr64(int64_t v, int s)
{
    if (v >= 0) {
        return (int64_t)((uint64_t)v >> s);
    }
    return -1 - (int64_t)((uint64_t)(-1 - v) >> s);  /* -1 - v >= 0 for every negative v */
}

/* v * 2^k saturated to int64, for k > 0. */
static int64_t lsl_sat64(int64_t v, int k)
{
    int64_t lim;

    if (v == 0) {
        return 0;
    }
    if (k >= 63) {
        return v > 0 ? FX_INT64_MAX : FX_INT64_MIN;    /* -1 * 2^63 is INT64_MIN itself */
    }
    lim = (int64_t)((uint64_t)FX_INT64_MAX >> k);       /* 2^(63-k) - 1 */
    if (v > lim) {
        return FX_INT64_MAX;
    }
    if (v < -lim - 1) {
        return FX_INT64_MIN;
    }
    return v * ((int64_t)1 << k);                        /* in range: exact */
}

int64_t fx_rshift_round(int64_t v, int s)
{
    if (s > 0) {
        if (s >= 64) {
            return 0;     /* v + 2^(s-1) saturates (v >= 0) or stays in [0, 2^63): floor is 0 */
        }
        return asr64(fx_add64(v, (int64_t)1 << (s - 1)), s);
    }
    if (s < 0) {
        return lsl_sat64(v, -s);
    }
    return v;
}

int64_t fx_align(int64_t v, int from_shift, int to_shift)
{
    return fx_rshift_round(v, from_shift - to_shift);
}

int64_t fx_clamp(int64_t v, int64_t lo, int64_t hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}
