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
#define ABORT_STATE 0x08000022ul

#define CRC32_RESIDUE 0xDEBB20E3u              /* the register after a message and its own CRC-32 */

/* the object of a transfer is SDO_INDEX + s->setpoint; a set-point image's y0 follows the receiver's head */
typedef char sdo_setpoint_index[SDO_SETPOINT_INDEX == SDO_INDEX + 1u && !(SDO_INDEX & 1u) ? 1 : -1];
typedef char sdo_setpoint_y0[GSIMAGE_SETPOINT_AT_Y0 == GSIMAGE_RECEIVER_HEAD ? 1 : -1];
/* a set-point image is sdo_t's head, y0_q16 and crc byte for byte, as a gain-set image is the gainset_t's
 * (its own CRC-32 lands on crc, which the register's value overwrites after each segment) */
typedef char sdo_setpoint_at[offsetof(sdo_t, y0_q16) == offsetof(sdo_t, head) + GSIMAGE_SETPOINT_AT_Y0
                             && GSIMAGE_SETPOINT_SIZE - GSIMAGE_TRAILER == GSIMAGE_SETPOINT_AT_Y0 + 8u
                             && offsetof(sdo_t, crc) == offsetof(sdo_t, head) + GSIMAGE_SETPOINT_AT_Y0 + 8u ? 1 : -1];
typedef char sdo_flags[GSIMAGE_FLAG_APPLY_AT == 1u ? 1 : -1];
typedef char sdo_kinds[APP_STAGE_GAINSET == 1 && APP_STAGE_SETPOINT == 2 ? 1 : -1];     /* sdo_poll_ack */
typedef char sdo_n_max[N_MAX >= 1 && N_MAX <= 32 ? 1 : -1];       /* n's span in sdo_check's 5 bits */

size_t sdo_sizeof(void)
{
    return sizeof(sdo_t);
}

