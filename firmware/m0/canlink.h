/*
 * canlink.h - the unit's CAN link: what a CAN controller driver provides.
 * Here SLCAN over the UART (canlink_slcan.c) or nothing at all (canlink_none.c,
 * the footprint build: a real part puts its CAN controller driver in this slot).
 */
#ifndef FW_CANLINK_H
#define FW_CANLINK_H

#include "frames.h"

void can_link_init(void);

/* 1 and a received frame in *f, else 0 (never blocks). Sets *opened when the bus just came up. */
int can_link_recv(can_frame_t *f, int *opened);

/* Queue one frame for sending. */
void can_link_send(const can_frame_t *f);

/* Sleep until a frame may have come (WFI on the link's interrupt); returns at once if one has. A busy
 * poll instead keeps an emulator's I/O thread waiting for the CPU (QEMU: tens of ms per frame). */
void can_link_wait(void);

#endif
