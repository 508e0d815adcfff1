/*
 * frames.c - encode/decode of SYNC, ADC, DAC, EMCY and heartbeat, byte-exact with
 * contract/frames.py (little-endian payloads, checks in the same order).
 */
#include "frames.h"

#include "e2e.h"

static void put16(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
}

/* By kind (FRAME_SYNC .. FRAME_HEARTBEAT): the id base >> 7 (every base is a multiple of 0x80) in the
 * high nibble, the DLC in the low one; an id is base + node, node 1..127 (SYNC: node 0, id 0x080). */
static const uint8_t layout[5] = {
    (FRAME_SYNC_ID >> 7) << 4 | 2, (FRAME_EMCY_BASE >> 7) << 4 | 8, (FRAME_ADC_BASE >> 7) << 4 | 8,
    (FRAME_DAC_BASE >> 7) << 4 | 8, (FRAME_HEARTBEAT_BASE >> 7) << 4 | 1,
};

uint16_t frames_data_id(uint32_t cob_id)
{
    return (uint16_t)(FRAME_DATA_ID_BASE | (cob_id & 0x0FFFu));
}

int frames_kind_of(uint32_t id, uint8_t *node)
{
    uint32_t low = id & 0x7Fu;
    int kind;

    for (kind = FRAME_HEARTBEAT; kind >= FRAME_SYNC; kind--) {
        /* every kind but SYNC takes nodes 1..127; SYNC, tried last, is what is left of EMCY's base: node 0 */
        if (id >> 7 == layout[kind] >> 4u && (low || kind == FRAME_SYNC)) {
            *node = (uint8_t)low;
            return kind;
        }
    }
    return FRAME_ERR_ID;
}

__attribute__((noinline)) uint8_t frames_pdo_crc(uint32_t cob, const uint8_t *data)
{
    return e2e_frame_crc(frames_data_id(cob), data, 8);
}

static int bad_node(const frame_t *f)
{
    return f->node < FRAME_NODE_MIN || f->node > FRAME_NODE_MAX;
}

int frames_encode_sync(const frame_t *f, can_frame_t *out)
{
    out->id = FRAME_SYNC_ID;
    out->len = 2;
    put16(out->data, f->sample);
    return FRAME_OK;
}

void frames_put_pdo(can_frame_t *out, uint32_t cob, uint32_t lo, uint32_t hi)
{
    can_put8(out, cob, lo, hi);
    out->data[0] = frames_pdo_crc(cob, out->data);                              /* e2e_protect, in place */
}

int frames_encode_pdo(const frame_t *f, can_frame_t *out)
{
    uint32_t status = f->status & 0x70u;        /* the status bits of the wire, and the counter mod 16 */

    if (bad_node(f) || (f->kind != FRAME_ADC && f->kind != FRAME_DAC)) {
        return FRAME_ERR_FIELD;
    }
    frames_put_pdo(out, FRAME_ADC_BASE + (uint32_t)(f->kind - FRAME_ADC) * (FRAME_DAC_BASE - FRAME_ADC_BASE) + f->node,
                   FRAME_PDO_LO(status | (f->counter & 0x0Fu), f->value),
                   FRAME_PDO_HI(f->sample, (f->kind == FRAME_DAC || (status & 0x40u)) ? f->version : 0u));
    return FRAME_OK;
}

void frames_put_heartbeat(const frame_t *f, can_frame_t *out)
{
    out->id = FRAME_HEARTBEAT_BASE + f->node;
    out->len = 1;
    out->data[0] = f->state;
}

int frames_encode_heartbeat(const frame_t *f, can_frame_t *out)
{
    if (bad_node(f) || f->state > 0x7Fu) {
        return FRAME_ERR_FIELD;
    }
    frames_put_heartbeat(f, out);
    return FRAME_OK;
}

int frames_encode_emcy(const frame_t *f, can_frame_t *out)
{
    uint32_t faults = f->faults > 0xFFFFu ? 0xFFFFu : f->faults;       /* sent saturated */

    if (bad_node(f)) {
        return FRAME_ERR_FIELD;
    }
    can_put8(out, FRAME_EMCY_BASE + f->node, FRAME_EMCY_LO(f->code, f->reg, faults),
             FRAME_EMCY_HI(faults, f->sample, f->mode));
    return FRAME_OK;
}

int frames_encode(const frame_t *f, can_frame_t *out)
{
    switch (f->kind) {
    case FRAME_SYNC: return frames_encode_sync(f, out);
    case FRAME_ADC:
    case FRAME_DAC: return frames_encode_pdo(f, out);
    case FRAME_HEARTBEAT: return frames_encode_heartbeat(f, out);
    case FRAME_EMCY: return frames_encode_emcy(f, out);
    default: return FRAME_ERR_FIELD;
    }
}

