//! QEMU `mps2-an500`: an Arm MPS2 FPGA image with a Cortex-M7.
//!
//! - Memory (`memory/mps2-an500.x`): 4 MiB at `0x0` used as flash, 4 MiB of
//!   RAM at `0x2000_0000`.
//! - Output and exit go through Arm semihosting, so QEMU must run with
//!   `-semihosting-config enable=on,target=native` (without it the first
//!   semihosting call never returns: always run under `timeout`).
//! - Instructions are counted with SysTick. The DWT cycle counter reads 0
//!   under QEMU, but with `-icount shift=0` every instruction advances virtual
//!   time by exactly 1 ns, and SysTick on the 25 MHz core clock then ticks
//!   once every [`INSTRUCTIONS_PER_TICK`] instructions.

use core::fmt;
use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::{SCB, SYST};
use cortex_m_semihosting::{debug, hio};

/// Name printed in the report.
pub const BOARD: &str = "mps2-an500";

/// Core (and SysTick) clock of the image: 25 MHz.
pub const CORE_CLOCK_HZ: u64 = 25_000_000;

/// Instructions per SysTick tick under `-icount shift=0`: 10^9 instructions
/// per virtual second over 25 MHz.
pub const INSTRUCTIONS_PER_TICK: u64 = 1_000_000_000 / CORE_CLOCK_HZ;

/// SysTick reload: the full 24-bit range, one wrap every 2^24 ticks.
const RELOAD: u32 = 0x00FF_FFFF;

/// Ticks in one SysTick period.
const PERIOD: u64 = RELOAD as u64 + 1;

/// SysTick wraps since [`InstructionCounter::start`], counted by
/// [`on_systick`].
static WRAPS: AtomicU32 = AtomicU32::new(0);

/// Must be called from the `SysTick` exception handler: counts one wrap of
/// the 24-bit counter.
pub fn on_systick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// A free-running instruction counter built on SysTick and [`on_systick`].
///
/// The count is correct for any length: [`on_systick`] counts the wraps of
/// the 24-bit down-counter, and a read combines the wrap count with the
/// counter consistently, even when a wrap is pending but not yet handled.
pub struct InstructionCounter {
    _syst: SYST,
}

impl InstructionCounter {
    /// Starts SysTick on the core clock with the full reload and its
    /// exception enabled. Takes the peripheral so nothing else reprograms it.
    #[must_use]
    pub fn start(mut syst: SYST) -> Self {
        syst.disable_counter();
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_interrupt();
        syst.enable_counter();
        // The cleared counter reads 0 until its first tick loads the reload
        // value; only from then on does the count below hold. A tick is 40
        // instructions, so this loop ends after a few iterations.
        for _ in 0..1024 {
            if SYST::get_current() != 0 {
                break;
            }
        }
        WRAPS.store(0, Ordering::Relaxed);
        Self { _syst: syst }
    }

    /// SysTick ticks since an arbitrary origin (only differences mean
    /// anything).
    #[must_use]
    pub fn ticks(&self) -> u64 {
        cortex_m::interrupt::free(|_| {
            let mut wraps = WRAPS.load(Ordering::Relaxed);
            let mut current = SYST::get_current();
            // A wrap that happened before this check is pending but not yet
            // counted (interrupts are masked here): count it, and re-read the
            // counter, which then certainly shows the value after that wrap.
            if SCB::is_pendst_pending() {
                wraps = wraps.wrapping_add(1);
                current = SYST::get_current();
            }
            // The counter runs RELOAD, ..., 1, 0, RELOAD, ...: one period is
            // RELOAD + 1 ticks, and the wrap (exception) comes as it reaches
            // 0, one tick before the reload. So at 0 the wrap is already
            // counted but the period is not over yet.
            let in_period = u64::from(RELOAD.saturating_sub(current));
            let periods = if current == 0 { u64::from(wraps).saturating_sub(1) } else { u64::from(wraps) };
            periods * PERIOD + in_period
        })
    }

    /// Instructions since an arbitrary origin, to [`INSTRUCTIONS_PER_TICK`]
    /// resolution.
    #[must_use]
    pub fn instructions(&self) -> u64 {
        self.ticks() * INSTRUCTIONS_PER_TICK
    }
}

/// Semihosting standard output, if the host provides it.
pub struct Console {
    stream: Option<hio::HostStream>,
}

impl Console {
    /// Opens semihosting stdout.
    #[must_use]
    pub fn stdout() -> Self {
        Self { stream: hio::hstdout().ok() }
    }

    /// Opens semihosting stderr.
    #[must_use]
    pub fn stderr() -> Self {
        Self { stream: hio::hstderr().ok() }
    }
}

impl fmt::Write for Console {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        match &mut self.stream {
            Some(stream) => stream.write_all(s.as_bytes()).map_err(|()| fmt::Error),
            None => Err(fmt::Error),
        }
    }
}

/// Ends the QEMU run: exit status 0 when `success`, 1 otherwise.
pub fn exit(success: bool) -> ! {
    debug::exit(if success { debug::EXIT_SUCCESS } else { debug::EXIT_FAILURE });
    // Only reached if the host ignored the exit request.
    loop {
        cortex_m::asm::wfi();
    }
}

unsafe extern "C" {
    /// Bottom of the stack (cortex-m-rt's linker script: the end of
    /// `.bss`/`.uninit`).
    static mut _stack_end: u32;
    /// Top of the stack (the end of RAM).
    static mut _stack_start: u32;
}

/// The stack region `[bottom, top)` from cortex-m-rt's linker symbols.
#[must_use]
pub fn stack_region() -> (*mut u32, *mut u32) {
    (core::ptr::addr_of_mut!(_stack_end), core::ptr::addr_of_mut!(_stack_start))
}
