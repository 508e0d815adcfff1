/*
 * timer.c - nRF51 TIMER0 at 0x40008000 (nRF51 Series Reference Manual, chapter 20) as the deadline:
 * COMPARE[0] us after the last start, 16 bits of 32 us counts, free running (no STOP, no STOP short).
 */
#include "timer.h"

#define TIMER0 0x40008000u
#define REG(off) (*(volatile uint32_t *)(TIMER0 + (off)))
#define TASKS_START REG(0x000)
#define TASKS_CLEAR REG(0x00C)
#define EVENTS_COMPARE0 REG(0x140)
#define INTENSET REG(0x304)
#define MODE REG(0x504)
#define PRESCALER REG(0x510)
#define CC0 REG(0x540)
#define NVIC_ICPR (*(volatile uint32_t *)0xE000E280u)

void deadline_init(void)
{
    /* MODE: timer, and BITMODE: 16 bits, their reset values (nRF51 RM 20.7; QEMU's model resets them so too) */
    PRESCALER = 9;              /* 16 MHz / 2^9: 32 us per count, 2.09 s in 16 bits (QEMU resets it to 0, the part to 4) */
    /* SHORTS: none, its reset value: the count runs on and wraps (every 2.1 s), and COMPARE[0] comes again
     * until the next start; main_unit.c's expiry of a sample no longer open closes nothing */
    INTENSET = 1u << 16;        /* COMPARE[0] on the interrupt line (the NVIC enables it only where WFI sleeps: timer.h) */
}

void deadline_start(uint32_t us)
{
    TASKS_CLEAR = 1;
    EVENTS_COMPARE0 = 0;
    NVIC_ICPR = 1u << DEADLINE_IRQ;
    CC0 = us >> 5;              /* 32 us per count (us < 2^21, timer.h) */
    TASKS_START = 1;
}

int deadline_take(void)
{
    if (!EVENTS_COMPARE0) {
        return 0;
    }
    EVENTS_COMPARE0 = 0;
    NVIC_ICPR = 1u << DEADLINE_IRQ;
    return 1;
}
