/*
 * canlink_slcan.c - the CAN link over SLCAN on the nRF51 UART (python-can's "slcan").
 */
#include "canlink.h"
#include "slcan.h"
#include "uart.h"

static slcan_t link;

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

int can_link_recv(can_frame_t *f, int *opened)
{
    char reply[SLCAN_REPLY_MAX];
    uint8_t b;
    int rc;

    *opened = 0;
    while (uart_poll(&b)) {
        rc = slcan_feed(&link, b, f, reply);
        put_text(reply);
        if (rc == SLCAN_OPENED) {
            *opened = 1;
            return 0;
        }
        if (rc == SLCAN_FRAME) {
            return 1;
        }
    }
    return 0;
}

void can_link_send(const can_frame_t *f)
{
    char line[SLCAN_LINE_MAX];

    if (link.open == 1) {
        slcan_format(f, line);
        put_text(line);
    }
}

void can_link_wait(void)
{
    uart_wait();
}
