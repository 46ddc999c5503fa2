//! The loop's clock: the DWT cycle counter (CYCCNT) at the core clock,
//! extended to 64 bits.
//!
//! CYCCNT wraps every 2³² cycles (8.9 s at 480 MHz). [`Cycles::now`] is
//! called many times a second (every capture poll, every phase of a
//! frame), so counting the wraps it sees between two reads extends it
//! without an interrupt: a read that is smaller than the last one means
//! one wrap. A gap of more than 8.9 s between two reads would lose one;
//! the frame loop never has one (a frame takes about 2 s), and the
//! capture timeouts only use the low 32 bits anyway.

use core::cell::Cell;

use cortex_m::peripheral::{DCB, DWT};

/// The 64-bit cycle count.
pub struct Cycles {
    _dwt: DWT,
    last: Cell<u32>,
    high: Cell<u32>,
}

impl Cycles {
    /// Enables trace and the cycle counter. Takes the DWT so nothing else
    /// resets it.
    #[must_use]
    pub fn start(mut dcb: DCB, mut dwt: DWT) -> Self {
        dcb.enable_trace();
        // The M7's DWT is locked after reset until its lock access register
        // is written.
        DWT::unlock();
        dwt.set_cycle_count(0);
        dwt.enable_cycle_counter();
        Self { _dwt: dwt, last: Cell::new(0), high: Cell::new(0) }
    }

    /// Core cycles since [`Self::start`].
    #[must_use]
    pub fn now(&self) -> u64 {
        let low = DWT::cycle_count();
        if low < self.last.get() {
            self.high.set(self.high.get().wrapping_add(1));
        }
        self.last.set(low);
        (u64::from(self.high.get()) << 32) | u64::from(low)
    }
}
