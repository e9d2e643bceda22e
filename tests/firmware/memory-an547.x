/* Memory of the golden image on QEMU's MPS3 AN547 (Cortex-M55), the second core the golden
 * plans are checked on (`tests/firmware/run-qemu.sh`, portable kernels).
 *
 * The AN547 has 512 KiB of ITCM at 0x0000_0000, where the core fetches its vector table, and
 * 2 MiB of SRAM at 0x0100_0000. The image does not fit the ITCM, so FLASH spans both and
 * `_stext` puts the code and read-only data (the model blob with them) in the SRAM: only the
 * vector table is loaded into the ITCM. No budget is checked on this board: the Cortex-M7
 * image's memory.x holds the budgets.
 *
 * RAM    512 KiB of DTCM at 0x2000_0000, as the M7 image's RAM budget.
 * GOLDEN 2 MiB and FRAME 4 MiB in the board's DDR at 0x6000_0000: test fixtures and the large
 *        camera frame buffer, as on the M7 image.
 */
MEMORY
{
  FLASH  : ORIGIN = 0x00000000, LENGTH = 0x01200000
  RAM    : ORIGIN = 0x20000000, LENGTH = 512K
  GOLDEN : ORIGIN = 0x60000000, LENGTH = 2M
  FRAME  : ORIGIN = 0x60200000, LENGTH = 4M
}

_stext = 0x01000000;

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
