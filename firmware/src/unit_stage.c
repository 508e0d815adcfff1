/*
 * unit_stage.c - the sample boundary of app.h: staged items, acks, and the frames a
 * closing sample sends (twin of local_unit/unit.py: Unit.stage, _boundary, _step,
 * _faulty, _dac, _emcy; local_unit/rings.py: StageBox, AckQueue; staged.py: refusal).
 */
#include "app.h"

#include "fixed.h"
#include "unit.h"

#define SERIAL_HALF 0x80000000u         /* apply_at <= l: l - apply_at, mod 2^32, below half the range */

void unit_load_setpoint(app_t *a)
{
    loop_set_setpoint(&a->loop, fx_align(a->y0_q16, 16, a->loop.gs->sX));
}

/* AckQueue.push: a full ring drops the new ack and counts it. */
static void push_ack(app_t *a, uint8_t kind, uint8_t reason, int64_t value, uint32_t sample)
{
    app_ack_t *k;
    unsigned i = a->ack_head + a->n_ack;

    if (a->n_ack == APP_ACK_MAX) {
        a->ack_dropped += a->ack_dropped < FX_INT32_MAX;
        return;
    }
    k = &a->ack[i >= APP_ACK_MAX ? i - APP_ACK_MAX : i];
    k->value = value;
    k->sample = sample;
    k->kind = kind;
    k->ok = reason == APP_R_NONE;
    k->reason = reason;
    a->n_ack++;
}

int app_take_ack(app_t *a, app_ack_t *ack)
{
    if (!a->n_ack) {
        return 0;
    }
    *ack = a->ack[a->ack_head];
    a->ack_head = (uint8_t)(a->ack_head + 1u == APP_ACK_MAX ? 0u : a->ack_head + 1u);
    a->n_ack--;
    return 1;
}

/* Unit._apply_gainset with staged.refusal (and the order this build holds): switch bumplessly, or refuse. */
static void apply_gainset(app_t *a, const gainset_t *gs, uint32_t l)
{
    const gainset_t *run = a->loop.gs;
    int64_t value = 0;
    uint8_t reason = APP_R_NONE;

    if (gs->node != a->node) {
        reason = APP_R_NODE;
        value = gs->node;
    } else if (run && gs->version <= run->version) {
        reason = APP_R_REPLAY;
        value = (int64_t)gs->version;
    } else if (run && (gs->adc_bits != run->adc_bits || gs->adc_zero != run->adc_zero
                       || gs->dac_bits != run->dac_bits || gs->dac_zero != run->dac_zero)) {
        reason = APP_R_IO;
    } else if (gs->n < 1 || gs->n > N_MAX) {
        reason = APP_R_DIMENSIONS;
        value = gs->n;
    }
    if (reason != APP_R_NONE) {
        app_count(a, APP_F_REJECTED_GAINSET);
        push_ack(a, APP_STAGE_GAINSET, reason, value, l);
        return;
    }
    (void)(run ? loop_switch(&a->loop, gs) : loop_init(&a->loop, gs, 1));
    unit_load_setpoint(a);
    push_ack(a, APP_STAGE_GAINSET, APP_R_NONE, (int64_t)gs->version, l);
}

/* StageBox.put; a full box refuses at once (an ack, and a gain set is counted), as Unit.stage does. */
static int put(app_t *a, const app_item_t *item)
{
    if (a->n_stage == APP_STAGE_MAX) {
        if (item->kind == APP_STAGE_GAINSET) {
            app_count(a, APP_F_REJECTED_GAINSET);
        }
        push_ack(a, item->kind, APP_R_REJECTED, 0, a->last_sample);
        return APP_R_REJECTED;
    }
    a->stage[a->n_stage++] = *item;
    return APP_R_NONE;
}

int app_stage(app_t *a, const gainset_t *gs, uint32_t apply_at, int has_apply_at)
{
    app_item_t item;

    if (!a->loop.gs) {                  /* pre-operational: no sample boundary to wait for */
        apply_gainset(a, gs, a->last_sample);
        return a->loop.gs ? APP_R_NONE : a->ack[a->ack_head].reason;
    }
    item.v.gs = gs;
    item.apply_at = apply_at;
    item.kind = APP_STAGE_GAINSET;
    item.has_apply_at = has_apply_at != 0;
    return put(a, &item);
}

int app_stage_setpoint(app_t *a, int64_t y0_q16, uint32_t apply_at, int has_apply_at)
{
    app_item_t item;

    item.v.y0_q16 = y0_q16;
    item.apply_at = apply_at;
    item.kind = APP_STAGE_SETPOINT;
    item.has_apply_at = has_apply_at != 0;
    return put(a, &item);
}

gainset_t *app_staging(app_t *a)
{
    int b, i;

    for (b = 0; b < 2; b++) {
        int used = a->loop.gs == &a->buf[b];

        for (i = 0; i < a->n_stage; i++) {
            used |= a->stage[i].kind == APP_STAGE_GAINSET && a->stage[i].v.gs == &a->buf[b];
        }
        if (!used) {
            return &a->buf[b];
        }
    }
    return 0;
}

