//! The IR camera link: a Lepton 3.5's VoSPI on SPI2 + one DMA1 stream, a
//! [`FrameDma`] that moves one segment (60 packets of 164 bytes) per
//! transfer.
//!
//! The Lepton raises its GPIO3 (set to VSYNC over the CCI at boot) once a
//! segment is ready to be read. [`start`](FrameDma::start) arms: it clears
//! any stale VSYNC edge and waits. [`poll`](FrameDma::poll) sees the next
//! rising edge latched by EXTI (the line's interrupt is unmasked in EXTI so
//! the edge latches, but disabled in the NVIC: nothing runs on it), then
//! asserts CS, arms the stream for the segment's bytes and starts SPI2 as a
//! simplex-receive master for exactly that many bytes (TSIZE). It reports:
//!
//! | source | event |
//! |---|---|
//! | before the VSYNC edge | `Idle` |
//! | DMA TEIF (bus error), SPI MODF | [`DmaFault::Transfer`] |
//! | SPI OVR (the DMA did not keep up), DMA DMEIF | [`DmaFault::FifoOverrun`] |
//! | SPI EOT and DMA TCIF (all bytes in memory) | [`DmaEvent::FrameEnd`] |
//! | otherwise | `Receiving` with the bytes NDTR says were written |
//!
//! and ends every transfer with SPI2 disabled and CS released.
//!
//! **Cache:** as for [`crate::dcmi`], the segment buffers live in
//! non-cacheable SRAM1–3 ([`NonCacheable`]); a buffer elsewhere is refused.

use orbpose_core::camera::{DmaEvent, DmaFault, FrameDma};
use stm32h7xx_hal::gpio::{ExtiPin, Input, Output, Pin, PushPull};
use stm32h7xx_hal::pac;

use crate::dma::Stream;
use crate::mpu::NonCacheable;

/// SPI_CR1 bits.
mod cr1 {
    pub const SPE: u32 = 1 << 0;
    pub const CSTART: u32 = 1 << 9;
    pub const CSUSP: u32 = 1 << 10;
    /// Internal SS high (software slave management, master).
    pub const SSI: u32 = 1 << 12;
}

/// SPI_SR / SPI_IFCR bits.
mod sr {
    pub const EOT: u32 = 1 << 3;
    pub const TXTF: u32 = 1 << 4;
    pub const OVR: u32 = 1 << 6;
    pub const MODF: u32 = 1 << 9;
    pub const SUSP: u32 = 1 << 11;
    /// Every write-1-to-clear flag of SPI_IFCR.
    pub const CLEAR_ALL: u32 = 0xFF8;
}

/// Polls of SUSP when suspending a transfer.
const SUSPEND_POLLS: u32 = 10_000;

/// The SPI clock divider: the SPI123 kernel clock over 8 (20 MHz from the
/// 160 MHz `pll1_q_ck`, the Lepton's maximum).
const MBR_DIV8: u32 = 0b010;

/// The Lepton's chip select (active low).
pub type ChipSelect = Pin<'B', 12, Output<PushPull>>;
/// The Lepton's GPIO3, VSYNC.
pub type Vsync = Pin<'D', 8, Input>;

#[derive(Debug, Clone, Copy)]
enum State {
    Stopped,
    /// Waiting for the VSYNC edge.
    Armed {
        ptr: *mut u8,
        len: usize,
    },
    Receiving,
    Ended(DmaEvent),
}

/// SPI2 with its DMA stream, CS and VSYNC.
pub struct LeptonSpiDma {
    spi: pac::SPI2,
    stream: Stream,
    cs: ChipSelect,
    vsync: Vsync,
    region: NonCacheable,
    /// Bytes of one transfer: a VoSPI segment.
    segment: usize,
    state: State,
}

impl LeptonSpiDma {
    /// SPI2 as a receive-only master in mode 3 (CPOL = CPHA = 1, the
    /// Lepton's), 8-bit frames, MSB first, RX DMA requests on; `stream`
    /// routed to SPI2_RX with byte items and `SPI2_RXDR` as its peripheral;
    /// `vsync` already an EXTI source on its rising edge. Each transfer
    /// moves `segment` bytes (at most the buffer the capture arms).
    #[must_use]
    pub fn new(
        spi: pac::SPI2,
        stream: Stream,
        mut cs: ChipSelect,
        vsync: Vsync,
        region: NonCacheable,
        segment: usize,
    ) -> Self {
        cs.set_high();
        // SAFETY: valid SPI configuration words (RM0433 §50.11), written
        // while SPE = 0: CFG1: MBR = /8, DSIZE = 8 bits, FTHLV = 1 frame,
        // RXDMAEN. CFG2: AFCNTR (the pins keep their idle levels while SPE
        // = 0), SSM, CPOL, CPHA, MASTER, COMM = simplex receiver.
        unsafe {
            spi.cr1.write(|w| w.bits(cr1::SSI));
            spi.cfg1.write(|w| w.bits((MBR_DIV8 << 28) | (1 << 14) | 7));
            spi.cfg2.write(|w| w.bits((1 << 31) | (1 << 26) | (1 << 25) | (1 << 24) | (1 << 22) | (0b10 << 17)));
        }
        Self { spi, stream, cs, vsync, region, segment, state: State::Stopped }
    }