/* The start of every decoder, in contract.frames.decode's order: out zeroed, kind_of (the node into out),
 * the length, then the kind (kinds: a bit per kind the decoder takes). The kind, or the error. */
static int head(uint32_t id, size_t len, unsigned kinds, frame_t *out)
{
    uint8_t *p = (uint8_t *)out;
    size_t i;
    int kind;

    for (i = 0; i < sizeof *out; i++) {
        p[i] = 0;
    }
    kind = frames_kind_of(id, &out->node);
    if (kind < 0) {
        return FRAME_ERR_ID;
    }
    if (len != (layout[kind] & 0x0Fu)) {
        return FRAME_ERR_LENGTH;
    }
    if (!(kinds >> kind & 1u)) {
        return FRAME_ERR_ID;
    }
    out->kind = (uint8_t)kind;
    return kind;
}

int frames_decode_rx(const can_frame_t *in, int kind, int check_crc, frame_t *out)
{
    /* crc, status | counter, value; sample, version: read before the length is checked (a shorter frame's other
     * bytes are unspecified, never undefined: uint32_t has no trap representation) */
    uint32_t lo = can_word(in, 0), hi = can_word(in, 1);
    uint32_t status = lo >> 8 & 0xFFu;                      /* status bits | alive counter */

    /* every field first, whatever the verdict, so that every path writes them (the unit's reads need no zeroed
     * frame); a SYNC's sample is bytes 0..1, its other fields its bytes past its length */
    out->version = (uint16_t)(hi >> 16);
    out->counter = (uint8_t)(status & 0x0Fu);
    out->status = (uint8_t)(status & 0xF0u);
    out->value = (uint16_t)(lo >> 16);
    out->sample = (uint16_t)(kind == FRAME_SYNC ? lo : hi);
    if (in->len != (layout[kind] & 0x0Fu)) {
        return FRAME_ERR_LENGTH;
    }
    if (kind == FRAME_SYNC) {
        return FRAME_OK;
    }
    if (check_crc && in->data[0] != frames_pdo_crc(in->id, in->data)) {
        return FRAME_ERR_CRC;
    }
    if ((status & 0x80u) || (kind == FRAME_ADC && out->version && !(status & 0x40u))) {
        return FRAME_ERR_FIELD;
    }
    return FRAME_OK;
}

int frames_decode_sync(const can_frame_t *in, frame_t *out)
{
    int kind = head(in->id, in->len, 1u << FRAME_SYNC, out);

    if (kind < 0) {
        return kind;
    }
    out->sample = (uint16_t)can_word(in, 0);
    return FRAME_OK;
}

int frames_decode_heartbeat(const can_frame_t *in, frame_t *out)
{
    int kind = head(in->id, in->len, 1u << FRAME_HEARTBEAT, out);

    if (kind < 0) {
        return kind;
    }
    out->state = in->data[0];
    return FRAME_OK;
}

int frames_decode_emcy(const can_frame_t *in, frame_t *out)
{
    int kind = head(in->id, in->len, 1u << FRAME_EMCY, out);
    uint32_t lo, hi;

    if (kind < 0) {
        return kind;
    }
    lo = can_word(in, 0);                               /* the 8 bytes (the length is 8) */
    hi = can_word(in, 1);
    out->code = (uint16_t)lo;                           /* code u16, reg u8, faults u16, sample u16, mode u8 */
    out->reg = (uint8_t)(lo >> 16);
    out->faults = lo >> 24 | (hi & 0xFFu) << 8;
    out->sample = (uint16_t)(hi >> 8);
    out->mode = (uint8_t)(hi >> 24);
    return FRAME_OK;
}

int frames_decode_pdo(const can_frame_t *in, int check_crc, frame_t *out)
{
    int kind = head(in->id, in->len, 1u << FRAME_ADC | 1u << FRAME_DAC, out);

    return kind < 0 ? kind : frames_decode_rx(in, kind, check_crc, out);
}

int frames_decode(uint32_t id, const uint8_t *data, size_t len, int check_crc, frame_t *out)
{
    can_frame_t in;
    uint8_t node;
    size_t i;

    in.id = id;
    in.len = (uint8_t)(len > 8u ? 9u : len);            /* past 8: a length no kind has */
    for (i = 0; i < 8u; i++) {
        in.data[i] = i < len ? data[i] : 0u;
    }
    switch (frames_kind_of(id, &node)) {
    case FRAME_SYNC: return frames_decode_sync(&in, out);
    case FRAME_ADC:
    case FRAME_DAC: return frames_decode_pdo(&in, check_crc, out);
    case FRAME_HEARTBEAT: return frames_decode_heartbeat(&in, out);
    case FRAME_EMCY: return frames_decode_emcy(&in, out);
    default: return FRAME_ERR_ID;
    }
}
