/*
 * unit_stage.c - the sample boundary of app.h: staged items, acks, and the frames a
 * closing sample sends (twin of local_unit/unit.py: Unit.stage, _boundary, _step,
 * _faulty, _dac, _emcy; local_unit/rings.py: StageBox, AckQueue; staged.py: refusal).
 */
#include "app.h"

#include "unit.h"

#define SERIAL_HALF 0x80000000u         /* apply_at <= l: l - apply_at, mod 2^32, below half the range */

__attribute__((noinline)) void unit_load_setpoint(app_t *a)      /* three callers: one copy */
{
    loop_load_setpoint(&a->loop, a->y0_q16);
}

#define ACK(kind, reason) ((unsigned)(reason) << 8 | (kind))     /* app_ack_t's kind, reason: one halfword */

/* ack_in and ack_out count modulo 256, a multiple of APP_ACK_MAX: ack_in - ack_out (mod 256) is the number
 * of acks in the ring and a count mod APP_ACK_MAX its slot, across the wrap too */
typedef char unit_ack_max[APP_ACK_MAX >= 1 && APP_ACK_MAX <= 128 && !(APP_ACK_MAX & (APP_ACK_MAX - 1)) ? 1 : -1];

/* AckQueue.push of ACK(kind, reason) at last_sample: a full ring drops the new ack and counts it. The
 * sample is a boundary's l (boundary sets last_sample first), else the last one closed (a full box, or a
 * set run at once: no sample open). */
static void push_ack(app_t *a, unsigned how, int64_t value)
{
    app_ack_t *k;

    if ((uint8_t)(a->ack_in - a->ack_out) == APP_ACK_MAX) {
        uint32_t dropped = (uint32_t)a->ack_dropped + 1u;     /* a count 0..INT32_MAX, plus one */

        if (!(dropped >> 31)) {
            a->ack_dropped = (int32_t)dropped;  /* saturates at INT32_MAX */
        }
        return;
    }
    k = &a->ack[a->ack_in % APP_ACK_MAX];
    k->value = value;
    k->sample = a->last_sample;
    k->kind = (uint8_t)how;
    k->reason = (uint8_t)(how >> 8);
    a->ack_in++;
}

const app_ack_t *app_next_ack(app_t *a)
{
    if (a->ack_in == a->ack_out) {
        return 0;
    }
    return &a->ack[a->ack_out++ % APP_ACK_MAX];
}

int app_take_ack(app_t *a, app_ack_t *ack)
{
    const app_ack_t *k = app_next_ack(a);

    if (!k) {
        return 0;
    }
    *ack = *k;
    return 1;
}

/* Unit._apply_gainset with staged.refusal: switch bumplessly, or refuse (counted); the reason. The order
 * is not checked again: every set staged is of order 1..N_MAX (app_stage's precondition: sdo_check's verdict,
 * or contract.gainset.parse's and fwharness's N_MAX on the host). */
static int apply_gainset(app_t *a, const gainset_t *gs)
{
    const gainset_t *run = a->loop.gs;
    uint8_t reason = APP_R_NONE;

    if (gs->node != a->node) {
        reason = APP_R_NODE;
    } else if (run) {                   /* pre-operational: nothing to compare the first set with */
        if (gs->version <= run->version) {
            reason = APP_R_REPLAY;
        } else if (gs->adc_bits != run->adc_bits || gs->adc_zero != run->adc_zero
                   || gs->dac_bits != run->dac_bits || gs->dac_zero != run->dac_zero) {
            reason = APP_R_IO;
        }
    }
    if (reason != APP_R_NONE) {
        app_count(a, APP_F_REJECTED_GAINSET);
    } else {
        loop_apply(&a->loop, gs);       /* loop_init at rest, or loop_switch (the same converters) */
        unit_load_setpoint(a);
    }
    /* the value: applied, or refused as a replay, the version; the node; no value for the converters */
    push_ack(a, ACK(APP_STAGE_GAINSET, reason),
             reason == APP_R_IO ? 0 : reason == APP_R_NODE ? gs->node : (int64_t)gs->version);
    return reason;
}

/* StageBox.put, the half of app_stage and app_stage_setpoint that is not the value: the new item of kind, its v
 * for the caller to write; NULL when the box is full: refused at once (an ack, and a gain set is counted).
 * always_inline: each of the two callers gets its own copy (an out-of-line one measured +8 B) */
