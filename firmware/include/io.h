/*
 * io.h - the byte stream a test image talks over (host: stdin/stdout; M0: the nRF51 UART),
 * and how it stops (host: exit; M0: semihosting SYS_EXIT_EXTENDED).
 */
#ifndef FW_IO_H
#define FW_IO_H

/* Next byte of input, blocking; -1 at the end of the input. */
int io_getc(void);

/* Send one byte. */
void io_putc(int c);

/* Bytes of stack used so far (a painted-stack high-water mark), or -1 where not measured. */
long io_stack_used(void);

/* Stop the program with an exit status (0 success). */
void io_exit(int status);

#endif
