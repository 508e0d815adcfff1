/*
 * loop.c - velocity form of (2.14) with the observer (3.4), bit-exact with local_unit/loop.py.
 *
 * Every sum of products is an int64 accumulator, shifted once and saturated to int32.
 * Storing the clamped u is the anti-windup: the integral never runs past the limits.
 *
 * The sums are plain, formed modulo 2^64 on uint64_t and read back with fx_s64, where local_unit
 * saturates at int64: every set the unit runs has passed the int64 bound check (sdo_check in sdo.c,
 * the chains of contract/bounds.py), which proves that no sum of predict, the innovation, observe
 * (with du of (2.12)), set_output, hold, switch and settle leaves int64 for any int32 state and any
 * count, so Python's sat64 (local_unit/fixed.py) never acts on them and a plain sum is the same.
 * Modulo 2^64 only a sum's final value must be in range, so the order of its terms is free. On an
 * unchecked set (only the host tests make one) a sum wraps: defined, not meaningful. The shifts are
 * plain too (rr: local_unit's rshift_round on the exact integers, whose sat64 the same check keeps
 * from acting), and q32's saturation to int32 is exact for any int64 where Python's sat64 may act: the
 * switch's y_est moved up (loop_switch) and a set-point (loop_load_setpoint). No 64-bit saturating
 * primitive of fixed.c is linked into the unit.
 */
#include "loop.h"

#include "fixed.h"

/*
 * rshift_round(v, s) of local_unit.fixed on the exact integers, its sat64 left out. For s > 0 it is
 * floor((v + 2^(s-1)) / 2^s) = floor((t + 1) / 2) = ceil(t / 2), t = floor(v / 2^(s-1)): for v >= 0,
 * w = t and (w + 1) >> 1; for v < 0, w = ~t = -t - 1 >= 0 (the floor without shifting a negative value)
 * and -((w + 1) >> 1) = -floor(-t / 2) = ceil(t / 2); w + 1 <= 2^63 does not wrap, so no sum can leave
 * int64. For s <= 0, v * 2^-s modulo 2^64. Python's sat64 never acts where loop.c calls it on a checked set
 * (see the top). Shift counts are taken modulo 64: a checked set's are -54..54 (shifts 0..30, sX and sU
 * 0..24); an unchecked set's others give a defined, meaningless value.
 */
static __attribute__((noinline)) int64_t rr(int64_t v, int s)
{
    uint64_t u = (uint64_t)v, neg = 0u - (u >> 63);                  /* neg: all ones for a negative v */

    if (s <= 0) {
        u <<= (0u - (unsigned)s) & 63u;
    } else {
        u = (((u ^ neg) >> ((unsigned)(s - 1) & 63u)) + 1u) >> 1;     /* (w + 1) >> 1 */
        u = (u ^ neg) - neg;                                             /* negated for a negative v */
    }
    return fx_s64(u);
}

/* sat32(a + rshift_round(v, s)): a term re-expressed s bits down (up for s < 0) and added to an int32, as
 * (3.4) and (2.13) add theirs. */
static __attribute__((noinline)) int32_t add_q32(int64_t v, int s, int32_t a)
{
    return fx_sat32(fx_s64((uint64_t)a + (uint64_t)rr(v, s)));
}

/* sat32(rshift_round(v, s)): v re-expressed s bits down (up for s < 0) and saturated to int32, exact for any
 * int64 v with s >= -32 and s <= 31, where Python's sat64 may act (a set-point, the switch's y_est): moved up,
 * sat32(v 2^k) = sat32(sat32(v) 2^k) (a v outside int32 saturates to its own side either way; an int32 v
 * times 2^k, k <= 32, is exact in int64), and so is sat32(sat64(v 2^k)); moved down, sat64(v + 2^(s-1)) only
 * acts for v > 2^63 - 2^(s-1) - 1, where both quotients are at least 2^(63-s) - 1 > INT32_MAX. */
static __attribute__((noinline)) int32_t q32(int64_t v, int s)
{
    return fx_sat32(rr(s < 0 ? fx_sat32(v) : v, s));
}

/* A converter count (absolute) relative to zero in Q s, saturated to int32: fx_align(count - zero, 0, s). */
static __attribute__((noinline)) int32_t count_q(int32_t count, int32_t zero, int s)
{
    return q32((int64_t)count - zero, -s);
}

