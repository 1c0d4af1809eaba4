/* QEMU's mps2-an500 (Cortex-M7), `info mtree`: ZBT SSRAM1 4 MiB at 0 (our flash: vector
   table, code, constants), ZBT SSRAM2/3 4 MiB at 0x20000000 (statics and the stack),
   PSRAM 16 MiB at 0x60000000 (the golden files, which stand in for a camera, and the
   work arena of the model's buffers). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
  PSRAM : ORIGIN = 0x60000000, LENGTH = 16M
}

SECTIONS
{
  /* The golden files (weights, inputs, manifests' bytes), loaded by QEMU with the ELF. */
  .golden : ALIGN(8)
  {
    KEEP(*(.golden .golden.*));
  } > PSRAM

  /* The rest of PSRAM: the work arena (scratch, stream memory, frames, outputs). */
  .arena (NOLOAD) : ALIGN(8)
  {
    __sarena = .;
  } > PSRAM
} INSERT AFTER .uninit;

__earena = ORIGIN(PSRAM) + LENGTH(PSRAM);

/* Inserted after `.uninit`, the sections above would move the location counter that
   cortex-m-rt uses for these two into PSRAM: they end the statics in RAM instead. (After
   `.bss` they would be zeroed at reset, golden files included.) */
__sheap = __euninit;
_stack_end = __euninit;