/* StageBox.take_due: the oldest item due at l, removed into *item; 0 if none is. */
static int take_due(app_t *a, uint32_t l, app_item_t *item)
{
    int i, j;

    for (i = 0; i < a->n_stage; i++) {
        if (!a->stage[i].has_apply_at || l - a->stage[i].apply_at < SERIAL_HALF) {
            *item = a->stage[i];
            for (j = i + 1; j < a->n_stage; j++) {
                a->stage[j - 1] = a->stage[j];
            }
            a->n_stage--;
            return 1;
        }
    }
    return 0;
}

/* Unit._emcy: an EMCY frame with the fault total (sent saturated) and sample l. */
static int emcy(app_t *a, uint16_t code, uint8_t mode, uint32_t l, can_frame_t *out)
{
    frame_t f = {0};
    uint32_t sum = 0;
    int i;

    for (i = 0; i < APP_FAULTS; i++) {
        sum += (uint32_t)a->faults[i];
        sum = sum > 0xFFFFu ? 0xFFFFu : sum;
    }
    f.kind = FRAME_EMCY;
    f.node = a->node;
    f.code = code;
    f.reg = code ? 0x11u : 0u;
    f.faults = sum;
    f.sample = (uint16_t)l;
    f.mode = mode;
    (void)frames_encode_emcy(&f, out);
    return 1;
}

/* Unit._boundary: apply what is due at l; an EMCY 0xFF20 if a gain set was refused since the last one. */
static int boundary(app_t *a, uint32_t l, can_frame_t *out)
{
    app_item_t item;

    while (take_due(a, l, &item)) {
        if (item.kind == APP_STAGE_GAINSET) {
            apply_gainset(a, item.v.gs, l);
        } else {
            a->y0_q16 = item.v.y0_q16;
            unit_load_setpoint(a);
            push_ack(a, APP_STAGE_SETPOINT, APP_R_NONE, item.v.y0_q16, l);
        }
    }
    if (a->faults[APP_F_REJECTED_GAINSET] == a->rejected_seen) {
        return 0;
    }
    a->rejected_seen = a->faults[APP_F_REJECTED_GAINSET];
    return emcy(a, APP_EMCY_GAINSET_REJECTED, a->mode, l, out);
}

/* Unit._dac and _close: the sample's one DAC frame, then the sample is closed. */
static int close_sample(app_t *a, int32_t dac, can_frame_t *out)
{
    const loop_q31_t *S = &a->loop;
    frame_t f = {0};

    f.kind = FRAME_DAC;
    f.node = a->node;
    f.value = (uint16_t)dac;
    f.sample = (uint16_t)a->open_sample;
    f.counter = a->dac_counter;
    f.status = (uint8_t)((a->mode == APP_MODE_SAFE ? FRAME_DAC_SAFE : 0u)
                         | (a->mode == APP_MODE_HOLD ? FRAME_DAC_HELD : 0u)
                         | (S->u_q == S->u_min_q || S->u_q == S->u_max_q ? FRAME_DAC_SATURATED : 0u));
    f.version = (uint16_t)S->gs->version;
    a->dac_counter = (uint8_t)((a->dac_counter + 1u) & 0x0Fu);
    (void)frames_encode_pdo(&f, out);
    a->last_sample = a->open_sample;
    a->started = 1;
    a->is_open = 0;
    return 1;
}

int unit_step(app_t *a, int32_t adc, can_frame_t *out)
{
    uint32_t l = a->open_sample;
    int n = boundary(a, l, out);
    int32_t dac;

    if (a->mode == APP_MODE_SAFE) {
        n += emcy(a, APP_EMCY_NO_ERROR, APP_MODE_NORMAL, l, &out[n]);
    }
    a->mode = APP_MODE_NORMAL;
    a->consecutive = 0;
    dac = loop_step(&a->loop, adc);
    return n + close_sample(a, dac, &out[n]);
}

int unit_faulty(app_t *a, int fault, can_frame_t *out)
{
    loop_q31_t *S = &a->loop;
    uint32_t l = a->open_sample;
    int n;

    if (!a->is_open) {
        return 0;
    }
    n = boundary(a, l, out);
    app_count(a, fault);
    if (a->consecutive < a->fault_limit) {
        a->consecutive++;
    }
    if (a->consecutive >= a->fault_limit) {
        if (a->mode != APP_MODE_SAFE) {
            loop_hold(S, S->gs->u_safe);
            n += emcy(a, APP_EMCY_SAFE_OUTPUT, APP_MODE_SAFE, l, &out[n]);
        }
        a->mode = APP_MODE_SAFE;
    } else {
        a->mode = APP_MODE_HOLD;
    }
    loop_coast(S);
    return n + close_sample(a, S->dac_prev + S->gs->dac_zero, &out[n]);
}
