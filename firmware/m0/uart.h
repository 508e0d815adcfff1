/*
 * uart.h - the nRF51 UART0, polled (no interrupt handler, no DMA); the RX interrupt only wakes WFI.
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

/* Let uart_wait sleep until a byte arrives: the RX interrupt wakes WFI, PRIMASK keeps it from
 * being taken (ARMv6-M: WFI wakes on a pending interrupt even when PRIMASK masks it). */
void uart_wait_init(void);

/* Sleep (WFI) until a byte may have arrived; returns at once if one has. */
void uart_wait(void);

#endif
