/*
 * app.c - the sample state machine of app.h, frame for frame the twin of local_unit/unit.py.
 *
 * The staged items, their boundary and the acks are in unit_stage.c; the E2E counter
 * window that follows an outage is rx_take. Sample numbers are uint32: a 16-bit number
 * s16 extends forward from a reference as contract.frames.extend_sample does, and
 * "ahead" (sample_ahead) is a difference below SAMPLE_WINDOW, which wraps correctly.
 */
#include "app.h"

#include "fixed.h"
#include "unit.h"

#define NMT_BOOTUP 0x00u
#define NMT_OPERATIONAL 0x05u
#define NMT_PREOPERATIONAL 0x7Fu
#define SAMPLE_WINDOW 0x8000u           /* contract.frames.SAMPLE_WINDOW */
typedef char app_sample_window[SAMPLE_WINDOW == 1u << 15 ? 1 : -1];    /* past()'s shift */
#define ADC_APPLIED 0x40u               /* ADC status bit 6: bytes 6-7 carry the applied DAC count */
/* frames.h: each FRAME_ERR_* is minus the fault it is counted as */
typedef char app_frame_errors[FRAME_ERR_ID == -APP_F_UNKNOWN_ID && FRAME_ERR_LENGTH == -APP_F_LENGTH
                              && FRAME_ERR_CRC == -APP_F_CRC && FRAME_ERR_FIELD == -APP_F_FIELD ? 1 : -1];

int app_start(app_t *a, uint8_t node, const gainset_t *gs, int64_t y0_q16, uint8_t fault_limit)
{
    a->last_sample = 0xFFFFFFFFu;       /* -1: no sample closed yet */
    a->open_sample = 0xFFFFFFFFu;       /* none opened yet (read only while one is open; main_unit.c's deadline) */
    a->node = node;
    a->fault_limit = fault_limit;
    a->y0_q16 = y0_q16;
    a->adc_last = E2E_NONE;             /* the E2E receiver of the ADC frames: no counter yet, none lost */
    if (node < FRAME_NODE_MIN || node > FRAME_NODE_MAX || fault_limit < 1
        || (gs && loop_init(&a->loop, gs, 1) != LOOP_OK)) {
        return APP_ERR_ARG;             /* loop.gs still NULL: a->loop is zero, and loop_init refuses untouched */
    }
    if (gs) {
        unit_load_setpoint(a);
    }
    return APP_OK;
}

int app_init(app_t *a, uint8_t node, const gainset_t *gs, int64_t y0_q16, uint8_t fault_limit)
{
    uint8_t *p = (uint8_t *)a;
    unsigned i;

    for (i = 0; i < sizeof(app_t) - sizeof(a->buf); i++) {      /* all but the buffers (gs may be one) */
        p[i] = 0;
    }
    return app_start(a, node, gs, y0_q16, fault_limit);
}

void app_count(app_t *a, int fault)
{
    if (fault >= 0 && fault < APP_FAULTS) {
        uint32_t v = (uint32_t)a->faults[fault] + 1u;  /* a counter is 0..INT32_MAX */

        if (!(v >> 31)) {               /* v <= INT32_MAX: not saturated yet */
            a->faults[fault] = (int32_t)v;
        }
    }
}

/*
 * contract.frames.extend_sample / sample_ahead from the open sample, else the last one closed:
 * *l = the first number after it whose low 16 bits are s16; 1 if that is a past sample (not ahead
 * by less than SAMPLE_WINDOW; with no sample yet, every number is ahead). The open sample's own
 * number is past (its extension is 2^16 ahead).
 */
static int past(const app_t *a, uint16_t s16, uint32_t *l)
{
    uint32_t ref = a->is_open ? a->open_sample : a->last_sample;
    uint32_t ahead = ((s16 - ref - 1u) & 0xFFFFu) + 1u;       /* *l - ref: 1..2^16 */

    *l = ref + ahead;
    return (a->is_open || a->started) && ahead >> 15;         /* >= SAMPLE_WINDOW, 2^15 */
}

/*
 * contract.e2e.E2EReceiver classify, then accept (or resync) at once, for span due frames (the CRC
 * is checked): 0 when accepted, counting the frames lost; else the fault (REPEATED or WRONG_SEQUENCE).
 * The receiver is a->adc_last (its last counter) and a->faults[APP_F_LOST] (its lost count: Unit
 * copies min(lost, INT32_MAX) there, and only this writes it; no edge counts APP_F_LOST).
 * The window max(max_delta, span) is under 16 exactly when span is (max_delta is APP_MAX_DELTA, 3),
 * and then an accepted delta is 1..15: _lost's "delta == span" gives delta - 1 = span - 1 as well.
 */
static inline __attribute__((always_inline)) int rx_take(app_t *a, uint8_t ctr, uint32_t span)
{
    uint32_t delta = (uint32_t)(ctr - a->adc_last) & 0x0Fu;
    uint32_t lost = span - 1u, have;

    if (a->adc_last != E2E_NONE) {
        if (span < 16u) {
            if (!delta) {
                return APP_F_REPEATED;
            }
            if (delta > span && delta > APP_MAX_DELTA) {        /* beyond max(max_delta, span) */
                a->adc_last = ctr;      /* resync: the next in-sequence frame is OK */
                return APP_F_WRONG_SEQUENCE;
            }
            lost = delta - 1u;
        }
        have = (uint32_t)a->faults[APP_F_LOST];        /* 0..INT32_MAX */
        a->faults[APP_F_LOST] = (int32_t)(lost > (uint32_t)FX_INT32_MAX - have ? (uint32_t)FX_INT32_MAX : have + lost);
    }
    a->adc_last = ctr;
    return 0;
}

