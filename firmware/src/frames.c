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

static uint16_t get16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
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

/* The E2E CRC of an 8-byte PDO with identifier cob (its data id 0xD000 | cob). */
static __attribute__((noinline)) uint8_t pdo_crc(uint32_t cob, const uint8_t *data)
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

int frames_encode_pdo(const frame_t *f, can_frame_t *out)
{
    uint32_t cob;

    if (bad_node(f) || (f->kind != FRAME_ADC && f->kind != FRAME_DAC)) {
        return FRAME_ERR_FIELD;
    }
    cob = FRAME_ADC_BASE + (uint32_t)(f->kind - FRAME_ADC) * (FRAME_DAC_BASE - FRAME_ADC_BASE) + f->node;  /* ADC or DAC */
    can_put8(out, cob, ((f->status & 0x70u) | (f->counter & 0x0Fu)) << 8 | (uint32_t)f->value << 16,  /* status | counter */
             f->sample | (uint32_t)((f->kind == FRAME_DAC || (f->status & 0x40u)) ? f->version : 0u) << 16);
    out->data[0] = pdo_crc(cob, out->data);                                     /* e2e_protect, in place */
    return FRAME_OK;
}

int frames_encode_heartbeat(const frame_t *f, can_frame_t *out)
{
    if (bad_node(f) || f->state > 0x7Fu) {
        return FRAME_ERR_FIELD;
    }
    out->id = FRAME_HEARTBEAT_BASE + f->node;
    out->len = 1;
    out->data[0] = f->state;
    return FRAME_OK;
}

int frames_encode_emcy(const frame_t *f, can_frame_t *out)
{
    uint32_t faults = f->faults > 0xFFFFu ? 0xFFFFu : f->faults;       /* sent saturated */

    if (bad_node(f)) {
        return FRAME_ERR_FIELD;
    }
    can_put8(out, FRAME_EMCY_BASE + f->node, f->code | (uint32_t)f->reg << 16 | faults << 24,
             faults >> 8 | (uint32_t)f->sample << 8 | (uint32_t)f->mode << 24);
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

int frames_decode_sync(uint32_t id, const uint8_t *data, size_t len, frame_t *out)
{
    int kind = head(id, len, 1u << FRAME_SYNC, out);

    if (kind < 0) {
        return kind;
    }
    out->sample = get16(data);
    return FRAME_OK;
}

int frames_decode_heartbeat(uint32_t id, const uint8_t *data, size_t len, frame_t *out)
{
    int kind = head(id, len, 1u << FRAME_HEARTBEAT, out);

    if (kind < 0) {
        return kind;
    }
    out->state = data[0];
    return FRAME_OK;
}

int frames_decode_emcy(uint32_t id, const uint8_t *data, size_t len, frame_t *out)
{
    int kind = head(id, len, 1u << FRAME_EMCY, out);

    if (kind < 0) {
        return kind;
    }
    out->code = get16(&data[0]);
    out->reg = data[2];
    out->faults = get16(&data[3]);
    out->sample = get16(&data[5]);
    out->mode = data[7];
    return FRAME_OK;
}

int frames_decode_pdo(uint32_t id, const uint8_t *data, size_t len, int check_crc, frame_t *out)
{
    int kind = head(id, len, 1u << FRAME_ADC | 1u << FRAME_DAC, out);
    uint8_t status;

    if (kind < 0) {
        return kind;
    }
    if (check_crc && data[0] != pdo_crc(id, data)) {
        return FRAME_ERR_CRC;
    }
    status = data[1];                                   /* status bits | alive counter */
    out->version = get16(&data[6]);
    if ((status & 0x80u) || (kind == FRAME_ADC && out->version && !(status & 0x40u))) {
        return FRAME_ERR_FIELD;
    }
    out->counter = status & 0x0Fu;
    out->status = status & 0xF0u;
    out->value = get16(&data[2]);
    out->sample = get16(&data[4]);
    return FRAME_OK;
}

int frames_decode(uint32_t id, const uint8_t *data, size_t len, int check_crc, frame_t *out)
{
    uint8_t node;

    switch (frames_kind_of(id, &node)) {
    case FRAME_SYNC: return frames_decode_sync(id, data, len, out);
    case FRAME_ADC:
    case FRAME_DAC: return frames_decode_pdo(id, data, len, check_crc, out);
    case FRAME_HEARTBEAT: return frames_decode_heartbeat(id, data, len, out);
    case FRAME_EMCY: return frames_decode_emcy(id, data, len, out);
    default: return FRAME_ERR_ID;
    }
}
