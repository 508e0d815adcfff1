/*
 * canlink_slcan.c - the CAN link over SLCAN on the nRF51 UART (python-can's "slcan").
 */
#include "canlink.h"
#include "slcan.h"
#include "uart.h"

static slcan_t link;
static uint8_t mid_line;            /* 0: the next byte begins a line (zero-initialised: no .data) */
static char line_kind;              /* its first byte: 't' a frame, 'T'/'x' extended, 'r'/'R' remote */

static void put_text(const char *s)
{
    while (*s) {
        uart_put((uint8_t)*s++);
    }
}

void can_link_init(void)
{
    uart_init();
    uart_wait_init();
    slcan_init(&link);
}

/* The event of a line slcan.c refused: a remote or an extended frame (it answers those BEL). */
static int refused(char kind)
{
    return kind == 'r' || kind == 'R' ? CAN_LINK_REMOTE : kind == 'T' || kind == 'x' ? CAN_LINK_EXTENDED
                                                                                     : CAN_LINK_NONE;
}

int can_link_recv(can_frame_t *f, int *event)
{
    char reply[SLCAN_REPLY_MAX];
    uint8_t b;
    int rc;

    *event = CAN_LINK_NONE;
    while (uart_poll(&b)) {
        if (!mid_line) {
            line_kind = (char)b;
        }
        mid_line = b != '\r';
        rc = slcan_feed(&link, b, f, reply);
        put_text(reply);
        if (rc == SLCAN_OPENED) {
            *event = CAN_LINK_OPENED;
            return 0;
        }
        if (rc == SLCAN_FRAME) {
            return 1;
        }
        if (!mid_line && link.open == 1 && (*event = refused(line_kind)) != CAN_LINK_NONE) {
            return 0;
        }
    }
    return 0;
}

int can_link_send(const can_frame_t *f)
{
    char line[SLCAN_LINE_MAX];

    if (link.open != 1) {
        return -1;
    }
    slcan_format(f, line);
    put_text(line);
    return 0;
}

void can_link_wait(void)
{
    uart_wait();
}
