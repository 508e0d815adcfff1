/* nRF51822 (QEMU's microbit): 256 KiB flash at 0, 16 KiB RAM at 0x20000000.
 * The unit's budget (4 KiB flash, 1 KiB RAM) is checked by `make size`, not here. */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 256K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 16K
}

ENTRY(Reset_Handler)

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    _sidata = LOADADDR(.data);
    .data :
    {
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH
    ASSERT(SIZEOF(.data) == 0, "initialised data: startup.c copies none (start the variable at zero)")

    .bss (NOLOAD) :
    {
        _sbss = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM

    _estack = ORIGIN(RAM) + LENGTH(RAM);    /* the stack grows down from the top of RAM */

    /DISCARD/ : { *(.comment) *(.ARM.attributes) }
}
