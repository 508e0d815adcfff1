/*
 * startup.c - Cortex-M0 vector table and reset: zero .bss, call main.
 * No interrupt is taken: the unit polls its peripherals (the ones enabled only wake WFI). The images have no initialised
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

/*
 * The vector table: the four entries this code can make the core read. An ARMv6-M core fetches a vector
 * only on that exception's entry, and the others never enter: words 4..10 and 12..13 are reserved, SVCall
 * needs an SVC instruction (there is none), PendSV a write to ICSR (none), SysTick a started SysTick
 * (never). A peripheral interrupt (16 + n) had no entry in the 16-word table either: the ones enabled
 * only wake WFI, with PRIMASK set by the link that sleeps (uart.c). So the table ends after HardFault
 * and the code follows it at 0x10.
 */
__attribute__((section(".vectors"), used)) static void (*const vectors[4])(void) = {
    (void (*)(void))(uintptr_t)&_estack,
    Reset_Handler,
    Default_Handler,    /* NMI */
    Default_Handler,    /* HardFault */
};
