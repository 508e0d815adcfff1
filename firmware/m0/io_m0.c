/*
 * io_m0.c - io.h on the nRF51: the UART carries the bytes, semihosting stops QEMU.
 */
#include <stdint.h>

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

#define PAINT 0xA5A5A5A5u

extern uint32_t _ebss, _estack;

/* Fill the free RAM below the current stack pointer with PAINT (call it first thing in main). */
void io_paint_stack(void)
{
    uintptr_t sp;
    volatile uint32_t *p = &_ebss;

    __asm__ volatile("mov %0, sp" : "=r"(sp));
    while ((uintptr_t)p + 64u < sp) {          /* leave this frame and a margin untouched */
        *p++ = PAINT;
    }
}

long io_stack_used(void)
{
    const uint32_t *p = &_ebss;

    while (p < &_estack && *p == PAINT) {
        p++;
    }
    return (long)((&_estack - p) * 4);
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