/* Unit._producer_restarted: count a past SYNC; 1 once APP_RESYNC_SYNCS came in sequence. With no run
 * (resync_run 0) a run of one starts either way, so "in sequence" needs no test of the run. */
static int producer_restarted(app_t *a, uint16_t s16)
{
    int in_sequence = s16 == (uint16_t)(a->resync_s16 + 1u);

    a->resync_run = in_sequence ? (uint8_t)(a->resync_run + 1u) : 1u;
    a->resync_s16 = s16;
    return a->resync_run >= APP_RESYNC_SYNCS;
}

/* Unit.on_sync: close a sample still open (its ADC never came) and open this one, forward only;
 * frames written, or -fault for a frame dropped (counted by the caller). */
static int on_sync(app_t *a, uint16_t s16, uint32_t l, int is_past, can_frame_t *out)
{
    int n;

    if (a->is_open && s16 == (uint16_t)a->open_sample) {
        return 0;
    }
    if (is_past) {
        if (!producer_restarted(a, s16)) {
            return -APP_F_LATE;
        }
        a->adc_last = E2E_NONE;         /* a restarted I/O node's counter starts over too */
    }
    a->resync_run = 0;
    n = unit_close(a, ~APP_F_TIMEOUT, out);     /* a sample still open: its ADC frame never came */
    a->open_sample = l;
    a->is_open = 1;
    return n;
}

/* Unit._take_over: no sample history yet, start from the DAC count the I/O node applies. None (status
 * bit 6 clear) or the zero count: from rest. */
static void take_over(app_t *a, const frame_t *f, int good)
{
    loop_q31_t *S = &a->loop;

    if ((f->status & ADC_APPLIED) && f->version != S->gs->dac_zero) {
        loop_hold(S, f->version);
        if (!good) {
            return;                 /* the output only, until a valid measurement */
        }
        loop_resume(S, f->value);   /* loop.resume: the observer run on (adc, dac) */
    }
    a->taken = 1;
}

/*
 * Unit._on_adc: an ADC frame of this node with a good CRC: sample number, E2E counter, then step or
 * hold; frames written, or -fault. adc_sample is valid exactly when adc_last is not E2E_NONE (it starts
 * so, a restarted producer resets it, an accepted frame sets both, a resync needs a counter already):
 * with no ADC frame taken, the counter (0..15) never equals adc_last and rx_take ignores the span.
 */
static int on_adc(app_t *a, const frame_t *f, uint32_t l, int is_past, can_frame_t *out)
{
    int32_t adc = f->value;             /* the count, or ~APP_F_SENSOR for no valid measurement */
    int fault;

    if (a->is_open) {                   /* only the open sample's frame closes it (the SYNC came) */
        is_past = f->sample != (uint16_t)a->open_sample;
        l = a->open_sample;
    }
    if (is_past) {
        /* a past sample's: late; a copy of the last frame taken (its sample and counter): repeated */
        return f->sample == (uint16_t)a->adc_sample && f->counter == a->adc_last ? -APP_F_REPEATED : -APP_F_LATE;
    }
    fault = rx_take(a, f->counter, l - a->adc_sample);
    if (fault) {
        return -fault;
    }
    a->adc_sample = a->open_sample = l;
    a->is_open = 1;                   /* open until unit_close: its boundary acks at the open sample */
    a->resync_run = 0;
    /* value > 2^adc_bits - 1 exactly when value >> adc_bits is not 0 */
    if ((f->status & (FRAME_ADC_OVERRANGE | FRAME_ADC_SENSOR_FAULT)) | f->value >> a->loop.gs->adc_bits) {
        adc = ~APP_F_SENSOR;
    }
    if (!a->taken) {
        take_over(a, f, adc >= 0);
    }
    return unit_close(a, adc, out);
}

int app_on_frame(app_t *a, const can_frame_t *in, can_frame_t out[APP_OUT_MAX])
{
    frame_t f;
    uint32_t l;
    uint8_t node;
    int kind = in->id == FRAME_SYNC_ID ? FRAME_SYNC : FRAME_ADC, rc, is_past;

    /* SYNC, or this node's ADC frame (kind_of's ADC of node a->node: a node 1..127, as app_start takes) */
    if (kind == FRAME_SYNC || in->id == FRAME_ADC_BASE + a->node) {
        rc = frames_decode_rx(in, kind, 1, &f);     /* the length, the CRC before the fields */
    } else if (frames_kind_of(in->id, &node) >= 0) {
        return 0;                       /* another node's or another kind of traffic: not ours */
    } else {
        rc = FRAME_ERR_ID;
    }
    if (rc >= 0) {
        if (!a->loop.gs) {
            return 0;                   /* pre-operational: no loop to run */
        }
        is_past = past(a, f.sample, &l);
        rc = kind == FRAME_SYNC ? on_sync(a, f.sample, l, is_past, out) : on_adc(a, &f, l, is_past, out);
        if (rc >= 0) {
            return rc;
        }
    }
    /* dropped: -rc is the fault, a FRAME_ERR_* (frames.h; FRAME_ERR_ID from kind_of) or on_sync/on_adc's */
    app_count(a, -rc);
    return 0;
}

int app_expire(app_t *a, can_frame_t out[APP_OUT_MAX])
{
    return unit_close(a, ~APP_F_TIMEOUT, out);
}

void app_heartbeat(const app_t *a, int boot, can_frame_t *out)
{
    frame_t f;

    f.kind = FRAME_HEARTBEAT;
    f.node = a->node;
    f.state = boot ? NMT_BOOTUP : a->loop.gs ? NMT_OPERATIONAL : NMT_PREOPERATIONAL;
    frames_put_heartbeat(&f, out);
}
