/*
 * app.c - the interim unit of app.h.
 */
#include "app.h"

#define NMT_BOOTUP 0x00u
#define NMT_OPERATIONAL 0x05u
#define NMT_PREOPERATIONAL 0x7Fu

void app_init(app_t *a, uint8_t node, const gainset_t *gs, int32_t y0_q)
{
    a->node = node;
    a->loaded = 0;
    a->dac_counter = 0;
    a->adc_max = 0;
    a->y0_q = y0_q;
    a->loop.gs = 0;
    a->staged = gs;
    (void)e2e_rx_init(&a->adc_rx, frames_data_id(FRAME_ADC_BASE + node), 3);
}

gainset_t *app_staging(app_t *a)
{
    return a->loaded && a->loop.gs == &a->buf[0] ? &a->buf[1] : &a->buf[0];
}

void app_stage(app_t *a, const gainset_t *gs)
{
    a->staged = gs;
}

/* The sample boundary: a complete staged set replaces the running one (bumplessly). */
static void boundary(app_t *a)
{
    const gainset_t *gs = a->staged;
    int rc;

    if (!gs) {
        return;
    }
    a->staged = 0;
    if (gs->node != a->node) {
        return;
    }
    if (a->loaded) {
        rc = loop_switch(&a->loop, gs);
    } else {
        rc = loop_init(&a->loop, gs, 1);
        loop_set_setpoint(&a->loop, a->y0_q);
    }
    if (rc == LOOP_OK) {
        a->loaded = 1;
        a->adc_max = (uint16_t)(gs->adc_bits >= 16 ? 0xFFFFu : (1u << gs->adc_bits) - 1u);
    }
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

int app_on_frame(app_t *a, const can_frame_t *in, can_frame_t *out)
{
    frame_t f;
    uint8_t node;
    int32_t dac;

    if (frames_kind_of(in->id, &node) != FRAME_ADC || node != a->node) {
        return 0;                                   /* not ours */
    }
    if (frames_decode_pdo(in->id, in->data, in->len, 0, &f) != FRAME_OK
        || !E2E_ACCEPTED(e2e_rx_check(&a->adc_rx, in->data, in->len))) {
        return 0;
    }
    boundary(a);
    if (!a->loaded) {
        return 0;
    }
    if ((f.status & (FRAME_ADC_OVERRANGE | FRAME_ADC_SENSOR_FAULT)) || f.value > a->adc_max) {
        loop_coast(&a->loop);
        dac = a->loop.dac_prev + a->loop.gs->dac_zero;
        dac_frame(a, dac, f.sample, FRAME_DAC_HELD, out);
        return 1;
    }
    dac = loop_step(&a->loop, f.value);
    dac_frame(a, dac, f.sample, 0, out);
    return 1;
}

void app_heartbeat(const app_t *a, int boot, can_frame_t *out)
{
    frame_t f = {0};

    f.kind = FRAME_HEARTBEAT;
    f.node = a->node;
    f.state = boot ? NMT_BOOTUP : a->loaded || a->staged ? NMT_OPERATIONAL : NMT_PREOPERATIONAL;
    (void)frames_encode_heartbeat(&f, out);
}
