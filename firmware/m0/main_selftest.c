/*
 * main_selftest.c - the selftest.h line protocol over the UART; stops QEMU at the end.
 */
#include "io.h"
#include "selftest.h"
#include "uart.h"

int main(void)
{
    uart_init();
    io_exit(selftest_run());
    return 0;
}