static inline __attribute__((always_inline)) app_item_t *app_put(app_t *a, unsigned kind, uint32_t apply_at,
                                                                  int has_apply_at)
{
    app_item_t *item = &a->stage[a->n_stage];

    if (a->n_stage == APP_STAGE_MAX) {
        if (kind == APP_STAGE_GAINSET) {
            app_count(a, APP_F_REJECTED_GAINSET);
        }
        push_ack(a, ACK(kind, APP_R_REJECTED), 0);
        return 0;
    }
    a->n_stage++;
    item->apply_at = apply_at;
    item->kind = (uint8_t)kind;
    item->has_apply_at = has_apply_at != 0;
    return item;
}

int app_stage(app_t *a, const gainset_t *gs, uint32_t apply_at, int has_apply_at)
{
    app_item_t *item;

    if (!a->loop.gs) {                  /* pre-operational: no sample boundary to wait for */
        return apply_gainset(a, gs);    /* no sample yet, none open: acked at last_sample */
    }
    item = app_put(a, APP_STAGE_GAINSET, apply_at, has_apply_at);
    if (!item) {
        return APP_R_REJECTED;
    }
    item->v.gs = gs;
    return APP_R_NONE;
}

int app_stage_setpoint(app_t *a, int64_t y0_q16, uint32_t apply_at, int has_apply_at)
{
    app_item_t *item = app_put(a, APP_STAGE_SETPOINT, apply_at, has_apply_at);

    if (!item) {
        return APP_R_REJECTED;
    }
    item->v.y0_q16 = y0_q16;
    return APP_R_NONE;
}

gainset_t *app_staging(app_t *a)
{
    gainset_t *g;
    const gainset_t *p;
    unsigned i;

    for (g = a->buf; g < a->buf + 2; g++) {
        for (p = a->loop.gs, i = 0; p != g; i++) {     /* the running set, then each staged one */
            if (i == a->n_stage) {
                return g;               /* neither */
            }
            p = a->stage[i].kind == APP_STAGE_GAINSET ? a->stage[i].v.gs : 0;
        }
    }
    return 0;
}

#define EMCY(code) FRAME_EMCY_LO(code, (code) ? 0x11u : 0u, 0u)    /* and its error register (Unit._emcy) */
/* A DAC's mode bits, MODE_BITS(a->mode): 0x40 >> m is 0x40, 0x20, 0x10 for normal, hold, safe; of them & 0x30
 * keeps nothing, HELD, SAFE (unit_mode_bits checks it) */
#define MODE_BITS(m) (0x40u >> (m) & 0x30u)
typedef char unit_mode_bits[!MODE_BITS(APP_MODE_NORMAL) && MODE_BITS(APP_MODE_HOLD) == FRAME_DAC_HELD
                            && MODE_BITS(APP_MODE_SAFE) == FRAME_DAC_SAFE ? 1 : -1];

/* Unit._emcy: the EMCY of v (EMCY(code): the code and its error register, bits 0..23) for the open sample in
 * mode a->mode with the fault total (sent saturated); the next slot of out. */
static __attribute__((noinline)) can_frame_t *emit_emcy(app_t *a, uint32_t v, can_frame_t *out)
{
    uint32_t sum = 0;
    int i;

    for (i = 0; i < APP_FAULTS; i++) {
        sum += (uint32_t)a->faults[i];
        sum = sum >> 16 ? 0xFFFFu : sum;   /* > 0xFFFF; counters below 2^31: the sum never wraps */
    }
    /* v is FRAME_EMCY_LO(code, register, 0); the sample's low 16 bits shifted up by 8 as (l << 16) >> 8 (no mask) */
    can_put8(out, FRAME_EMCY_BASE + a->node, v | FRAME_EMCY_LO(0u, 0u, sum),
             FRAME_EMCY_HI(sum, 0u, a->mode) | (a->open_sample << 16 >> 8));
    return out + 1;
}

/* Unit._dac: the DAC frame of the loop's output (the count loop_step returns, loop_hold's too: dac_prev +
 * dac_zero) for the open sample in mode a->mode; the next slot of out. */
