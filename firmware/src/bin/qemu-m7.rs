//! The board program on QEMU `mps2-an500` (Cortex-M7).
//!
//! Runs [`orbpose_firmware::program::run`]: the smoke network, then the VIPE
//! pipeline on the build-time fixture (`vipe=absent` without one), counting
//! the instructions of each with SysTick; prints the report (`checksum=0x...`,
//! `instructions=N`, `vipe.*=...`) over semihosting and exits with status 0
//! on success, 1 on any error, fault or panic.
//!
//! The pipeline's buffers (arena, fused images, orientation scratch, about
//! 370 KB) are statics in `.bss` ([`orbpose_firmware::vipe::take_static_buffers`]); the blobs and the frame pair are in flash.
//!
//! ```text
//! cargo run -p orbpose-firmware --bin qemu-m7 --features qemu-m7 \
//!     --target thumbv7em-none-eabihf --release
//! ```
//!
//! (the runner in `.cargo/config.toml` supplies QEMU's flags, among them
//! `-icount shift=0` and semihosting). On any other target this bin is a stub
//! that says so.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing, clippy::todo)]

#[cfg(all(target_os = "none", not(target_arch = "arm")))]
compile_error!("qemu-m7 is firmware for thumbv7em-none-eabihf");

#[cfg(all(target_os = "none", target_arch = "arm"))]
mod board {
    use core::fmt::Write;
    use core::panic::PanicInfo;

    use cortex_m_rt::{ExceptionFrame, entry, exception};
    use orbpose_firmware::boards::mps2_an500::{self, Console, InstructionCounter};
    use orbpose_firmware::{flight, implicit, program, stack};

    #[entry]
    fn main() -> ! {
        let (bottom, top) = mps2_an500::stack_region();
        // SAFETY: the linker script's stack region, painted below this
        // frame before anything else runs.
        unsafe { stack::paint(bottom, top) };
        let Some(peripherals) = cortex_m::Peripherals::take() else {
            let _ = writeln!(Console::stderr(), "error=core peripherals already taken");
            mps2_an500::exit(false);
        };
        let counter = InstructionCounter::start(peripherals.SYST);
        let pass = program::run(
            &mut Console::stdout(),
            mps2_an500::BOARD,
            flight::take_static_buffers(),
            implicit::take_static_buffers(),
            || counter.instructions(),
        );
        // SAFETY: the region `paint` painted, readable RAM.
        let used = unsafe { stack::high_water(bottom, top) };
        let _ = writeln!(Console::stdout(), "stack_bytes_max={used}");
        mps2_an500::exit(pass);
    }

    #[exception]
    fn SysTick() {
        mps2_an500::on_systick();
    }

    #[exception]
    unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
        let _ = writeln!(Console::stderr(), "error=hard fault at pc={:#010x}", frame.pc());
        mps2_an500::exit(false);
    }

    #[exception]
    unsafe fn DefaultHandler(irqn: i16) {
        let _ = writeln!(Console::stderr(), "error=unexpected exception {irqn}");
        mps2_an500::exit(false);
    }

    #[panic_handler]
    fn panic(info: &PanicInfo<'_>) -> ! {
        let _ = writeln!(Console::stderr(), "error=panic: {info}");
        mps2_an500::exit(false);
    }
}

/// Host stub: this bin only means something on the board.
#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("qemu-m7 is firmware: build it with --target thumbv7em-none-eabihf and run it under QEMU");
    std::process::exit(2);
}
