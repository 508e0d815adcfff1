/*
 * sdo.h - the gain-set download (contract/sdo.py): a CiA 301 SDO segmented download of the
 * gain-set image (contract/gainset_image.py, offsets in gsimage.h) into app_staging(), and of
 * the set-point image into the receiver (object 0x2001).
 *
 * The receiver writes image byte k at byte k of the staging gainset_t (the image is its layout;
 * no second buffer), keeps the running CRC-32, and after the last segment checks the image itself, in the order
 * of contract.gainset_image.verdict: CRC, format and flags, size for n, then sdo_check (the
 * checks of contract.gainset.parse on the integers, the int64 bounds of contract/bounds.py
 * included), then app_stage (app_stage_setpoint). A refusal is an ack frame (0xE0 | setpoint << 1)
 * at once; a staged item is acked (| 1) from app_next_ack once its boundary came (sdo_poll_ack).
 * apply_at travels mod 65536 and is taken as the sample nearest the unit's next one.
 */
#ifndef FW_SDO_H
#define FW_SDO_H

#include <stddef.h>
#include <stdint.h>

#include "app.h"
#include "gsimage.h"

#define SDO_REQUEST_BASE 0x600u
#define SDO_RESPONSE_BASE 0x580u
#define SDO_INDEX 0x2000u
#define SDO_SETPOINT_INDEX 0x2001u
#define SDO_SUBINDEX 0x01u
#define SDO_OUT_MAX 2           /* a segment's response and, after the last, a refusal */

/* contract/reasons.py: the codes the image checks give */
enum { SDO_R_NONE = 0, SDO_R_MALFORMED = 1, SDO_R_CHECKSUM = 3, SDO_R_NODE = 5, SDO_R_DIMENSIONS = 6,
       SDO_R_OVERFLOW = 7 };

typedef struct {
    uint16_t size;              /* bytes announced by the initiate; 0: no transfer under way */
    uint16_t pos;               /* bytes received */
    gs_head_t head;             /* a set-point image as it arrives (its bytes 0..15 land on head, */
    int64_t y0_q16;             /* y0_q16 and crc, as a gain-set image's land on the staging gainset_t) */
    uint32_t crc;               /* CRC-32 register of the bytes so far (before the final inversion) */
    uint8_t setpoint;           /* ... of the set-point image (object 0x2001), else of a gain set */
    uint8_t toggle;             /* the toggle bit the next segment must carry, in its place (0 or 0x10) */
    uint8_t *to;                /* where image byte k goes (when size): head's, or app_staging()'s at the initiate */
} sdo_t;

/* No transfer under way. A zeroed sdo_t is in the same state (main_unit.c's static one needs no call). */
void sdo_init(sdo_t *s);

/* sizeof(sdo_t), for the ctypes mirror (firmware/tools/fwsdo.py); not linked into the M0 images. */
size_t sdo_sizeof(void);

/* One received frame: an SDO request of a's node is answered (frames written to out, 0..2); others: 0. */
int sdo_on_frame(sdo_t *s, app_t *a, const can_frame_t *in, can_frame_t out[SDO_OUT_MAX]);

/* The ack frame of the oldest item applied or refused since the last call (app_next_ack): 1, else 0. */
int sdo_poll_ack(app_t *a, can_frame_t *out);

/* contract.gainset.parse's verdict on the integers of g for a unit of node (a contract/reasons.py code). */
int sdo_check(const gainset_t *g, uint8_t node);

/* CRC-32 (zlib.crc32) of n bytes, continuing from crc (0 to start). */
uint32_t sdo_crc32(uint32_t crc, const uint8_t *p, uint32_t n);

#endif
