/*
 * timer.h - the sample deadline: the nRF51's TIMER0 (32 us a count, 16 bits, free running). Its COMPARE[0]
 * event raises its interrupt line; the NVIC enables it only in a link that sleeps (uart.c: with PRIMASK set
 * first, so that it only wakes WFI and is never taken). The unit core enables no interrupt at all: an
 * exception the core took would fetch a vector the 4-entry table (startup.c) does not have.
 */
#ifndef FW_TIMER_H
#define FW_TIMER_H

#include <stdint.h>

#define DEADLINE_IRQ 8u         /* TIMER0's interrupt number on the nRF51 */

void deadline_init(void);

/* (Re)start: the deadline passes us microseconds from now (us < 2^21, 2.09 s; to 32 us, rounded down). */
void deadline_start(uint32_t us);

/* 1 once the deadline has passed since the last start or take, and taken (0 until it passes again: the next start's,
 * or the same count again 2^16 counts later, 2.1 s). */
int deadline_take(void);

#endif
