/*
 * e2e.c - CRC-8 SAE J1850 and the E2E receiver, byte-exact with contract/e2e.py.
 *
 * The CRC runs a nibble at a time: a 16-byte table (four steps of the bitwise CRC,
 * poly 0x1D, from each high nibble) instead of the usual 256 bytes, about six times
 * faster than bit by bit (two 9-byte CRCs per sample) for 16 B of flash.
 */
#include "e2e.h"

uint8_t e2e_crc8(const uint8_t *data, size_t len, uint8_t crc)
{
    static const uint8_t nibble[16] = {
        0x00, 0x1D, 0x3A, 0x27, 0x74, 0x69, 0x4E, 0x53, 0xE8, 0xF5, 0xD2, 0xCF, 0x9C, 0x81, 0xA6, 0xBB,
    };
    size_t i;
    int half;

    for (i = 0; i < len; i++) {
        crc ^= data[i];
        for (half = 0; half < 2; half++) {
            crc = (uint8_t)((crc << 4) ^ nibble[crc >> 4]);
        }
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t e2e_frame_crc(uint16_t data_id, const uint8_t *data, size_t len)
{
    const uint8_t id[2] = {(uint8_t)(data_id & 0xFFu), (uint8_t)(data_id >> 8)};

    return e2e_crc8(data + 1, len - 1, (uint8_t)(e2e_crc8(id, 2, 0xFFu) ^ 0xFFu));    /* the id, then the data */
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
