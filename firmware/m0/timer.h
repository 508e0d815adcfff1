/*
 * timer.h - the sample deadline: the nRF51's TIMER0 (32 us a count, 16 bits, free running). Its interrupt
 * is enabled only to wake WFI (PRIMASK keeps it from being taken, as the UART's).
 */
#ifndef FW_TIMER_H
#define FW_TIMER_H

#include <stdint.h>

void deadline_init(void);

/* (Re)start: the deadline passes us microseconds from now (us < 2^21, 2.09 s; to 32 us, rounded down). */
void deadline_start(uint32_t us);

/* 1 once the deadline has passed since the last start or take, and taken (0 until it passes again: the next start's,
 * or the same count again 2^16 counts later, 2.1 s). */
int deadline_take(void);

#endif
