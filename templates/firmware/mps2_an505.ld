/* Linker script for qemu -M mps2-an505 (Cortex-M33 with TrustZone, single-precision FPU), running
 * in the secure state it resets into: code in SSRAM1 through its secure alias at 0x10000000 (the
 * reset vector table's address), data and stack in SSRAM2/3 through theirs at 0x38000000. */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x10000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x38000000, LENGTH = 2M
}
ENTRY(Reset_Handler)
_estack = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
  .text :
  {
    *(.text*)
    *(.rodata*)
    KEEP(*(.init)) KEEP(*(.fini))
    . = ALIGN(4);
  } > FLASH
  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
  .ARM.exidx : { __exidx_start = .; *(.ARM.exidx* .gnu.linkonce.armexidx.*) __exidx_end = .; } > FLASH
  .init_array : { __init_array_start = .; KEEP(*(.init_array*)) __init_array_end = .; } > FLASH
  .fini_array : { __fini_array_start = .; KEEP(*(.fini_array*)) __fini_array_end = .; } > FLASH
  _sidata = LOADADDR(.data);
  .data : { _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT> FLASH
  .bss (NOLOAD) :
  {
    _sbss = .; __bss_start__ = .;
    *(.bss*) *(COMMON)
    . = ALIGN(4);
    _ebss = .; __bss_end__ = .;
  } > RAM
  . = ALIGN(8);
  end = .; _end = .; __end__ = .;
}
