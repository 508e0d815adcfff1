/*
 * io_host.c - io.h on the host: stdin, stdout, exit.
 */
#include <stdio.h>
#include <stdlib.h>

#include "io.h"
#include "selftest.h"

int io_getc(void)
{
    int c = getchar();

    return c == EOF ? -1 : c;
}

void io_putc(int c)
{
    putchar(c);
    if (c == '\n') {
        fflush(stdout);
    }
}

long io_stack_used(void)
{
    return -1;
}

void io_exit(int status)
{
    fflush(stdout);
    exit(status);
}

int main(void)
{
    io_exit(selftest_run());
    return 0;
}
