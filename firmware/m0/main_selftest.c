/*
 * main_selftest.c - the selftest.h line protocol over the UART; stops QEMU at the end.
 */
#include "io.h"
#include "selftest.h"
#include "uart.h"

void io_paint_stack(void);

int main(void)
{
    io_paint_stack();
    uart_init();
    io_exit(selftest_run());
    return 0;
}