/* A DAC count (absolute) in Q sU of gs, relative to its dac_zero, saturated to int32 (a limit of a checked
 * gain set fits; a held count is clamped to the limits next, which are int32, so saturating first agrees). */
static int32_t dac_q(const gainset_t *gs, int32_t dac)
{
    return count_q(dac, gs->dac_zero, gs->sU);
}

/* The output limits of gs in Q sU; (u - dac_zero) << sU fits int32 in a checked gain set. */
static __attribute__((noinline)) void load_limits(loop_q31_t *S, const gainset_t *gs)
{
    S->gs = gs;
    S->u_min_q = dac_q(gs, gs->u_min);
    S->u_max_q = dac_q(gs, gs->u_max);
}

static void zero_estimate(loop_q31_t *S)
{
    int i;

    for (i = 0; i < N_MAX; i++) {
        S->xhat[i] = 0;
    }
}

/* u_q <- clamp(u_rel), and the DAC count it rounds to; v is the int32 saturation of u_rel (the callers
 * saturate). The limits are int32, so clamping v gives what fx_clamp(u_rel, ...) does, in the same order
 * (lo first). */
static void set_output(loop_q31_t *S, int32_t v)
{
    S->u_q = v < S->u_min_q ? S->u_min_q : v > S->u_max_q ? S->u_max_q : v;
    S->dac_prev = q32(S->u_q, S->gs->sU);                  /* rshift_round of an int32 by sU >= 0: an int32 */
}

/* loop_init's work with reset_state once the order is in range: one copy for its callers (the unit starts
 * and loads a set, both at rest) */
static __attribute__((noinline)) void start(loop_q31_t *S, const gainset_t *gs)
{
    load_limits(S, gs);
    S->y0_q = 0;                /* loop_reset(S, dac_zero): the zero count is 0 in any Q */
    zero_estimate(S);
    set_output(S, 0);
}

int loop_init(loop_q31_t *S, const gainset_t *gs, int reset_state)
{
    if (gs->n < 1 || gs->n > N_MAX) {
        return LOOP_ERR_N;
    }
    if (reset_state) {
        start(S, gs);
    } else {
        load_limits(S, gs);
    }
    return LOOP_OK;
}

void loop_reset(loop_q31_t *S, int32_t dac)
{
    zero_estimate(S);
    loop_hold(S, dac);
}

void loop_hold(loop_q31_t *S, int32_t dac)
{
    set_output(S, dac_q(S->gs, dac));
}

void loop_set_setpoint(loop_q31_t *S, int64_t y0_q)
{
    S->y0_q = fx_sat32(y0_q);
}

void loop_load_setpoint(loop_q31_t *S, int64_t y0_q16)
{
    S->y0_q = q32(y0_q16, LOOP_SETPOINT_SHIFT - S->gs->sX);        /* sat32(align(y0_q16, 16, sX)), any y0_q16 */
}

/*
 * v, a Q s0 value relative to the count z0, as a Q s1 value relative to z1 (dz = z0 - z1, zdiff).
 * local_unit.loop.switch takes it through the absolute value, align(v + (z0 << s0), s0, s1) - (z1 << s1),
 * in exact integers. That equals align(v + (dz << s0), s0, s1): for s1 >= s0 the shift is exact, and for
 * s1 < s0 z1 << s1 = (z1 << s0) / 2^(s0 - s1) is whole, so it passes through the rounding shift. Range: in a
 * checked gain set (contract.gainset.parse and sdo_check: q_format 0..24, zeros in 0..2^bits - 1,
 * 2^bits << s <= 2^30 for each set's own sX and sU) |v + ((z0 - z1) << s0)| < 2^31 + 2^40, and when
 * s1 > s0 it is < 2^31 + 2^31 (z1 << s0 < z1 << s1 <= 2^30) and moves up by at most 24 bits; Python's
 * intermediates are below 2^56 as well. No step leaves int64 on either side (the plain sum is exact),
 * so the two agree, and the result is saturated to int32 as the callers need.
 */
static __attribute__((noinline)) int32_t rebase(int32_t v, int32_t dz, int s0, int s1)
{
    return q32(fx_s64((uint64_t)(int64_t)v + (uint64_t)rr(dz, -s0)), s0 - s1);
}