static can_frame_t *emit_dac(app_t *a, can_frame_t *out)
{
    const loop_q31_t *S = &a->loop;
    /* saturated: u_q == u_min_q or u_max_q. u_q is always set_output's clamp to the limits in force (loop.c: every
     * load_limits is followed by one), so it lies in [u_min_q, u_max_q], or is one of the two if min > max; then
     * u_q - min - 1 (mod 2^32) is below max - min - 1 exactly when u_q is neither (u_q == min: 2^32 - 1) */
    uint32_t lo = (uint32_t)S->u_min_q + 1u;
    uint32_t status = MODE_BITS(a->mode)
                      | ((uint32_t)S->u_q - lo >= (uint32_t)S->u_max_q - lo ? FRAME_DAC_SATURATED : 0u);
    uint32_t counter = a->dac_counter;

    a->dac_counter = (uint8_t)((counter + 1u) & 0x0Fu);
    frames_put_pdo(out, FRAME_DAC_BASE + a->node,
                   FRAME_PDO_LO(status | counter, (uint16_t)(S->dac_prev + S->gs->dac_zero)),
                   FRAME_PDO_HI((uint16_t)a->open_sample, (uint16_t)S->gs->version));
    return out + 1;
}

typedef char unit_item_words[sizeof(app_item_t) == 4u * sizeof(can_word_t) ? 1 : -1];    /* boundary's copy */

/* Unit._boundary: apply what is due at l, the open sample, the oldest first (StageBox.take_due), and
 * keep the others in their order; an EMCY 0xFF20 if a gain set was refused since the last one. The
 * next slot of out. */
static can_frame_t *boundary(app_t *a, can_frame_t *out)
{
    app_item_t *item, *kept = a->stage;

    a->last_sample = a->open_sample;    /* l closes: the acks of its boundary are at l (push_ack) */
    for (item = a->stage; item < a->stage + a->n_stage; item++) {
        if (item->has_apply_at && a->open_sample - item->apply_at >= SERIAL_HALF) {     /* not due at l */
            /* its four words (unit_item_words; a struct copy would link memcpy for it alone), onto itself
             * while none was taken */
            const can_word_t *from = (const can_word_t *)(const void *)item;
            can_word_t *to = (can_word_t *)(void *)kept;

            to[0] = from[0];
            to[1] = from[1];
            to[2] = from[2];
            to[3] = from[3];
            kept++;
        } else if (item->kind == APP_STAGE_GAINSET) {
            apply_gainset(a, item->v.gs);
        } else {
            a->y0_q16 = item->v.y0_q16;
            push_ack(a, ACK(APP_STAGE_SETPOINT, APP_R_NONE), item->v.y0_q16);
            unit_load_setpoint(a);
        }
    }
    a->n_stage = (uint8_t)(kept - a->stage);
    if (a->faults[APP_F_REJECTED_GAINSET] == a->rejected_seen) {
        return out;
    }
    a->rejected_seen = a->faults[APP_F_REJECTED_GAINSET];
    return emit_emcy(a, EMCY(APP_EMCY_GAINSET_REJECTED), out);
}

/*
 * Unit._step and _faulty, then _dac and _close: the sample's one DAC frame, and the sample closed.
 * The mode is set before an EMCY, which tells the mode it leaves the unit in. consecutive reaches
 * fault_limit only where the mode goes safe and leaves it only on a good sample (mode normal), so
 * the mode is safe exactly when consecutive == fault_limit (app_init: 0 < fault_limit, normal).
 */
int unit_close(app_t *a, int32_t adc, can_frame_t *out)
{
    loop_q31_t *S = &a->loop;
    can_frame_t *o;

    if (!a->is_open) {
        return 0;                       /* none open (a sample opens only with a running set) */
    }
    o = boundary(a, out);
    if (adc < 0) {
        unsigned c = a->consecutive + 1u;           /* stored only up to fault_limit (255) */

        app_count(a, ~adc);
        loop_coast(S);      /* x(l) from u(l-1), the output the plant had, before any safe output */
        if (c <= a->fault_limit) {                  /* else safe already */
            a->consecutive = (uint8_t)c;
            a->mode = APP_MODE_HOLD;
            if (c == a->fault_limit) {
                loop_hold(S, S->gs->u_safe);
                a->mode = APP_MODE_SAFE;
                o = emit_emcy(a, EMCY(APP_EMCY_SAFE_OUTPUT), o);
            }
        }
    } else {
        unsigned was = a->mode;

        a->mode = APP_MODE_NORMAL;
        a->consecutive = 0;
        if (was == APP_MODE_SAFE) {
            o = emit_emcy(a, EMCY(APP_EMCY_NO_ERROR), o);
        }
        (void)loop_step(S, adc);
    }
    o = emit_dac(a, o);
    a->started = 1;                     /* last_sample is l since boundary (nothing between reads it) */
    a->is_open = 0;
    return (int)(o - out);
}
