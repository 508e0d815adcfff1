/*
 * slcan.h - the SLCAN (Lawicel) ASCII protocol, as a serial CAN adapter speaks it, so
 * that python-can's "slcan" interface can open the unit's UART as a bus.
 *
 * Commands (each ends with CR; LF is ignored), answered with CR (OK) or BEL (error):
 *   S0..S8 bitrate, sXXYY bit timing (only while closed); O open; L open listen-only;
 *   C close; V -> "V0101"; N -> "NFW01"; F -> "F00"; Z0/Z1 timestamps (accepted, off);
 *   tIIIL<data> a standard data frame (only while open, not listen-only).
 * Extended, remote and FD frames are answered BEL. Received frames go to the unit;
 * the unit's frames go out as "tIIIL<data>\r".
 *
 * Not part of the unit's footprint: a real chip has a CAN controller instead.
 */
#ifndef FW_SLCAN_H
#define FW_SLCAN_H

#include <stddef.h>
#include <stdint.h>

#include "frames.h"

#define SLCAN_LINE_MAX 30       /* "T" + 8 id + 1 dlc + 16 data + slack */
#define SLCAN_REPLY_MAX 8

enum { SLCAN_NONE = 0, SLCAN_FRAME = 1, SLCAN_OPENED = 2 };

typedef struct {
    char line[SLCAN_LINE_MAX];
    uint8_t len;                /* bytes in line */
    uint8_t overflow;           /* the line ran past SLCAN_LINE_MAX: answer BEL at its end */
    uint8_t open;               /* 0 closed, 1 open, 2 listen-only */
    uint8_t bitrate;            /* the S code last set (0..8), 0xFF none */
} slcan_t;

void slcan_init(slcan_t *s);

/*
 * Feed one received byte. At the end of a line the reply (NUL-terminated, maybe empty)
 * is written to reply; returns SLCAN_FRAME with *frame filled for a received frame,
 * SLCAN_OPENED when the channel was just opened, else SLCAN_NONE.
 */
int slcan_feed(slcan_t *s, uint8_t byte, can_frame_t *frame, char reply[SLCAN_REPLY_MAX]);

/* Format a standard data frame as "tIIIL<data>\r" (NUL-terminated); returns its length. */
size_t slcan_format(const can_frame_t *frame, char out[SLCAN_LINE_MAX]);

#endif
