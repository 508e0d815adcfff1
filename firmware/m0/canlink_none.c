/*
 * canlink_none.c - an empty CAN link: the slot a CAN controller driver fills on a real part.
 * Linked into core.elf so that `make size` weighs the unit without any link at all.
 */
#include "canlink.h"

static volatile uint32_t rx_id;     /* never written: keeps the receive path alive for the linker */

void can_link_init(void)
{
}

int can_link_recv(can_frame_t *f, int *event)
{
    *event = CAN_LINK_NONE;
    f->id = rx_id;
    f->len = 0;
    return rx_id != 0;
}

int can_link_send(const can_frame_t *f)
{
    rx_id = f->id;
    return 0;
}

void can_link_wait(void)
{
}
