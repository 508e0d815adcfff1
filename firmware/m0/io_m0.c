/*
 * io_m0.c - io.h on the nRF51: the UART carries the bytes, semihosting stops QEMU.
 */
#include "io.h"
#include "semihost.h"
#include "uart.h"

int io_getc(void)
{
    uint8_t b;

    while (!uart_poll(&b)) {
    }
    return b;
}

void io_putc(int c)
{
    uart_put((uint8_t)c);
}

void io_exit(int status)
{
    uart_flush();
    semihost_exit(status);
}

#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATION_EXIT 0x20026

void semihost_exit(int status)
{
    static volatile int block[2];
    register int r0 __asm__("r0") = SYS_EXIT_EXTENDED;
    register volatile int *r1 __asm__("r1") = block;

    block[0] = ADP_STOPPED_APPLICATION_EXIT;
    block[1] = status;
    __asm__ volatile("bkpt 0xAB" : : "r"(r0), "r"(r1) : "memory");
    for (;;) {
    }
}
