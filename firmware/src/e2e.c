/*
 * e2e.c - CRC-8 SAE J1850 and the E2E receiver, byte-exact with contract/e2e.py.
 *
 * The CRC is computed bitwise: a 256-byte table would cost 256 B of the 4 KiB flash
 * to save ~8 shift/xor steps per byte on 9-byte inputs (two frames per sample).
 */
#include "e2e.h"

#define POLY 0x1Du

static uint8_t crc_byte(uint8_t crc, uint8_t b)
{
    int k;

    crc ^= b;
    for (k = 0; k < 8; k++) {
        crc = (uint8_t)((crc & 0x80u) ? (uint8_t)(crc << 1) ^ POLY : (uint8_t)(crc << 1));
    }
    return crc;
}

uint8_t e2e_crc8(const uint8_t *data, size_t len, uint8_t crc)
{
    size_t i;

    for (i = 0; i < len; i++) {
        crc = crc_byte(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t e2e_frame_crc(uint16_t data_id, const uint8_t *data, size_t len)
{
    uint8_t crc = crc_byte(crc_byte(0xFFu, (uint8_t)(data_id & 0xFFu)), (uint8_t)(data_id >> 8));

    return e2e_crc8(data + 1, len - 1, crc);
}

void e2e_protect(uint16_t data_id, uint8_t *data, size_t len, uint8_t counter)
{
    data[1] = (uint8_t)((data[1] & 0xF0u) | (counter & 0x0Fu));
    data[0] = e2e_frame_crc(data_id, data, len);
}

int e2e_rx_init(e2e_rx_t *rx, uint16_t data_id, uint8_t max_delta)
{
    if (max_delta < 1 || max_delta > 14) {
        return E2E_ERR_MAX_DELTA;
    }
    rx->data_id = data_id;
    rx->max_delta = max_delta;
    rx->last = E2E_NONE;
    rx->lost = 0;
    return 0;
}

e2e_status_t e2e_rx_check(e2e_rx_t *rx, const uint8_t *data, size_t len)
{
    uint8_t ctr, delta;

    if (len < 2 || data[0] != e2e_frame_crc(rx->data_id, data, len)) {
        return E2E_WRONG_CRC;
    }
    ctr = data[1] & 0x0Fu;
    if (rx->last == E2E_NONE) {
        rx->last = ctr;
        return E2E_INITIAL;
    }
    delta = (uint8_t)((ctr - rx->last) & 0x0Fu);
    if (delta == 0) {
        return E2E_REPEATED;
    }
    rx->last = ctr;
    if (delta == 1) {
        return E2E_OK;
    }
    if (delta <= rx->max_delta) {
        rx->lost = rx->lost > UINT32_MAX - (delta - 1u) ? UINT32_MAX : rx->lost + (delta - 1u);
        return E2E_OK_SOME_LOST;
    }
    return E2E_WRONG_SEQUENCE;
}
