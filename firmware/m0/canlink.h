/*
 * canlink.h - the unit's CAN link: what a CAN controller driver provides.
 * Here SLCAN over the UART (canlink_slcan.c) or nothing at all (canlink_none.c,
 * the footprint build: a real part puts its CAN controller driver in this slot).
 */
#ifndef FW_CANLINK_H
#define FW_CANLINK_H

#include "frames.h"

void can_link_init(void);

/* What can_link_recv saw when it returns 0: nothing, the bus just came up, or a frame the unit
 * does not take, by the fault index it is counted as (local_unit/node.py counts them: remote, an
 * extended frame as unknown_id; app.h's APP_F_REMOTE and APP_F_UNKNOWN_ID, checked in main_unit.c). */
enum { CAN_LINK_NONE = 0, CAN_LINK_OPENED = 0x80, CAN_LINK_REMOTE = 13, CAN_LINK_EXTENDED = 6 };

/* 1 and a received standard data frame in *f, else 0 and *event (never blocks). */
int can_link_recv(can_frame_t *f, int *event);

/* Queue one frame for sending; 0, or -1 when the link cannot take it (a send error). */
int can_link_send(const can_frame_t *f);

/* Sleep until a frame may have come (WFI on the link's interrupt); returns at once if one has. A busy
 * poll instead keeps an emulator's I/O thread waiting for the CPU (QEMU: tens of ms per frame). */
void can_link_wait(void);

#endif
