/*
 * timer.c - nRF51 TIMER0 at 0x40008000 (nRF51 Series Reference Manual, chapter 20) as the deadline.
 */
#include "timer.h"

#define TIMER0 0x40008000u
#define REG(off) (*(volatile uint32_t *)(TIMER0 + (off)))
#define TASKS_START REG(0x000)
#define TASKS_STOP REG(0x004)
#define TASKS_CLEAR REG(0x00C)
#define EVENTS_COMPARE0 REG(0x140)
#define SHORTS REG(0x200)
#define INTENSET REG(0x304)
#define MODE REG(0x504)
#define BITMODE REG(0x508)
#define PRESCALER REG(0x510)
#define CC0 REG(0x540)
#define TIMER0_IRQ 8u
#define NVIC_ISER (*(volatile uint32_t *)0xE000E100u)
#define NVIC_ICPR (*(volatile uint32_t *)0xE000E280u)

void deadline_init(void)
{
    /* MODE: timer, its reset value (nRF51 RM 20.7; QEMU's model resets it so too) */
    BITMODE = 3;                /* 32 bits */
    PRESCALER = 4;              /* 16 MHz / 2^4: 1 us per count */
    SHORTS = 1u << 8;           /* COMPARE[0] -> STOP: one shot */
    INTENSET = 1u << 16;        /* COMPARE[0]: wakes WFI */
    NVIC_ISER = 1u << TIMER0_IRQ;
}

void deadline_stop(void)
{
    TASKS_STOP = 1;
    EVENTS_COMPARE0 = 0;
    NVIC_ICPR = 1u << TIMER0_IRQ;
}

void deadline_start(uint32_t us)
{
    TASKS_CLEAR = 1;
    EVENTS_COMPARE0 = 0;
    NVIC_ICPR = 1u << TIMER0_IRQ;
    CC0 = us;
    TASKS_START = 1;
}

int deadline_passed(void)
{
    return EVENTS_COMPARE0 != 0;
}
