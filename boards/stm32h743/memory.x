/* STM32H743VIT6 (WeAct MiniSTM32H743): where everything lives.
 *
 *   FLASH    0x0800_0000  2 MiB    vector table, code, constants, the
 *                                  shipped weights (zero-copy), .data's image
 *   DTCM     0x2000_0000  128 KiB  the stack, alone: cortex-m-rt's
 *                                  _stack_start at its top; an overflow runs
 *                                  off its bottom into unmapped space and
 *                                  faults instead of corrupting data. DMA1/2
 *                                  cannot reach DTCM, and nothing here needs
 *                                  them to.
 *   RAM      0x2400_0000  512 KiB  AXI SRAM (D1): .data, .bss and .axisram,
 *                                  the networks' arena, the grid images, the
 *                                  orientation scratch and the VoSPI
 *                                  reassembler.
 *   SRAM123  0x3000_0000  288 KiB  SRAM1 + SRAM2 + SRAM3 (D2, contiguous):
 *                                  .sram123, the DMA buffers (2 visible frames,
 *                                  2 IR segments). The MPU maps this range
 *                                  non-cacheable (src/mpu.rs), so what DCMI
 *                                  and SPI write is what the CPU reads.
 *
 * ITCM (0x0000_0000, 64 KiB), SRAM4 (0x3800_0000, 64 KiB) and the backup
 * SRAM are not used.
 *
 * cortex-m-rt's link.x includes this file; `.axisram` and `.sram123` are
 * NOLOAD (not zeroed, not copied): src/placed.rs initialises each buffer
 * before it hands out the only reference to it. */
MEMORY
{
  FLASH   : ORIGIN = 0x08000000, LENGTH = 2M
  DTCM    : ORIGIN = 0x20000000, LENGTH = 128K
  RAM     : ORIGIN = 0x24000000, LENGTH = 512K
  SRAM123 : ORIGIN = 0x30000000, LENGTH = 288K
}

/* The stack fills DTCM, top down. */
_stack_start = ORIGIN(DTCM) + LENGTH(DTCM);
_stack_end = ORIGIN(DTCM);

SECTIONS
{
  .axisram (NOLOAD) : ALIGN(32)
  {
    __saxisram = .;
    *(.axisram .axisram.*);
    . = ALIGN(32);
    __eaxisram = .;
  } > RAM

  .sram123 (NOLOAD) : ALIGN(32)
  {
    __ssram123 = .;
    *(.sram123 .sram123.*);
    . = ALIGN(32);
    __esram123 = .;
  } > SRAM123
} INSERT AFTER .uninit;

/* Referenced by src/main.rs, so that a build that picked up another
 * memory.x (one without these regions) fails to link. */
__orbpose_stm32h743_layout = ORIGIN(SRAM123);
