/*
 * loop.c - velocity form of (2.14) with the observer (3.4), bit-exact with local_unit/loop.py.
 *
 * Every sum of products is an int64 accumulator (fx_mac), shifted once and saturated
 * to int32. Storing the clamped u is the anti-windup: the integral never runs past
 * the limits.
 */
#include "loop.h"

#include "fixed.h"

/* sat32(a + rshift_round(v, s)), the sum saturated at int64 first (the same int32, see fixed.c): a term
 * re-expressed s bits down (up for s < 0) and added to an int32, as (3.4) and (2.13) add theirs. */
static __attribute__((noinline)) int32_t add_q32(int64_t v, int s, int32_t a)
{
    return fx_sat32(fx_add64(a, fx_rshift_round(v, s)));
}

/* sat32(rshift_round(v, s)): v re-expressed s bits down (up for s < 0) and saturated to int32. */
static __attribute__((noinline)) int32_t q32(int64_t v, int s)
{
    return fx_sat32(fx_rshift_round(v, s));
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

int loop_init(loop_q31_t *S, const gainset_t *gs, int reset_state)
{
    if (gs->n < 1 || gs->n > N_MAX) {
        return LOOP_ERR_N;
    }
    load_limits(S, gs);
    if (reset_state) {
        S->y0_q = 0;
        loop_reset(S, gs->dac_zero);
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

/*
 * v, a Q s0 value relative to the count z0, as a Q s1 value relative to z1. local_unit.loop.switch takes
 * it through the absolute value, align(v + (z0 << s0), s0, s1) - (z1 << s1), in exact integers. That
 * equals align(v + ((z0 - z1) << s0), s0, s1): for s1 >= s0 the shift is exact, and for s1 < s0
 * z1 << s1 = (z1 << s0) / 2^(s0 - s1) is whole, so it passes through the rounding shift. Range: in a
 * checked gain set (contract.gainset.parse and sdo_check: q_format 0..24, zeros in 0..2^bits - 1,
 * 2^bits << s <= 2^30 for each set's own sX and sU) |v + ((z0 - z1) << s0)| < 2^31 + 2^40, and when
 * s1 > s0 it is < 2^31 + 2^31 (z1 << s0 < z1 << s1 <= 2^30) and moves up by at most 24 bits; Python's
 * intermediates are below 2^56 as well. No step saturates at int64 on either side, so the two agree,
 * and the result is saturated to int32 as the callers need.
 */
static int32_t rebase(int32_t v, int32_t z0, int32_t z1, int s0, int s1)
{
    return q32(fx_add64(v, fx_rshift_round((int64_t)z0 - z1, -s0)), s0 - s1);
}

int loop_switch(loop_q31_t *S, const gainset_t *gs)
{
    const gainset_t *old = S->gs;
    int i;

    if (gs->n < 1 || gs->n > N_MAX) {
        return LOOP_ERR_N;
    }
    for (i = 0; i < N_MAX; i++) {   /* the same order: re-expressed (the first n), else zeroed */
        S->xhat[i] = gs->n != old->n ? 0 : i < gs->n ? q32(S->xhat[i], old->sX - gs->sX) : S->xhat[i];
    }
    S->y0_q = rebase(S->y0_q, old->adc_zero, gs->adc_zero, old->sX, gs->sX);
    load_limits(S, gs);
    set_output(S, rebase(S->u_q, old->dac_zero, gs->dac_zero, old->sU, gs->sU));
    return LOOP_OK;
}

/* sum_j a[j] x[j], j < n, saturated at int64 after each product (fx_mac): a row of A (or C) times x. */
static __attribute__((noinline)) int64_t dot(const int32_t *a, const int32_t *x, int n)
{
    int64_t acc = 0;
    int j;

    for (j = 0; j < n; j++) {
        acc = fx_add64(acc, fx_mul(a[j], x[j]));                            /* fx_mac */
    }
    return acc;
}

/* x0 = A xhat + B u(l-1), in Q sX (the prediction half of (3.4)). */
static void predict(loop_q31_t *S)
{
    const gainset_t *gs = S->gs;
    const int32_t *row = gs_A(gs), *B = gs->q;
    int n = gs->n, i;

    for (i = 0; i < n; i++, row += n) {
        int64_t acc = fx_add64(fx_align(fx_mul(B[i], S->dac_prev), gs->sB, gs->sA + gs->sX),
                               dot(row, S->xhat, n));                          /* Q(sA + sX) */

        S->x0[i] = q32(acc, gs->sA);                                        /* Q sX */
    }
}

void loop_coast(loop_q31_t *S)
{
    int i;

    predict(S);
    for (i = 0; i < S->gs->n; i++) {
        S->xhat[i] = S->x0[i];
    }
}

/* sat32(a - b) */
static __attribute__((noinline)) int32_t diff32(int32_t a, int32_t b)
{
    return fx_sat32((int64_t)a - b);
}

/* xhat(l) = x0(l) + F innov (3.4), then du of (2.12) with K1 (y0 - y) first (yq: y in Q sX) and u of (2.13);
 * gs is S->gs, passed in so that it is not read again after the calls. */
static void correct(loop_q31_t *S, const gainset_t *gs, int32_t innov, int32_t yq)
{
    const int32_t *F = gs_F(gs), *K = F + gs->n;
    int64_t du = fx_mul(K[0], diff32(S->y0_q, yq));                  /* Q(sK + sX): 0 + a product */
    int i;

    for (i = 0; i < gs->n; i++) {    /* x0 read after the products: fewer int64 live across the calls */
        int32_t x_new = add_q32(fx_mul(F[i], innov), gs->sF, S->x0[i]);
        int32_t dx = diff32(x_new, S->xhat[i]);
        int64_t p;

        S->xhat[i] = x_new;
        p = fx_mul(K[i + 1], dx);                 /* K read after the calls: fewer values live across them */
        du = fx_add64(du, -p);                        /* fx_msub: |p| <= 2^62, the negation fits */
    }
    set_output(S, add_q32(du, gs->sK + gs->sX - gs->sU, S->u_q));                     /* Q sU */
}

int32_t loop_step(loop_q31_t *S, int32_t adc)
{
    const gainset_t *gs = S->gs;
    int32_t yq = count_q(adc, gs->adc_zero, gs->sX);                         /* Q sX */
    int64_t cx;

    predict(S);
    cx = fx_rshift_round(dot(gs_C(gs), S->x0, gs->n), gs->sC);                           /* C x0, Q sX */
    correct(S, gs, fx_sat32(fx_add64((int64_t)yq + 1, ~cx)), yq);  /* the innovation sat64(yq - cx): ~cx = -cx - 1 fits */
    /* u_q is clamped to the limits (u - dac_zero) << sU, whole multiples of 2^sU, so its rounding dac_prev
     * stays in u_min - dac_zero .. u_max - dac_zero: the sum is in u_min .. u_max, inside the DAC's 16 bits
     * for a checked gain set (sdo_check, contract.gainset.parse), and needs no 64 bits */
    return S->dac_prev + gs->dac_zero;
}
