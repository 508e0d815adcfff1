/*
 * uart.h - the nRF51 UART0, polled (no interrupts, no DMA).
 */
#ifndef FW_UART_H
#define FW_UART_H

#include <stdint.h>

void uart_init(void);

/* 1 and the byte in *b when one has arrived, else 0 (never blocks). */
int uart_poll(uint8_t *b);

/* Send one byte (waits for the previous one to leave). */
void uart_put(uint8_t b);

/* Wait until the last byte has left. */
void uart_flush(void);

#endif
