/* QEMU's mps2-an386 (Cortex-M4 with FPU): code memory at 0, SRAM at 0x2000_0000. The lengths
   are QEMU's generous ones; the sizes this crate reports do not depend on them. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM : ORIGIN = 0x20000000, LENGTH = 4M
}
