/*
 * sdo.c - the gain-set download of sdo.h.
 */
#include "sdo.h"

#include "fixed.h"

#define CMD_INITIATE 0x21u
#define CMD_INITIATE_OK 0x60u
#define CMD_SEGMENT_OK 0x20u
#define CMD_ABORT 0x80u
#define CMD_ACK 0xE0u

#define ABORT_TOGGLE 0x05030000ul
#define ABORT_COMMAND 0x05040001ul
#define ABORT_NO_OBJECT 0x06020000ul
#define ABORT_LENGTH 0x06070010ul
#define ABORT_TOO_HIGH 0x06070012ul
#define ABORT_TOO_LOW 0x06070013ul
#define ABORT_STATE 0x08000022ul

#define CRC32_RESIDUE 0xDEBB20E3u              /* the register after a message and its own CRC-32 */
#define LIM64 0x7FFFFFFFFFFFFFFFull
#define W32 0x80000000ull                   /* 2^31 bounds every int32 in magnitude */

size_t sdo_sizeof(void)
{
    return sizeof(sdo_t);
}

void sdo_init(sdo_t *s)
{
    s->busy = 0;
    s->setpoint = 0;
}

/* -- CRC-32 (reflected 0x04C11DB7, as zlib.crc32), a bit at a time ---------------------------- */

