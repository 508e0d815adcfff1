/*
 * e2e.c - CRC-8 SAE J1850 and the E2E receiver, byte-exact with contract/e2e.py.
 *
 * The CRC runs bit by bit (poly 0x1D): the smallest code (20 B less than a nibble table and its loop),
 * for about 1,200 more instructions per sample (two 9-byte CRCs, measured with tools/icount.py).
 */
#include "e2e.h"

/* One byte into the CRC-8 register (poly 0x1D, MSB first). */
static inline __attribute__((always_inline)) uint8_t crc8_byte(uint8_t crc, uint8_t b)
{
    int bit;

    crc ^= b;
    for (bit = 0; bit < 8; bit++) {
        crc = (uint8_t)((crc << 1) ^ (0x1Du & (0u - (crc >> 7))));   /* 0 - top bit: all ones when set */
    }
    return crc;
}

uint8_t e2e_crc8(const uint8_t *data, size_t len, uint8_t crc)
{
    size_t i;

    for (i = 0; i < len; i++) {
        crc = crc8_byte(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t e2e_frame_crc(uint16_t data_id, const uint8_t *data, size_t len)
{
    uint32_t id = data_id;
    uint8_t crc = 0xFFu;
    size_t i;

    for (i = 0; i <= len; i++, id >>= 8) {  /* the id's two bytes (low, high), then data[1] .. data[len-1] */
        crc = crc8_byte(crc, (uint8_t)(i < 2u ? id : data[i - 1u]));
    }
    return (uint8_t)(crc ^ 0xFFu);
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