/* z0 - z1 of two zeros: exact for a checked set's (0..2^16 - 1), else modulo 2^32 (defined, not meaningful) */
static int32_t zdiff(int32_t z0, int32_t z1)
{
    return fx_s32((uint32_t)z0 - (uint32_t)z1);
}

/* gs models the plant in the states of a (local_unit.loop.same_model): the same n, Q-formats of A, B, C and
 * integers of B and C (q's first 2 n, packed for n) and of A (n x n from q + 4 n + 1, the last block). */
static int same_model(const gainset_t *a, const gainset_t *gs)
{
    int n = gs->n, i;

    if (n != a->n || a->sA != gs->sA || a->sB != gs->sB || a->sC != gs->sC) {
        return 0;
    }
    for (i = n * n + 4 * n; i >= 0; i--) {          /* F and K (q[2 n] .. q[4 n]) may differ */
        if ((unsigned)(i - 2 * n) > 2u * (unsigned)n && a->q[i] != gs->q[i]) {     /* i outside 2 n .. 4 n */
            return 0;
        }
    }
    return 1;
}

static int64_t output(const loop_q31_t *S, const int32_t *x);
static void settle(loop_q31_t *S, int32_t yq, int k);

/* loop_switch, and with general 0 loop_apply's switch (an order in range, the same zeros, y0 left to the
 * caller): always_inline, so each keeps only its own path (the unit links the second alone) */
static inline __attribute__((always_inline)) int switch_set(loop_q31_t *S, const gainset_t *gs, int general)
{
    const gainset_t *old = S->gs;
    int same, dX = old->sX - gs->sX, dU = old->sU - gs->sU;     /* dU here: -8 B against at its use */
    int32_t y_est = 0, u;

    if (general && (gs->n < 1 || gs->n > N_MAX)) {
        return LOOP_ERR_N;
    }
    same = same_model(old, gs);
    if (same) {         /* the same model: the estimate re-expressed (the first n) */
        int32_t *x = S->xhat, *end = x + gs->n;

        do {                                        /* n >= 1, as dot's */
            *x = q32(*x, dX);
        } while (++x != end);
    } else {            /* C xhat of the running set (its C x0's chain: xhat is int32 as x0 is) in the new sX;
                         * moved up (dX < 0) it may leave int64: q32 saturates as Python's sat32 of align */
        y_est = q32(output(S, S->xhat), dX);
        zero_estimate(S);
    }
    if (general) {
        S->y0_q = rebase(S->y0_q, zdiff(old->adc_zero, gs->adc_zero), old->sX, gs->sX);
        u = rebase(S->u_q, zdiff(old->dac_zero, gs->dac_zero), old->sU, gs->sU);
    } else {            /* rebase(u_q, 0, ...) with the same dac_zero */
        u = q32(S->u_q, dU);
    }
    load_limits(S, gs);
    set_output(S, u);
    if (!same) {        /* the new observer's rest for the output held and y_est (the same adc_zero) */
        settle(S, y_est, 4 * gs->n);   /* SETTLE_PASSES * n: n of the set, the same passes at every N_MAX */
    }
    return LOOP_OK;
}

int loop_switch(loop_q31_t *S, const gainset_t *gs)
{
    return switch_set(S, gs, 1);
}

void loop_apply(loop_q31_t *S, const gainset_t *gs)
{
    if (!S->gs) {
        start(S, gs);
    } else {
        (void)switch_set(S, gs, 0);
    }
}

/* acc0 + sum_j a[j] x[j], j < n: a row of A (or C) times x, added to acc0 (fx_mac's chain). */
static __attribute__((noinline)) int64_t dot(int64_t acc0, const int32_t *a, const int32_t *x, int n)
{
    uint64_t acc = (uint64_t)acc0;

    do {                                            /* n >= 1: loop_init and loop_switch refuse others */
        acc += (uint64_t)fx_mul(*a++, *x++);
    } while (--n);
    return fx_s64(acc);
}

/* x0 = A xhat + B u(l-1), in Q sX (the prediction half of (3.4)). */
static void predict(loop_q31_t *S)
{
    const gainset_t *gs = S->gs;
    const int32_t *row = gs_A(gs), *B = gs->q;
    int n = gs->n, i = 0;

    do {                                            /* n >= 1, as dot's */
        int64_t acc = dot(rr(fx_mul(B[i], S->dac_prev), gs->sB - gs->sA - gs->sX),
                          row, S->xhat, n);                                 /* Q(sA + sX) */

        S->x0[i] = q32(acc, gs->sA);                                        /* Q sX */
        row += n;
    } while (++i < n);
}

