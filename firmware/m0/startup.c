/*
 * startup.c - Cortex-M0 vector table and reset: zero .bss, call main.
 * No interrupt is enabled: the unit polls its peripherals. The images have no initialised
 * data (every static starts at zero or is const): the linker script fails a link that has
 * any (.data), so there is nothing to copy from flash.
 */
#include <stdint.h>

extern uint32_t _sbss, _ebss, _estack;
extern int main(void);

void Reset_Handler(void);
void Default_Handler(void);

void Default_Handler(void)
{
    for (;;) {
    }
}

void Reset_Handler(void)
{
    uint32_t *dst;

    for (dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0;
    }
    (void)main();
    for (;;) {
    }
}

/* the 16 system entries of ARMv6-M; the nRF51's peripheral interrupts stay unused */
__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(uintptr_t)&_estack,
    Reset_Handler,
    Default_Handler,    /* NMI */
    Default_Handler,    /* HardFault */
    0, 0, 0, 0, 0, 0, 0,
    Default_Handler,    /* SVCall */
    0, 0,
    Default_Handler,    /* PendSV */
    Default_Handler,    /* SysTick */
};
