/*
 * timer.h - the sample deadline: the nRF51's TIMER0 as a one-shot (1 MHz, 32 bits). Its interrupt
 * is enabled only to wake WFI (PRIMASK keeps it from being taken, as the UART's).
 */
#ifndef FW_TIMER_H
#define FW_TIMER_H

#include <stdint.h>

void deadline_init(void);

/* (Re)start: the deadline passes us microseconds from now. */
void deadline_start(uint32_t us);

/* No deadline (nothing open). */
void deadline_stop(void);

/* 1 once the deadline started last has passed (until the next start or stop). */
int deadline_passed(void);

#endif