static uint32_t crc_step(uint32_t c, uint8_t b)
{
    unsigned k;

    c ^= b;
    for (k = 0; k < 8u; k++) {
        c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return c;
}

uint32_t sdo_crc32(uint32_t crc, const uint8_t *p, uint32_t n)
{
    crc = ~crc;
    while (n--) {
        crc = crc_step(crc, *p++);
    }
    return ~crc;
}

/* -- the int64 bounds of contract/bounds.py ------------------------------------------------------
 *
 * For a set whose ranges sdo_check has passed (shifts 0..30, sX and sU 0..24, converters 2..16
 * bits, sK + sX >= sU), these terms of bounds.loop_terms can leave int64 (W = 2^31; U, Y < 2^16):
 *
 *   predict, row i:  a = sum_j |A_ij| W,  b = B_i u aligned (|B_i| U << (sA+sX-sB), or >> with
 *                    its +1),  a + b,  a + b + 2^(sA-1)
 *   the innovation:  c = sum |C_j| W,  then c + 2^(sC-1) (sC > 0) or W + c (sC = 0)
 *   -K[i], i >= 1:   |K_i| <= 2^31 - 1 (int32 negation)
 *   du of (2.12):    d = sum |K_i| W,  then d + 2^(s-1) (s = sK+sX-sU > 0) or U 2^sU + d (s = 0)
 *
 * and no other can once these fit: Y 2^sX < 2^40; |B_i| U < 2^47 with its rounding term; for sC > 0,
 * W + (c >> sC) + 1 <= W + 2^62 + 1; for s > 0, U 2^sU + (d >> s) + 1 < 2^40 + 2^62 + 1;
 * |F_i| W <= 2^62, its rounding term and x0 + F innov <= W + 2^62 + 1; the differences 2 W; the
 * hold and switch terms < 2^56. A term leaves int64 iff its bound has bit 63 set: the bounds are
 * ORed into m (a shift saturates at 2^64 - 1; a sum of bounds below 2^63 cannot wrap, and one of a
 * bound at or above 2^63 already put bit 63 in m).
 */

__attribute__((noinline)) static uint64_t shl(uint64_t v, unsigned s)       /* v * 2^s, saturating at 2^64 - 1 */
{
    return v > (~0ull >> s) ? ~0ull : v << s;
}

static uint64_t sum_mag(const int32_t *v, unsigned n)   /* sum |v_i| * 2^31 */
{
    uint64_t s = 0;

    while (n--) {
        s += *v < 0 ? (uint64_t)0 - (uint64_t)(int64_t)*v : (uint64_t)*v;
        v++;
    }
    return shl(s, 31);
}

__attribute__((noinline)) static uint64_t half(int s)                       /* 2^(s-1), the rounding term of a right shift by s > 0 */
{
    return s > 0 ? 1ull << (s - 1) : 0u;
}

static int bounds_fit(const gainset_t *g)
{
    uint64_t m = 0, a, b, U;
    unsigned i, n = g->n;
    int32_t top = (int32_t)(1u << g->dac_bits) - 1 - g->dac_zero;
    int s;

    U = (uint64_t)(g->dac_zero > top ? g->dac_zero : top);
    for (i = 0; i < n; i++) {                                      /* predict (3.4): A xhat + B u */
        a = sum_mag(&g->A[i * n], n);
        b = (uint64_t)fx_mul(g->B[i], (int32_t)U);                  /* B_i U, exact; then its magnitude */
        b = g->B[i] < 0 ? (uint64_t)0 - b : b;
        s = g->sB - g->sA - g->sX;
        b = s > 0 ? (b >> s) + 1u : shl(b, (unsigned)-s);
        m |= a | b | (a + b) | (a + b + half(g->sA));
    }
    a = sum_mag(g->C, n);                                          /* the innovation */
    m |= a | (a + (g->sC ? half(g->sC) : W32));
    for (i = 1; i <= n; i++) {                                     /* -K[i] */
        m |= g->K[i] == INT32_MIN ? ~0ull : 0u;
    }
    a = sum_mag(g->K, n + 1u);                                     /* du (2.12), u_q + du (2.13) */
    s = g->sK + g->sX - g->sU;
    m |= a | (a + (s ? half(s) : (U << g->sU)));
    return !(m >> 63);
}

/* -- contract.gainset.parse's checks on the integers, in its order ----------------------------- */

static int outside(int32_t v, int32_t lo, int32_t hi)     /* v not in lo..hi (hi >= lo): one compare */
{
    return (uint32_t)v - (uint32_t)lo > (uint32_t)hi - (uint32_t)lo;
}

int sdo_check(const gainset_t *g, uint8_t node)
{
    static const uint8_t shift_max[7] = {30, 30, 30, 30, 30, 24, 24};    /* sA sB sC sF sK, sX sU */
    const uint8_t *shift = &g->sA;          /* sA .. dac_bits are consecutive (gsimage.h checks it) */
    int32_t adc_max, dac_max;
    unsigned i;

    if (outside(g->node, 1, 127)) {
        return SDO_R_OVERFLOW;
    }
    if (g->node != node) {
        return SDO_R_NODE;
    }
    if (g->version < 1u || g->version > LIM64) {
        return SDO_R_OVERFLOW;
    }
    if (outside(g->n, 1, N_MAX)) {
        return SDO_R_DIMENSIONS;
    }
    for (i = 0; i < 7u; i++) {
        if (shift[i] > shift_max[i]) {
            return SDO_R_OVERFLOW;
        }
    }
    if (outside(g->adc_bits, 2, 16) || outside(g->dac_bits, 2, 16)) {
        return SDO_R_OVERFLOW;
    }
    adc_max = (int32_t)(1u << g->adc_bits) - 1;
    dac_max = (int32_t)(1u << g->dac_bits) - 1;
    if (outside(g->adc_zero, 0, adc_max) || outside(g->dac_zero, 0, dac_max) || outside(g->u_min, 0, dac_max)
        || outside(g->u_max, g->u_min, dac_max) || outside(g->u_safe, g->u_min, g->u_max)
        || g->adc_bits + g->sX >= 30 || g->dac_bits + g->sU >= 30            /* 2^(bits+s) > 2^30 - 1 */
        || g->sK + g->sX < g->sU || !bounds_fit(g)) {
        return SDO_R_OVERFLOW;
    }
    return SDO_R_NONE;
}

/* -- the transfer ------------------------------------------------------------------------------ */

static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

/* A response of node: command, then bytes 1..3 (index and subindex, or reason and sample), then a u32
 * (out of line: -Os inlined its four calls, 90 B more). */
__attribute__((noinline)) static int reply(can_frame_t *out, uint8_t node, uint8_t cmd, uint32_t b123, uint32_t tail)
{
    out->id = SDO_RESPONSE_BASE + node;
    out->len = 8;
    out->data[0] = cmd;
    out->data[1] = (uint8_t)b123;
    out->data[2] = (uint8_t)(b123 >> 8);
    out->data[3] = (uint8_t)(b123 >> 16);
    put32(&out->data[4], tail);
    return 1;
}

static int abort_transfer(sdo_t *s, const app_t *a, can_frame_t *out, uint32_t code)
{
    s->busy = 0;
    return reply(out, a->node, CMD_ABORT, (s->setpoint ? SDO_SETPOINT_INDEX : SDO_INDEX)
                 | (uint32_t)SDO_SUBINDEX << 16, code);
}

static uint32_t count(uint8_t kind, uint32_t n)
{
    return kind == GSIMAGE_ONE ? 1u : kind == GSIMAGE_N ? n : kind == GSIMAGE_NN ? n * n : n + 1u;
}

/* Image byte s->pos (into the CRC, the image's own CRC-32 included): the receiver's head, the set-point, or its place in the staging
 * gainset_t (little-endian, as the image, on either target; arrays only for an n this build holds). */
__attribute__((noinline)) static void put(sdo_t *s, gainset_t *g, uint8_t b)
{
    static const gsimage_run_t runs[GSIMAGE_RUNS] = GSIMAGE_RUN_TABLE;
    uint32_t at = GSIMAGE_RECEIVER_HEAD, len, pos = s->pos++, n;
    unsigned i;

    s->crc = crc_step(s->crc, b);                    /* the trailer too: then the CRC-32 residue */
    if (pos >= s->size - GSIMAGE_TRAILER) {
        return;
    }
    if (pos < GSIMAGE_RECEIVER_HEAD) {
        s->head[pos] = b;
        return;
    }
    if (s->setpoint) {
        ((uint8_t *)&s->y0_q16)[pos - GSIMAGE_SETPOINT_AT_Y0] = b;
        return;
    }
    n = g->n;
    for (i = 0; i < GSIMAGE_RUNS; i++) {
        len = runs[i].width * count(runs[i].count, n);
        if (pos < at + len) {
            if (runs[i].count == GSIMAGE_ONE || n <= N_MAX) {
                ((uint8_t *)g)[runs[i].offset + pos - at] = b;
            }
            return;
        }
        at += len;
    }
}

/* apply_at mod 65536 as the sample nearest the unit's next (one past is due at once, as in local_unit). */
__attribute__((noinline)) static uint32_t apply_at(const sdo_t *s, const app_t *a)
{
    uint32_t next = a->started ? a->last_sample + 1u : 0u;
    uint16_t d = (uint16_t)((s->head[GSIMAGE_AT_APPLY_AT] | s->head[GSIMAGE_AT_APPLY_AT + 1] << 8) - next);

    return d < 0x8000u ? next + d : next - (0x10000u - d);
}

/* The whole image is in: check it and stage it; a refusal of the image is acked at once (boundary 0).
 * app_stage's own refusal (a full box) comes as an ack of app_take_ack, as local_unit's does. A
 * set-point before any gain set runs is the one app_init would have been given: taken and acked at
 * once (sample -1: none yet), so it takes no place in the stage box while the start set goes down. */
__attribute__((noinline)) static int finish(sdo_t *s, app_t *a, can_frame_t *out)
{
    gainset_t *g = app_staging(a);
    uint32_t value = (uint32_t)s->y0_q16;
    int has = s->head[GSIMAGE_AT_FLAGS] & GSIMAGE_FLAG_APPLY_AT, r = SDO_R_NONE;

    if (s->crc != CRC32_RESIDUE) {
        r = SDO_R_CHECKSUM;
    } else if (s->head[GSIMAGE_AT_FORMAT] != GSIMAGE_FORMAT || (s->head[GSIMAGE_AT_FLAGS] & ~GSIMAGE_FLAG_APPLY_AT)
               || (!s->setpoint && s->size != GSIMAGE_SIZE(g->n))) {
        r = SDO_R_MALFORMED;
    } else if (s->setpoint && !a->loop.gs) {       /* pre-operational: the start set-point, as app_init's */
        a->y0_q16 = s->y0_q16;
        return reply(out, a->node, CMD_ACK | 3u, 0xFFFFu << 8, value);     /* no sample yet: -1 */
    } else if (s->setpoint) {
        (void)app_stage_setpoint(a, s->y0_q16, apply_at(s, a), has);
        return 0;
    } else if ((r = sdo_check(g, a->node)) == SDO_R_NONE) {
        (void)app_stage(a, g, apply_at(s, a), has);
        return 0;
    }
    if (!s->setpoint) {
        value = (uint32_t)g->version;
    }
    return reply(out, a->node, (uint8_t)(CMD_ACK | s->setpoint << 1), (uint32_t)r, value);
}

static int segment(sdo_t *s, app_t *a, const uint8_t *d, can_frame_t out[SDO_OUT_MAX])
{
    uint32_t k = 7u - (d[0] >> 1 & 7u), i;
    gainset_t *g = app_staging(a);

    if ((d[0] >> 4 & 1u) != s->toggle) {
        return abort_transfer(s, a, out, ABORT_TOGGLE);
    }
    if (s->pos + k > s->size || ((d[0] & 1u) && s->pos + k != s->size)) {
        return abort_transfer(s, a, out, ABORT_LENGTH);
    }
    for (i = 0; i < k; i++) {
        put(s, g, d[1 + i]);
    }
    reply(out, a->node, (uint8_t)(CMD_SEGMENT_OK | s->toggle << 4), 0, 0);
    s->toggle ^= 1u;
    if (!(d[0] & 1u)) {
        return 1;
    }
    s->busy = 0;
    return 1 + finish(s, a, &out[1]);
}

static int initiate(sdo_t *s, app_t *a, const uint8_t *d, can_frame_t *out)
{
    uint32_t size = d[4] | (uint32_t)d[5] << 8 | (uint32_t)d[6] << 16 | (uint32_t)d[7] << 24;
    uint32_t index = d[1] | (uint32_t)d[2] << 8;
    uint32_t lo = GSIMAGE_SIZE_MIN, hi = GSIMAGE_SIZE_MAX;

    s->setpoint = index == SDO_SETPOINT_INDEX;
    if ((index != SDO_INDEX && !s->setpoint) || d[3] != SDO_SUBINDEX) {
        s->setpoint = 0;
        return abort_transfer(s, a, out, ABORT_NO_OBJECT);
    }
    if (s->setpoint) {
        lo = hi = GSIMAGE_SETPOINT_SIZE;
    }
    if (size < lo || size > hi) {
        return abort_transfer(s, a, out, size < lo ? ABORT_TOO_LOW : ABORT_TOO_HIGH);
    }
    if (!s->setpoint && !app_staging(a)) {
        return abort_transfer(s, a, out, ABORT_STATE);
    }
    s->busy = 1;
    s->toggle = 0;
    s->pos = 0;
    s->size = (uint16_t)size;
    s->crc = ~0u;
    return reply(out, a->node, CMD_INITIATE_OK, index | (uint32_t)SDO_SUBINDEX << 16, 0);
}

int sdo_on_frame(sdo_t *s, app_t *a, const can_frame_t *in, can_frame_t out[SDO_OUT_MAX])
{
    const uint8_t *d = in->data;

    if (in->id != SDO_REQUEST_BASE + a->node) {
        return 0;
    }
    if (in->len != 8u) {
        return abort_transfer(s, a, out, ABORT_COMMAND);
    }
    if (d[0] == CMD_ABORT) {
        s->busy = 0;
        return 0;
    }
    if (d[0] == CMD_INITIATE) {
        return initiate(s, a, d, out);
    }
    if ((d[0] & 0xE0u) == 0 && s->busy) {
        return segment(s, a, d, out);
    }
    return abort_transfer(s, a, out, ABORT_COMMAND);
}

int sdo_poll_ack(app_t *a, can_frame_t *out)
{
    app_ack_t k;

    if (!app_take_ack(a, &k)) {
        return 0;
    }
    return reply(out, a->node, (uint8_t)(CMD_ACK | (k.kind == APP_STAGE_SETPOINT) << 1 | 1u),
                 k.reason | (k.sample & 0xFFFFu) << 8, (uint32_t)k.value);
}
