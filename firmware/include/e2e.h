/*
 * e2e.h - end-to-end protection of the PDOs (twin of contract/e2e.py), after AUTOSAR
 * E2E profiles 1/11 (DataIDMode "both").
 *
 * Byte 0 of a protected frame is the CRC, the low nibble of byte 1 an alive counter
 * 0..15. The CRC is CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF, no
 * reflection; check value 0x4B for "123456789") over
 *
 *     data_id & 0xFF, data_id >> 8, data[1], ..., data[len-1]
 */
#ifndef FW_E2E_H
#define FW_E2E_H

#include <stddef.h>
#include <stdint.h>

typedef enum {
    E2E_INITIAL = 0,            /* first frame seen: accepted */
    E2E_OK = 1,                 /* counter advanced by one */
    E2E_OK_SOME_LOST = 2,       /* counter advanced by 2..max_delta: accepted, losses counted */
    E2E_REPEATED = 3,           /* same counter again: rejected */
    E2E_WRONG_SEQUENCE = 4,     /* counter jumped further than max_delta: rejected (resyncs) */
    E2E_WRONG_CRC = 5           /* CRC mismatch or shorter than 2 bytes: rejected */
} e2e_status_t;

#define E2E_ACCEPTED(st) ((st) <= E2E_OK_SOME_LOST)
#define E2E_ERR_MAX_DELTA (-1)

typedef struct {
    uint32_t lost;              /* frames lost, summed over OK_SOME_LOST (saturates) */
    uint16_t data_id;           /* the 16-bit data id, never sent */
    uint8_t max_delta;          /* 1..14 */
    uint8_t last;               /* last accepted counter 0..15, E2E_NONE before the first frame */
} e2e_rx_t;

#define E2E_NONE 0xFFu

/* CRC-8 SAE J1850 of data, starting from crc (0xFF for a fresh CRC), xor-out applied. */
uint8_t e2e_crc8(const uint8_t *data, size_t len, uint8_t crc);

/* The E2E CRC of a frame: over the data id (low, high) and every byte but byte 0 (len >= 1). */
uint8_t e2e_frame_crc(uint16_t data_id, const uint8_t *data, size_t len);

/* Write counter (mod 16) into byte 1's low nibble and the CRC into byte 0 (len >= 2). */
void e2e_protect(uint16_t data_id, uint8_t *data, size_t len, uint8_t counter);

/* Start a receiver for data_id; E2E_ERR_MAX_DELTA unless 1 <= max_delta <= 14. */
int e2e_rx_init(e2e_rx_t *rx, uint16_t data_id, uint8_t max_delta);

/* Classify one received payload; the counter state advances on accepted and resynced frames. */
e2e_status_t e2e_rx_check(e2e_rx_t *rx, const uint8_t *data, size_t len);

#endif
