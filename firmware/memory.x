/* QEMU mps2-an386 (ARM AN386: Cortex-M4 with FPU). Code runs from ZBT SSRAM1 (4 MB at 0, where
   QEMU loads the ELF), data and stack in ZBT SSRAM2/3 (4 MB at 0x2000_0000), and the image
   buffers (the lander's frame scratch and the mass memory) in the 16 MB PSRAM at 0x2100_0000. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
  PSRAM : ORIGIN = 0x21000000, LENGTH = 16M
}

/* Statics marked #[link_section = ".psram"]: not loaded, not zeroed (the code never reads a
   byte of them it has not written). */
SECTIONS
{
  .psram (NOLOAD) : ALIGN(4)
  {
    *(.psram .psram.*);
  } > PSRAM
} INSERT AFTER .uninit;

/* The stack grows down from the top of RAM to the end of the statics (cortex-m-rt would take
   the location after the last section, which the .psram section above moves into the PSRAM). */
_stack_end = ALIGN(__euninit, 4);
