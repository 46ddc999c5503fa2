//! The board program on QEMU `virt` (RV32).
//!
//! Runs [`orbpose_firmware::program::run`]: the smoke network, then the VIPE
//! pipeline on the build-time fixture (`vipe=absent` without one), counting
//! the instructions of each with `minstret`; prints the report
//! (`checksum=0x...`, `instructions=N`, `vipe.*=...`) on the UART and exits
//! through the SiFive test device with status 0 on success, nonzero on any
//! error, trap or panic.
//!
//! The pipeline's buffers (arena, fused images, orientation scratch, about
//! 370 KB) are statics in `.bss` ([`orbpose_firmware::vipe::take_static_buffers`]); the blobs and the frame pair are read-only
//! data. On `virt` everything lives in the one RAM region.
//!
//! ```text
//! cargo run -p orbpose-firmware --bin qemu-rv32 --features qemu-rv32 \
//!     --target riscv32imac-unknown-none-elf --release
//! ```
//!
//! (the runner in `.cargo/config.toml` supplies QEMU's flags, among them
//! `-bios none` and `-icount shift=0`). On any other target this bin is a
//! stub that says so.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing, clippy::todo)]

#[cfg(all(target_os = "none", not(target_arch = "riscv32")))]
compile_error!("qemu-rv32 is firmware for riscv32imac-unknown-none-elf");

#[cfg(all(target_os = "none", target_arch = "riscv32"))]
mod board {
    use core::fmt::Write;
    use core::panic::PanicInfo;

    use orbpose_firmware::boards::qemu_virt::{self, Uart};
    use orbpose_firmware::{flight, implicit, program, stack};
    use riscv::register::{mcause, mepc, mtval};

    /// Exit status of a failed smoke or VIPE run.
    const EXIT_RUN_FAILED: u16 = 1;
    /// Exit status after an unexpected trap.
    const EXIT_TRAP: u16 = 2;
    /// Exit status after a panic.
    const EXIT_PANIC: u16 = 3;

    #[riscv_rt::entry]
    fn main() -> ! {
        let (bottom, top) = qemu_virt::stack_region();
        // SAFETY: the linker script's stack region, painted below this
        // frame before anything else runs.
        unsafe { stack::paint(bottom, top) };
        let pass = program::run(
            &mut Uart,
            qemu_virt::BOARD,
            flight::take_static_buffers(),
            implicit::take_static_buffers(),
            qemu_virt::instructions_retired,
        );
        // SAFETY: the region `paint` painted, readable RAM.
        let used = unsafe { stack::high_water(bottom, top) };
        let _ = writeln!(Uart, "stack_bytes_max={used}");
        qemu_virt::exit(if pass { 0 } else { EXIT_RUN_FAILED });
    }

    /// Any exception (riscv-rt's default would spin forever).
    #[unsafe(export_name = "ExceptionHandler")]
    fn exception_handler(_frame: &riscv_rt::TrapFrame) -> ! {
        let _ = writeln!(
            Uart,
            "error=exception mcause={:#x} mepc={:#010x} mtval={:#x}",
            mcause::read().bits(),
            mepc::read(),
            mtval::read()
        );
        qemu_virt::exit(EXIT_TRAP);
    }

    /// Any interrupt: none is enabled, so any is a fault.
    #[unsafe(export_name = "DefaultHandler")]
    fn default_handler() -> ! {
        let _ = writeln!(Uart, "error=unexpected interrupt mcause={:#x}", mcause::read().bits());
        qemu_virt::exit(EXIT_TRAP);
    }

    #[panic_handler]
    fn panic(info: &PanicInfo<'_>) -> ! {
        let _ = writeln!(Uart, "error=panic: {info}");
        qemu_virt::exit(EXIT_PANIC);
    }
}

/// Host stub: this bin only means something on the board.
#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("qemu-rv32 is firmware: build it with --target riscv32imac-unknown-none-elf and run it under QEMU");
    std::process::exit(2);
}
