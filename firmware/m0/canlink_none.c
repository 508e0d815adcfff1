/*
 * canlink_none.c - an empty CAN link: the slot a CAN controller driver fills on a real part.
 * Linked into core.elf so that `make size` weighs the unit without any link at all.
 *
 * Its receive mailbox and event are volatile and never written by the code, as a CAN
 * controller's registers would be: with -flto the compiler cannot know any field of a
 * received frame (id, length, data) or the event, so no path of the unit is folded away.
 */
#include "canlink.h"

/* A controller's mailbox registers, in the peripheral region (not RAM, as on a part with a CAN
 * controller); 0x4001F000 is a page no nRF51 peripheral uses. core.elf is weighed, never run. */
#define MAILBOX 0x4001F000u
typedef struct {                    /* words, as a CAN controller's mailbox (bxCAN's RIR, RDTR, RDLR, RDHR) */
    uint32_t id, len, lo, hi;       /* identifier, length (all 32 bits taken: any 0..255 reaches the unit), data */
} mailbox_t;
typedef struct {                    /* one block off one base address, as a controller's registers */
    mailbox_t rx, tx;               /* receive and transmit mailbox */
    int event;                      /* CAN_LINK_* */
} can_regs_t;
#define CAN (*(volatile can_regs_t *)MAILBOX)
#define rx CAN.rx
#define tx CAN.tx
#define rx_event CAN.event

void can_link_init(void)
{
}

int can_link_recv(can_frame_t *f, int *event)
{
    *event = rx_event;
    f->id = rx.id;
    f->len = (uint8_t)rx.len;
    can_set_words(f, rx.lo, rx.hi);
    return *event == CAN_LINK_NONE && f->id != 0;
}

int can_link_send(const can_frame_t *f)
{
    tx.id = f->id;
    tx.len = f->len;
    tx.lo = can_word(f, 0);
    tx.hi = can_word(f, 1);
    return rx_event < 0 ? -1 : 0;   /* a controller's error flag: a send error the unit counts */
}

void can_link_wait(void)
{
}
