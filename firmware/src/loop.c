/*
 * loop.c - velocity form of (2.14) with the observer (3.4), bit-exact with local_unit/loop.py.
 *
 * Every sum of products is an int64 accumulator (fx_mac), shifted once and saturated
 * to int32. Storing the clamped u is the anti-windup: the integral never runs past
 * the limits.
 */
#include "loop.h"

#include "fixed.h"

/* A DAC count (absolute) in Q sU of gs, relative to its dac_zero. */
static __attribute__((noinline)) int64_t dac_q(const gainset_t *gs, int32_t dac)
{
    return fx_rshift_round((int64_t)dac - gs->dac_zero, -(int)gs->sU);       /* fx_align(.., 0, sU) */
}

/* The output limits of gs in Q sU; (u - dac_zero) << sU fits int32 in a checked gain set. */
static void load_limits(loop_q31_t *S, const gainset_t *gs)
{
    S->gs = gs;
    S->u_min_q = fx_sat32(dac_q(gs, gs->u_min));
    S->u_max_q = fx_sat32(dac_q(gs, gs->u_max));
}

static void zero_estimate(loop_q31_t *S)
{
    int i;

    for (i = 0; i < N_MAX; i++) {
        S->xhat[i] = 0;
    }
}

/* u_q <- clamp(u_rel), and the DAC count it rounds to. The limits are int32, so clamping the int32
 * saturation of u_rel gives what fx_clamp(u_rel, ...) does, in the same order (lo first). */
static void set_output(loop_q31_t *S, int64_t u_rel)
{
    int32_t v = fx_sat32(u_rel);

    S->u_q = v < S->u_min_q ? S->u_min_q : v > S->u_max_q ? S->u_max_q : v;
    S->dac_prev = (int32_t)fx_rshift_round(S->u_q, S->gs->sU);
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

/* v, a Q s0 value relative to z0 (a count), as a Q s1 value relative to z1: through the absolute value. */
static int64_t rebase(int64_t v, int32_t z0, int s0, int32_t z1, int s1)
{
    v = fx_align(fx_add64(v, fx_align(z0, 0, s0)), s0, s1);
    return fx_sub64(v, fx_align(z1, 0, s1));
}

int loop_switch(loop_q31_t *S, const gainset_t *gs)
{
    const gainset_t *old = S->gs;
    int i;

    if (gs->n < 1 || gs->n > N_MAX) {
        return LOOP_ERR_N;
    }
    if (gs->n == old->n) {
        for (i = 0; i < gs->n; i++) {
            S->xhat[i] = fx_sat32(fx_align(S->xhat[i], old->sX, gs->sX));
        }
    } else {
        zero_estimate(S);
    }
    S->y0_q = fx_sat32(rebase(S->y0_q, old->adc_zero, old->sX, gs->adc_zero, gs->sX));
    load_limits(S, gs);
    set_output(S, rebase(S->u_q, old->dac_zero, old->sU, gs->dac_zero, gs->sU));
    return LOOP_OK;
}

/* x0 = A xhat + B u(l-1), in Q sX (the prediction half of (3.4)). */
static void predict(loop_q31_t *S)
{
    const gainset_t *gs = S->gs;
    int n = gs->n, sA = gs->sA;
    int i, j;

    for (i = 0; i < n; i++) {
        const int32_t *row = &gs->A[i * n];
        int64_t acc = 0;

        for (j = 0; j < n; j++) {
            acc = fx_mac(acc, row[j], S->xhat[j]);                          /* Q(sA + sX) */
        }
        acc = fx_add64(acc, fx_align(fx_mul(gs->B[i], S->dac_prev), gs->sB, sA + gs->sX));
        S->x0[i] = fx_sat32(fx_rshift_round(acc, sA));                      /* Q sX */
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

/* xhat(l) = x0(l) + F innov (3.4), and du of (2.12) less its K1 term (given as du), Q(sK + sX). */
static __attribute__((noinline)) int64_t correct(loop_q31_t *S, int32_t innov, int64_t du)
{
    const gainset_t *gs = S->gs;
    int i;

    for (i = 0; i < gs->n; i++) {    /* x0 read after the products: fewer int64 live across the calls */
        int32_t x_new = fx_sat32(fx_add64(fx_rshift_round(fx_mul(gs->F[i], innov), gs->sF), S->x0[i]));
        int64_t p = fx_mul(gs->K[i + 1], fx_sat32((int64_t)x_new - S->xhat[i]));

        S->xhat[i] = x_new;
        du = fx_sub64(du, p);                                               /* fx_msub */
    }
    return du;
}

int32_t loop_step(loop_q31_t *S, int32_t adc)
{
    const gainset_t *gs = S->gs;
    int32_t yq = fx_sat32(fx_align((int64_t)adc - gs->adc_zero, 0, gs->sX));   /* Q sX */
    int64_t acc = 0, du;
    int i;

    predict(S);
    for (i = 0; i < gs->n; i++) {
        acc = fx_mac(acc, gs->C[i], S->x0[i]);                              /* Q(sC + sX) */
    }
    du = fx_mul(gs->K[0], fx_sat32((int64_t)S->y0_q - yq));                 /* Q(sK + sX): 0 + a product */
    du = correct(S, fx_sat32(fx_sub64(yq, fx_rshift_round(acc, gs->sC))), du);   /* the innovation, Q sX */
    set_output(S, fx_add64(S->u_q, fx_rshift_round(du, gs->sK + gs->sX - gs->sU)));  /* Q sU */
    return fx_sat32((int64_t)S->dac_prev + gs->dac_zero);
}
