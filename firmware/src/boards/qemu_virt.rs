//! QEMU `virt` (RV32), run with `-bios none`.
//!
//! - Memory (`memory/qemu-virt-rv32.x`): DRAM at `0x8000_0000`, where QEMU
//!   starts executing without firmware.
//! - Output goes to the NS16550A UART at [`UART0`] (with `-nographic` it is
//!   QEMU's stdout); exit through the SiFive test device at
//!   [`TEST_DEVICE`].
//! - Instructions are counted by `minstret`, which QEMU keeps exact under
//!   `-icount shift=0` (without `-icount` it follows host time).

use core::fmt;
use core::ptr;

/// Name printed in the report.
pub const BOARD: &str = "virt-rv32";

/// Base address of the NS16550A UART.
pub const UART0: usize = 0x1000_0000;

/// Base address of the SiFive test (finisher) device.
pub const TEST_DEVICE: usize = 0x0010_0000;

/// NS16550A line status register offset and its "transmit holding register
/// empty" bit.
const UART_LSR: usize = 5;
const LSR_THR_EMPTY: u8 = 1 << 5;

/// SiFive test device commands: pass, and fail with the code in the upper
/// 16 bits.
const FINISHER_PASS: u32 = 0x5555;
const FINISHER_FAIL: u32 = 0x3333;

/// Instructions retired since reset (`minstret`/`minstreth`, read as one
/// consistent 64-bit value).
#[must_use]
pub fn instructions_retired() -> u64 {
    riscv::register::minstret::read64()
}

/// The UART as a text sink (`\n` becomes `\r\n`).
pub struct Uart;

impl Uart {
    fn write_byte(byte: u8) {
        let base = UART0 as *mut u8;
        // SAFETY: `UART0` is the NS16550A's MMIO block on QEMU virt; its LSR
        // and THR are byte registers, and volatile byte accesses to them have
        // no effect beyond the UART.
        unsafe {
            while ptr::read_volatile(base.wrapping_add(UART_LSR)) & LSR_THR_EMPTY == 0 {}
            ptr::write_volatile(base, byte);
        }
    }
}

impl fmt::Write for Uart {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        for byte in s.bytes() {
            if byte == b'\n' {
                Self::write_byte(b'\r');
            }
            Self::write_byte(byte);
        }
        Ok(())
    }
}

/// Ends the QEMU run with exit status `code` (0: pass).
pub fn exit(code: u16) -> ! {
    let command = if code == 0 { FINISHER_PASS } else { (u32::from(code) << 16) | FINISHER_FAIL };
    // SAFETY: `TEST_DEVICE` is the SiFive test device's 32-bit MMIO register
    // on QEMU virt; writing a finisher command only stops the machine.
    unsafe { ptr::write_volatile(TEST_DEVICE as *mut u32, command) };
    // Only reached if the device ignored the command.
    loop {
        riscv::asm::wfi();
    }
}

unsafe extern "C" {
    /// Bottom of the stack (riscv-rt's linker script: the start of `.stack`).
    static mut __estack: u32;
    /// Top of the stack.
    static mut _stack_start: u32;
}

/// The stack region `[bottom, top)` from riscv-rt's linker symbols.
#[must_use]
pub fn stack_region() -> (*mut u32, *mut u32) {
    (core::ptr::addr_of_mut!(__estack), core::ptr::addr_of_mut!(_stack_start))
}