/* k sat32(a - b): a gain of (2.12) times a difference of two int32. a - b on words: r = a - b modulo 2^32
 * overflowed iff a and b differ in sign and r's sign is not a's; then INT32_MAX, or INT32_MIN for a
 * negative a. */
static __attribute__((noinline)) int64_t kdiff(int32_t k, int32_t a, int32_t b)
{
    uint32_t ua = (uint32_t)a, r = ua - (uint32_t)b;

    if (((ua ^ (uint32_t)b) & (ua ^ r)) >> 31) {
        r = 0x7FFFFFFFu + (ua >> 31);
    }
    return fx_mul(k, fx_s32(r));
}

/* xhat(l) = x0(l) + F innov (3.4), and du of (2.12), K1 sat32(y0 - y) - sum_i K(i+1) sat32(xhat_i(l) -
 * xhat_i(l-1)) (yq: y in Q sX; coast and settle's passes drop du). K is the block after F (found by an add:
 * an offset of 3 n words would be a multiply, see the MULS trace test). */
static __attribute__((noinline)) int64_t observe(loop_q31_t *S, int32_t innov, int32_t yq)
{
    const gainset_t *gs = S->gs;
    const int32_t *F = gs_F(gs), *K = F + gs->n, *x0 = S->x0;
    int32_t *x = S->xhat, *end = x + gs->n;
    uint64_t du = (uint64_t)kdiff(*K, S->y0_q, yq);                         /* Q(sK + sX) */

    do {                                            /* n >= 1, as dot's */
        int32_t x_new = add_q32(fx_mul(*F++, innov), gs->sF, *x0++), x_old = *x;

        *x++ = x_new;
        du -= (uint64_t)kdiff(*++K, x_new, x_old);                              /* fx_msub */
    } while (x != end);
    return fx_s64(du);
}

/* predict, then xhat = x0: observe with no innovation (rshift_round(F 0, sF) = 0, so xhat_i(l) = sat32(x0_i) =
 * x0_i; its du goes unused) */
void loop_coast(loop_q31_t *S)
{
    predict(S);
    (void)observe(S, 0, 0);
}

/* C x of S's gain set, Q sX (x in Q sX): local_unit.loop._output */
static __attribute__((noinline)) int64_t output(const loop_q31_t *S, const int32_t *x)
{
    const gainset_t *gs = S->gs;

    return rr(dot(0, gs_C(gs), x, gs->n), gs->sC);
}

/* One pass of the observer (3.4) on yq (y in Q sX): predict, the innovation sat32(yq - C x0), Q sX, and
 * observe; du of (2.12) returned */
static __attribute__((noinline)) int64_t pass(loop_q31_t *S, int32_t yq)
{
    predict(S);
    return observe(S, fx_sat32(fx_s64((uint64_t)(int64_t)yq - (uint64_t)output(S, S->x0))), yq);
}

/* k >= 1 passes of the observer (3.4) on the one output yq with u(l-1) held (local_unit.loop._settle) */
static void settle(loop_q31_t *S, int32_t yq, int k)
{
    do {
        (void)pass(S, yq);
    } while (--k);
}

void loop_resume(loop_q31_t *S, int32_t adc)
{
    const gainset_t *gs = S->gs;

    settle(S, count_q(adc, gs->adc_zero, gs->sX), LOOP_RESUME_PASSES);
}

int32_t loop_step(loop_q31_t *S, int32_t adc)
{
    const gainset_t *gs = S->gs;
    int32_t yq = count_q(adc, gs->adc_zero, gs->sX);                         /* Q sX */
    int64_t du = pass(S, yq);                                                   /* Q(sK + sX) */

    set_output(S, add_q32(du, gs->sK + gs->sX - gs->sU, S->u_q));                     /* Q sU */
    /* u_q is clamped to the limits (u - dac_zero) << sU, whole multiples of 2^sU, so its rounding dac_prev
     * stays in u_min - dac_zero .. u_max - dac_zero: the sum is in u_min .. u_max, inside the DAC's 16 bits
     * for a checked gain set (sdo_check, contract.gainset.parse), and needs no 64 bits */
    return S->dac_prev + gs->dac_zero;
}
