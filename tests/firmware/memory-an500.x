/* Memory of the yopo firmware image on QEMU's MPS2 AN500 (Cortex-M7).
 *
 * The regions are the project's budgets, not the board's sizes, so the linker itself fails a
 * build that does not fit (see docs/INTEGRATION.md):
 *
 * FLASH  1 MiB at 0x0000_0000: vector table, code, read-only data, the model blob, .data's
 *        load image. The board has 4 MiB of SSRAM here; an STM32H743 has 2 MiB of flash.
 * RAM    512 KiB at 0x2000_0000: .data, .bss (the planner arena), .uninit and the stack (from
 *        the top down to the end of .uninit). An STM32H743 has 512 KiB of AXI SRAM.
 * GOLDEN 2 MiB at 0x0020_0000: the golden test inputs and expected plans. Test fixtures, not
 *        part of the product: they live beyond the flash budget, in the board's SSRAM1.
 * FRAME  4 MiB at 0x6000_0000, the board's PSRAM: the buffer a large camera frame (848 x 480
 *        16UC1 is 814 080 bytes) is expanded into, as a camera interface would receive it into
 *        external SDRAM on an STM32H7 board: a frame that size does not fit beside the arena
 *        in the H743's internal SRAM. Outside the RAM budget, not zeroed at start.
 */
MEMORY
{
  FLASH  : ORIGIN = 0x00000000, LENGTH = 1M
  GOLDEN : ORIGIN = 0x00200000, LENGTH = 2M
  RAM    : ORIGIN = 0x20000000, LENGTH = 512K
  FRAME  : ORIGIN = 0x60000000, LENGTH = 4M
}

SECTIONS
{
  .golden : ALIGN(4)
  {
    KEEP(*(.golden .golden.*));
    . = ALIGN(4);
  } > GOLDEN

  .frame (NOLOAD) : ALIGN(4)
  {
    KEEP(*(.frame .frame.*));
    . = ALIGN(4);
  } > FRAME
} INSERT AFTER .rodata;
