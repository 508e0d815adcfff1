/*
 * app.c - the unit of app.h, INTERIM: the API is final, the behaviour still the stand-in
 * (no SYNC deadline, no fault counters, no safe output; acks are not produced yet).
 */
#include "app.h"

#include "fixed.h"

#define NMT_BOOTUP 0x00u
#define NMT_OPERATIONAL 0x05u
#define NMT_PREOPERATIONAL 0x7Fu

int app_init(app_t *a, uint8_t node, const gainset_t *gs, int64_t y0_q16, uint8_t fault_limit)
{
    if (node < FRAME_NODE_MIN || node > FRAME_NODE_MAX || fault_limit < 1) {
        return APP_ERR_ARG;
    }
    a->node = node;
    a->fault_limit = fault_limit;
    a->dac_counter = 0;
    a->n_stage = 0;
    a->n_ack = 0;
    a->y0_q16 = y0_q16;
    a->loop.gs = 0;
    (void)e2e_rx_init(&a->adc_rx, frames_data_id(FRAME_ADC_BASE + node), APP_MAX_DELTA);
    if (gs) {
        (void)app_stage(a, gs, 0, 0);
    }
    return APP_OK;
}

gainset_t *app_staging(app_t *a)
{
    return a->loop.gs == &a->buf[0] ? &a->buf[1] : &a->buf[0];
}

int app_stage(app_t *a, const gainset_t *gs, uint32_t apply_at, int has_apply_at)
{
    if (a->n_stage == APP_STAGE_MAX) {
        return APP_R_REJECTED;
    }
    a->stage[a->n_stage].v.gs = gs;
    a->stage[a->n_stage].kind = APP_STAGE_GAINSET;
    a->stage[a->n_stage].apply_at = apply_at;
    a->stage[a->n_stage].has_apply_at = (uint8_t)(has_apply_at != 0);
    a->n_stage++;
    return APP_R_NONE;
}

int app_stage_setpoint(app_t *a, int64_t y0_q16, uint32_t apply_at, int has_apply_at)
{
    (void)apply_at;
    (void)has_apply_at;
    a->y0_q16 = y0_q16;
    if (a->loop.gs) {
        loop_set_setpoint(&a->loop, fx_align(y0_q16, 16, a->loop.gs->sX));
    }
    return APP_R_NONE;
}

/* The sample boundary: a staged set replaces the running one (bumplessly). */
static void boundary(app_t *a)
{
    uint8_t i;

    for (i = 0; i < a->n_stage; i++) {
        const gainset_t *gs = a->stage[i].v.gs;
        int rc;

        if (gs->node != a->node) {
            continue;
        }
        rc = a->loop.gs ? loop_switch(&a->loop, gs) : loop_init(&a->loop, gs, 1);
        if (rc == LOOP_OK) {
            loop_set_setpoint(&a->loop, fx_align(a->y0_q16, 16, gs->sX));
        }
    }
    a->n_stage = 0;
}

static void dac_frame(app_t *a, int32_t dac, uint16_t sample, uint8_t status, can_frame_t *out)
{
    frame_t f = {0};

    f.kind = FRAME_DAC;
    f.node = a->node;
    f.value = (uint16_t)dac;
    f.sample = sample;
    f.counter = a->dac_counter;
    f.status = status;
    if (a->loop.u_q == a->loop.u_min_q || a->loop.u_q == a->loop.u_max_q) {
        f.status |= FRAME_DAC_SATURATED;
    }
    f.version = (uint16_t)(a->loop.gs->version & 0xFFFFu);
    a->dac_counter = (uint8_t)((a->dac_counter + 1u) & 0x0Fu);
    (void)frames_encode_pdo(&f, out);
}

int app_on_frame(app_t *a, const can_frame_t *in, can_frame_t out[APP_OUT_MAX])
{
    frame_t f;
    uint8_t node;
    int32_t dac;
    uint32_t adc_max;

    if (frames_kind_of(in->id, &node) != FRAME_ADC || node != a->node) {
        return 0;                                   /* not ours */
    }
    if (frames_decode_pdo(in->id, in->data, in->len, 0, &f) != FRAME_OK
        || !E2E_ACCEPTED(e2e_rx_check(&a->adc_rx, in->data, in->len))) {
        return 0;
    }
    boundary(a);
    if (!a->loop.gs) {
        return 0;
    }
    adc_max = a->loop.gs->adc_bits >= 16 ? 0xFFFFu : (1u << a->loop.gs->adc_bits) - 1u;
    if ((f.status & (FRAME_ADC_OVERRANGE | FRAME_ADC_SENSOR_FAULT)) || f.value > adc_max) {
        loop_coast(&a->loop);
        dac = a->loop.dac_prev + a->loop.gs->dac_zero;
        dac_frame(a, dac, f.sample, FRAME_DAC_HELD, &out[0]);
        return 1;
    }
    dac = loop_step(&a->loop, f.value);
    dac_frame(a, dac, f.sample, 0, &out[0]);
    return 1;
}

int app_expire(app_t *a, can_frame_t out[APP_OUT_MAX])
{
    (void)a;
    (void)out;
    return 0;
}

int app_take_ack(app_t *a, app_ack_t *ack)
{
    (void)a;
    (void)ack;
    return 0;
}

void app_count(app_t *a, int fault)
{
    if (fault >= 0 && fault < APP_FAULTS && a->faults[fault] < INT32_MAX) {
        a->faults[fault]++;
    }
}

void app_heartbeat(const app_t *a, int boot, can_frame_t *out)
{
    frame_t f = {0};

    f.kind = FRAME_HEARTBEAT;
    f.node = a->node;
    f.state = boot ? NMT_BOOTUP : a->loop.gs || a->n_stage ? NMT_OPERATIONAL : NMT_PREOPERATIONAL;
    (void)frames_encode_heartbeat(&f, out);
}
