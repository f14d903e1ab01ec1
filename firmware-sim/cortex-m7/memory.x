/* QEMU mps2-an500 (ARM AN500, Cortex-M7): ZBT SSRAM1, 4 MiB at 0x0, holds
   the code, the flash image and the frames; ZBT SSRAM2&3, 4 MiB at
   0x20000000, the statics (the arena among them) and the stack. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
