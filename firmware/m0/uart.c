/*
 * uart.c - nRF51 UART0 at 0x40002000 (nRF51 Series Reference Manual, chapter 29).
 */
#include "uart.h"

#include "timer.h"

#define UART0 0x40002000u
#define REG(off) (*(volatile uint32_t *)(UART0 + (off)))
#define STARTRX REG(0x000)
#define STARTTX REG(0x008)
#define RXDRDY REG(0x108)
#define TXDRDY REG(0x11C)
#define INTENSET REG(0x304)
#define ENABLE REG(0x500)
#define PSELTXD REG(0x50C)
#define PSELRXD REG(0x514)
#define RXD REG(0x518)
#define TXD REG(0x51C)
#define BAUDRATE REG(0x524)
#define UART0_IRQ 2u                                   /* the nRF51's UART0 interrupt number */
#define NVIC_ISER (*(volatile uint32_t *)0xE000E100u)
#define NVIC_ICPR (*(volatile uint32_t *)0xE000E280u)

static uint8_t tx_busy;

void uart_init(void)
{
    PSELTXD = 24;               /* the micro:bit's USB-serial pins */
    PSELRXD = 25;
    BAUDRATE = 0x01D7E000u;     /* 115200 baud */
    ENABLE = 4;
    STARTTX = 1;
    STARTRX = 1;
    tx_busy = 0;
}

void uart_wait_init(void)
{
    __asm volatile ("cpsid i" ::: "memory");        /* taken by no handler: it only wakes WFI */
    INTENSET = 1u << 2;                              /* RXDRDY */
    NVIC_ISER = 1u << UART0_IRQ | 1u << DEADLINE_IRQ;   /* a byte or the deadline wakes WFI (timer.h) */
}

void uart_wait(void)
{
    NVIC_ICPR = 1u << UART0_IRQ;                     /* a byte after this sets it again */
    if (!RXDRDY) {
        __asm volatile ("wfi" ::: "memory");
    }
}

int uart_poll(uint8_t *b)
{
    if (!RXDRDY) {
        return 0;
    }
    RXDRDY = 0;                 /* clear first: reading RXD raises it again while bytes remain */
    *b = (uint8_t)RXD;
    return 1;
}

void uart_put(uint8_t b)
{
    if (tx_busy) {
        while (!TXDRDY) {
        }
    }
    TXDRDY = 0;
    TXD = b;
    tx_busy = 1;
}

void uart_flush(void)
{
    if (tx_busy) {
        while (!TXDRDY) {
        }
    }
}