void sdo_init(sdo_t *s)
{
    s->size = 0;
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
 * bits, zeros inside their converters, bits + sX and bits + sU below 30) and sK + sX >= sU (the
 * check of contract.gainset_fields.check_headroom, made first below: du's shift shares it), these
 * terms of bounds.loop_terms can leave int64 (W = 2^31; U < 2^16):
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
 * hold and switch terms < 2^56.
 *
 * Each chain is S W + t with S = sum |v| and t >= 0, its last sum the largest: the chain fits iff
 * S W + t <= 2^63 - 1. With q = floor(t / W) and t = q W + r (0 <= r < W), 2^63 - 1 - t =
 * (2^32 - q - 1) W + (W - 1 - r), so the chain fits iff S + q <= 2^32 - 1: a 32-bit sum that must
 * not carry (over). q: 2^(sC-1) < W gives 0 and W gives 1; for du, 2^(s-1) gives 2^(s-32) when
 * s >= 32 (s <= 30 + 24: q < 2^23) else 0, and U 2^sU < 2^(dac_bits + sU) <= 2^29 gives 0; for
 * predict q is formed in 64 bits from t = b + 2^(sA-1), once t < 2^63 is checked (plain uint64
 * shifts and adds, no saturating primitive: every value is checked before it could wrap).
 */

/* S + q > 2^32 - 1, S = sum |v_i| over k values: the chain S W + t (q = floor(t / W), t < 2^63)
 * leaves int64 */
static int over(const int32_t *v, unsigned k, uint32_t q)
{
    uint32_t x;

    while (k--) {
        x = *v < 0 ? 0u - (uint32_t)*v : (uint32_t)*v;    /* |v| <= 2^31: exact in uint32 */
        v++;
        q += x;
        if (q < x) {                                      /* carried: the sum reached 2^32 */
            return 1;
        }
    }
    return 0;
}

static int bounds_fit(const gainset_t *g)
{
    unsigned i, n = g->n;
    int32_t top = (int32_t)(1u << g->dac_bits) - 1 - g->dac_zero;
    int32_t U = g->dac_zero > top ? g->dac_zero : top;            /* < 2^16 */
    int s = g->sB - g->sA - g->sX, d = g->sK + g->sX - g->sU;    /* -54..30, 0..54 (du's s above) */
    uint64_t h = (1u << g->sA) >> 1;                            /* 2^(sA-1), or 0 */
    const int32_t *row = gs_A(g), *B = g->q, *K = gs_F(g) + n;             /* B, C, F, K, A (gainset.h) */
    uint64_t t;

    if (d < 0) {                                                   /* sK + sX < sU: OVERFLOW too */
        return 0;
    }
    for (i = 0; i < n; i++, row += n) {                            /* predict (3.4): A xhat + B u */
        /* b, exact in uint64: (|B_i| U >> s) + 1 for s > 0 (bounds._rounded's result), else |B_i| U << -s
         * once the term itself is below 2^63 (63 + s >= 9); then t = b + 2^(sA-1) < 2^63 + 2^29 */
        t = (uint64_t)fx_mul(B[i] < 0 ? -U : U, B[i]);             /* |B_i| U < 2^47 (signs alike: >= 0) */
        if (s > 0) {
            t = (t >> s) + 1u;
        } else if (t >> (63 + s)) {
            return 0;
        } else {
            t <<= -s;
        }
        t += h;
        if (t >> 63 || over(row, n, (uint32_t)(t >> 31))) {       /* t < 2^63: q = floor(t / W) < 2^32 */
            return 0;
        }
    }
    if (over(B + n, n, g->sC == 0)) {                              /* C x0, the innovation: q of 2^(sC-1) or W */
        return 0;
    }
    for (i = n; i; i--) {                                          /* -K[i], i >= 1 */
        if (K[i] == INT32_MIN) {
            return 0;
        }
    }
    /* du (2.12), u_q + du (2.13): q of 2^(d-1) (d > 0), or of U 2^sU < 2^29 (d = 0) */
    return !over(K, n + 1u, (uint32_t)(d >> 5) << (d & 31));        /* d <= 54: 2^(d-32) or 0 */
}

/* -- contract.gainset.parse's checks on the integers, in its order ----------------------------- */

static int outside(int32_t v, int32_t lo, int32_t hi)     /* v not in lo..hi (hi >= lo): one compare */
{
    return (uint32_t)v - (uint32_t)lo > (uint32_t)hi - (uint32_t)lo;
}

__attribute__((noinline)) int sdo_check(const gainset_t *g, uint8_t node)
{
    /* n, sA sB sC sF sK, sX sU, adc_bits dac_bits: the lowest value (bits 5..6) and the span (bits 0..4;
     * N_MAX - 1 fits them, sdo_n_max) of each */
    static const uint8_t range[10] = {1 << 5 | (N_MAX - 1), 30, 30, 30, 30, 30, 24, 24, 2 << 5 | 14, 2 << 5 | 14};
    const uint8_t *b = &g->n;               /* n .. dac_bits are consecutive (gsimage.h checks it) */
    unsigned i;

    if (outside(g->node, 1, 127)) {
        return SDO_R_OVERFLOW;
    }
    if (g->node != node) {
        return SDO_R_NODE;
    }
    if (((uint32_t)(g->version >> 32) | (uint32_t)g->version) == 0 || g->version >> 63) {    /* 1..2^63 - 1 */
        return SDO_R_OVERFLOW;
    }
    for (i = 0; i < 10u; i++) {             /* n first: its reason is DIMENSIONS */
        if ((unsigned)(b[i] - (range[i] >> 5)) > (range[i] & 31u)) {
            return i ? SDO_R_OVERFLOW : SDO_R_DIMENSIONS;
        }
    }
    /* adc_zero in 0..2^adc_bits - 1, and dac_zero, u_min, u_max in 0..2^dac_bits - 1: no bit at bits or above
     * (the sign bit included); u_min <= u_safe <= u_max puts u_safe there too */
    if ((uint32_t)g->adc_zero >> g->adc_bits
        || ((uint32_t)g->dac_zero | (uint32_t)g->u_min | (uint32_t)g->u_max) >> g->dac_bits
        || g->u_safe < g->u_min || g->u_max < g->u_safe
        || g->adc_bits + g->sX >= 30 || g->dac_bits + g->sU >= 30            /* 2^(bits+s) > 2^30 - 1 */
        || !bounds_fit(g)) {
        return SDO_R_OVERFLOW;
    }
    return SDO_R_NONE;
}

/* -- the transfer ------------------------------------------------------------------------------ */

/* A response of a's node: lo little-endian in bytes 0..3 (command, then index and subindex, or reason
 * and sample), hi in bytes 4..7: one routine for every answer. */
__attribute__((noinline)) static int reply(can_frame_t *out, const app_t *a, uint32_t lo, uint32_t hi)
{
    can_put8(out, SDO_RESPONSE_BASE + a->node, lo, hi);
    return 1;
}

/* The whole image is in (to: its receiver, s->head or the staging set): check it and stage it; a refusal of
 * the image is acked at once (boundary 0). The stage box's own refusal (a full box) comes as an ack
 * of app_next_ack, as local_unit's does. A set-point before any gain set runs is the one app_init would
 * have been given: taken and acked at once (sample -1: none yet), so it takes no place in the stage
 * box while the start set goes down.
 * apply_at travels mod 65536 and is taken as the sample nearest the unit's next (one past is due at
 * once, as in local_unit). */
/* the staging set that to points at, for a gain-set transfer (!sp) only: for a set-point to is s->head */
#define STAGING(to) ((gainset_t *)(void *)(to))

__attribute__((noinline)) static int finish(sdo_t *s, app_t *a, uint8_t *to, can_frame_t *out)
{
    const gs_head_t *h = (const gs_head_t *)(void *)to;      /* s->head, or the staging set's head */
    uint32_t sp = s->setpoint, r = SDO_R_CHECKSUM, lo, at;

    if (s->crc == CRC32_RESIDUE) {
        r = SDO_R_MALFORMED;
        if (h->format == GSIMAGE_FORMAT && h->flags <= GSIMAGE_FLAG_APPLY_AT
            && (sp || (s->pos == GSIMAGE_SIZE(STAGING(to)->n) && !STAGING(to)->reserved
                       && (r = (uint32_t)sdo_check(STAGING(to), a->node)) == SDO_R_NONE))) {
            /* the one of next - 32768 .. next + 32767 that is apply_at mod 65536, next = last_sample + 1 (0
             * before any sample: app_init's -1) */
            lo = a->last_sample - 0x7FFFu;
            at = lo + ((h->apply_at - lo) & 0xFFFFu);
            if (!sp) {
                (void)app_stage(a, STAGING(to), at, h->flags);    /* pre-operational: it runs at once */
            } else if (a->loop.gs) {
                (void)app_stage_setpoint(a, s->y0_q16, at, h->flags);
            } else {    /* the start set-point, as app_init's, acked at once: reason 0, the last sample (-1: none yet) */
                a->y0_q16 = s->y0_q16;
                return reply(out, a, CMD_ACK | 3u | a->last_sample << 16, (uint32_t)s->y0_q16);
            }
            return 0;
        }
    }
    return reply(out, a, CMD_ACK | sp << 1 | r << 8,
                 sp ? (uint32_t)s->y0_q16 : (uint32_t)STAGING(to)->version);
}

/* An initiate: the transfer set up into its receiver (s->to: the set-point's, or app_staging's buffer, chosen
 * once for the transfer), or the abort code (s->setpoint names the object either way). */
static uint32_t initiate(sdo_t *s, app_t *a, const can_frame_t *in)
{
    gainset_t *g = app_staging(a);
    uint32_t size = can_word(in, 1);                           /* bytes 4..7: the image size */
    uint32_t sp = (can_word(in, 0) >> 8) - (SDO_INDEX | (uint32_t)SDO_SUBINDEX << 16);    /* index, subindex */

    s->setpoint = 0;
    if (sp > 1u) {                                             /* 0: the gain set, 1: the set-point */
        return ABORT_NO_OBJECT;
    }
    s->setpoint = (uint8_t)sp;
    /* the object's sizes, lo .. lo + span (size below lo wraps above the span): a gain set's
     * GSIMAGE_SIZE_MIN .. GSIMAGE_SIZE_MAX, a set-point's GSIMAGE_SETPOINT_SIZE alone ((sp - 1) & span: 0) */
    if (size - (GSIMAGE_SIZE_MIN - sp * (GSIMAGE_SIZE_MIN - GSIMAGE_SETPOINT_SIZE))
        > ((sp - 1u) & (GSIMAGE_SIZE_MAX - GSIMAGE_SIZE_MIN))) {
        return ABORT_LENGTH;
    }
    if (!sp && !g) {
        return ABORT_STATE;
    }
    s->to = sp ? (uint8_t *)s + offsetof(sdo_t, head) : (uint8_t *)g;
    s->toggle = 0;
    s->pos = 0;
    s->size = (uint16_t)size;
    s->crc = ~0u;
    return 0;
}

int sdo_on_frame(sdo_t *s, app_t *a, const can_frame_t *in, can_frame_t out[SDO_OUT_MAX])
{
    const uint8_t *d = in->data;
    /* where image byte k goes: byte k of the set-point receiver (head, y0_q16) or of the staging set */
    uint8_t *to = s->to;
    uint32_t c = d[0], code = ABORT_COMMAND, cmd = CMD_ABORT, pos = s->pos, crc = s->crc;
    uint32_t end = pos + (7u - (c >> 1 & 7u));

    if (in->id != SDO_REQUEST_BASE + a->node) {
        return 0;
    }
    if (in->len == 8u && c == CMD_ABORT) {
        s->size = 0;
        return 0;
    }
    if (in->len == 8u && c == CMD_INITIATE) {
        if ((code = initiate(s, a, in)) == 0) {
            cmd = CMD_INITIATE_OK;
        }
    } else if (in->len == 8u && (c & 0xE0u) == 0 && s->size) {
        code = ABORT_TOGGLE;
        if ((c & 0x10u) == s->toggle) {
            code = ABORT_LENGTH;
            /* end <= size (past it, size - end wraps above 0xFFFF), and the last one ends the image (its
             * limit (1 - 1) & 0xFFFF is 0; another's 0xFFFF) */
            if (s->size - end <= (0xFFFFu & ((c & 1u) - 1u))) {
                for (; pos < end; pos++) {      /* into the CRC (its own CRC-32 too: then the residue) */
                    crc = crc_step(crc, *++d);
                    /* inside the target: a set-point image's 16 bytes are its receiver's head, y0_q16 and
                     * crc (sdo_setpoint_at: crc is written back below); a gain set's of order n < N_MAX,
                     * its CRC-32 included, fill gainset_t to within q's unused tail, one of order N_MAX to
                     * its end (gsimage_at_end: the CRC-32 is cut), one of a larger n, which finish refuses
                     * (DIMENSIONS), is cut there too */
                    if (pos < sizeof(gainset_t)) {
                        to[pos] = *d;
                    }
                }
                s->pos = (uint16_t)pos;
                s->crc = crc;
                reply(out, a, CMD_SEGMENT_OK | s->toggle, 0);
                s->toggle ^= 0x10u;
                if (!(c & 1u)) {
                    return 1;
                }
                s->size = 0;
                return 1 + finish(s, a, to, &out[1]);
            }
        }
    }
    if (code) {
        s->size = 0;
    }
    /* the object's index SDO_INDEX + setpoint (its bit 0 clear: + is |, sdo_setpoint_index), the subindex: one
     * constant ORed */
    return reply(out, a, cmd | (uint32_t)s->setpoint << 8 | ((uint32_t)SDO_INDEX << 8 | (uint32_t)SDO_SUBINDEX << 24),
                 code);
}

int sdo_poll_ack(app_t *a, can_frame_t *out)
{
    const app_ack_t *k;

    if (a->ack_in == a->ack_out) {      /* no ack (app.h's ring), tested here: app_next_ack's slot is then */
        return 0;                       /* never tested for NULL */
    }
    k = app_next_ack(a);
    /* kind | 1: APP_STAGE_GAINSET (1) gives 1, APP_STAGE_SETPOINT (2) 3: the set-point and boundary bits */
    return reply(out, a, CMD_ACK | k->kind | 1u | (uint32_t)k->reason << 8 | k->sample << 16, (uint32_t)k->value);
}
