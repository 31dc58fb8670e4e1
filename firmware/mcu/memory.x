/* The board's memory map for cortex-m-rt: QEMU's mps2-an386 (Cortex-M4 with FPU), code memory
   at 0 and SRAM at 0x2000_0000 (QEMU's generous lengths; the footprint the bench reports does
   not depend on them). A board port gives its own: an STM32F405 has 1 MiB of flash at
   0x0800_0000 and 128 KiB of SRAM at 0x2000_0000. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM : ORIGIN = 0x20000000, LENGTH = 4M
}