    /// The address of `SPI2_RXDR`, the DMA's peripheral address.
    #[must_use]
    pub fn data_register() -> *const u32 {
        // SAFETY: only the address of the register is taken.
        unsafe { core::ptr::addr_of!((*pac::SPI2::ptr()).rxdr) }.cast()
    }

    /// Ends the SPI transfer: suspended if running, flags cleared, SPE off,
    /// CS released.
    fn halt_spi(&mut self) {
        let running = self.spi.cr1.read().bits() & cr1::CSTART != 0;
        if running {
            // SAFETY: CSUSP asks the master to stop after the current frame.
            self.spi.cr1.modify(|r, w| unsafe { w.bits(r.bits() | cr1::CSUSP) });
            for _ in 0..SUSPEND_POLLS {
                if self.spi.sr.read().bits() & sr::SUSP != 0 {
                    break;
                }
            }
        }
        // SAFETY: write-1-to-clear flags; then SPE cleared, SSI kept.
        unsafe {
            self.spi.ifcr.write(|w| w.bits(sr::CLEAR_ALL));
            self.spi.cr1.write(|w| w.bits(cr1::SSI));
        }
        self.cs.set_high();
    }

    fn end(&mut self, event: DmaEvent) -> DmaEvent {
        self.halt_spi();
        let event = if self.stream.disable() {
            event
        } else {
            self.stream.reset_controller();
            DmaEvent::Fault(DmaFault::Transfer)
        };
        self.state = State::Ended(event);
        event
    }

    /// The VSYNC edge came: starts reading the segment.
    fn begin(&mut self, ptr: *mut u8, len: usize) -> DmaEvent {
        let bytes = self.segment.min(len);
        let Ok(items) = u16::try_from(bytes) else {
            return self.end(DmaEvent::Fault(DmaFault::Transfer));
        };
        // SAFETY: `ptr..ptr + len` is the region `start` was given, which
        // its caller keeps valid and untouched until the transfer ends;
        // `items ≤ len` bytes.
        if !unsafe { self.stream.start(ptr, items) } {
            return self.end(DmaEvent::Fault(DmaFault::Transfer));
        }
        self.cs.set_low();
        // SAFETY: TSIZE written while SPE = 0; then SPE, then CSTART, in
        // the order RM0433 §50.4.12 gives (DMA enabled first).
        unsafe {
            self.spi.ifcr.write(|w| w.bits(sr::CLEAR_ALL));
            self.spi.cr2.write(|w| w.bits(u32::from(items)));
            self.spi.cr1.write(|w| w.bits(cr1::SSI | cr1::SPE));
            self.spi.cr1.write(|w| w.bits(cr1::SSI | cr1::SPE | cr1::CSTART));
        }
        self.state = State::Receiving;
        DmaEvent::Receiving { bytes: 0 }
    }
}

// SAFETY: the stream writes only inside `ptr..ptr + len` (NDTR ≤ len bytes
// from M0AR = ptr), only between the VSYNC edge after `start` and the
// `FrameEnd`/`Fault`/`stop` that disables it (waiting for EN to read 0, or
// resetting the controller when it does not); the region is in
// non-cacheable SRAM1–3 (`region` checks it), so the bytes are visible
// when `FrameEnd` is reported.
unsafe impl FrameDma for LeptonSpiDma {
    unsafe fn start(&mut self, ptr: *mut u8, len: usize) {
        self.stop();
        if !self.region.contains(ptr, len) || len == 0 {
            self.state = State::Ended(DmaEvent::Fault(DmaFault::Transfer));
            return;
        }
        // Only an edge from now on starts the segment.
        self.vsync.clear_interrupt_pending_bit();
        self.state = State::Armed { ptr, len };
    }

    fn poll(&mut self) -> DmaEvent {
        match self.state {
            State::Stopped => DmaEvent::Idle,
            State::Ended(event) => event,
            State::Armed { ptr, len } => {
                if self.vsync.check_interrupt() {
                    self.vsync.clear_interrupt_pending_bit();
                    self.begin(ptr, len)
                } else {
                    DmaEvent::Idle
                }
            }
            State::Receiving => {
                let flags = self.stream.flags();
                let status = self.spi.sr.read().bits();
                if flags.transfer_error() || status & sr::MODF != 0 {
                    return self.end(DmaEvent::Fault(DmaFault::Transfer));
                }
                if status & sr::OVR != 0 || flags.direct_mode_error() {
                    return self.end(DmaEvent::Fault(DmaFault::FifoOverrun));
                }
                let bytes = self.stream.transferred();
                if status & sr::EOT != 0 && flags.complete() {
                    // SAFETY: write-1-to-clear of EOT and TXTF.
                    self.spi.ifcr.write(|w| unsafe { w.bits(sr::EOT | sr::TXTF) });
                    return self.end(DmaEvent::FrameEnd { bytes });
                }
                DmaEvent::Receiving { bytes }
            }
        }
    }

    fn stop(&mut self) {
        self.halt_spi();
        if !self.stream.disable() {
            self.stream.reset_controller();
        }
        self.state = State::Stopped;
    }
}
