//! The visible camera link: DCMI + one DMA2 stream, a [`FrameDma`].
//!
//! DCMI runs in **snapshot mode** (RM0433 §34): each
//! [`start`](FrameDma::start) arms one capture, which begins at the next
//! VSYNC (a frame already under way is skipped whole) and ends by itself
//! after one frame. The DMA stream moves 32-bit words from `DCMI_DR` into
//! the buffer in direct mode (no DMA FIFO, so nothing lingers there), the
//! DMAMUX routing DCMI's request to it (`dma::request::DCMI`).
//!
//! [`poll`](FrameDma::poll) reads, in order:
//!
//! | source | event |
//! |---|---|
//! | DMA TEIF (bus error) | [`DmaFault::Transfer`] |
//! | DCMI OVR_RIS (the DMA did not keep up), DMA DMEIF | [`DmaFault::FifoOverrun`] |
//! | DCMI ERR_RIS (embedded-sync error; not with hardware sync) | [`DmaFault::Sync`] |
//! | DCMI FRAME_RIS (capture complete) | [`DmaEvent::FrameEnd`] with the bytes NDTR says were written |
//! | otherwise | `Receiving` with those bytes, or `Idle` before the first word |
//!
//! A frame longer than the buffer fills it (NDTR reaches 0 and the stream
//! stops), then the DCMI FIFO overflows: [`DmaFault::FifoOverrun`], as the
//! simulated peripheral reports it. A frame shorter than expected ends
//! with fewer bytes, which [`Capture`](orbpose_core::camera::Capture) turns
//! into `Truncated`.
//!
//! **Cache:** the buffers live in SRAM1–3, which [`crate::mpu`] maps
//! non-cacheable, so the bytes are visible to the CPU once the DMA wrote
//! them; [`NonCacheable`] proves it, and a buffer outside that region is
//! refused (reported as [`DmaFault::Transfer`], nothing written).

use cortex_m::asm;
use orbpose_core::camera::{DmaEvent, DmaFault, FrameDma};
use stm32h7xx_hal::pac;

use crate::dma::Stream;
use crate::mpu::NonCacheable;

/// DCMI_CR bits (RM0433 §34.5.1).
mod cr {
    pub const CAPTURE: u32 = 1 << 0;
    /// Snapshot (one frame) rather than continuous.
    pub const CM_SNAPSHOT: u32 = 1 << 1;
    /// Sample on the rising PIXCLK edge.
    pub const PCKPOL: u32 = 1 << 5;
    /// HSYNC high means blanking (data invalid).
    pub const HSPOL: u32 = 1 << 6;
    /// VSYNC high means blanking.
    pub const VSPOL: u32 = 1 << 7;
    pub const ENABLE: u32 = 1 << 14;
}

/// DCMI_RIS / DCMI_ICR bits.
mod ris {
    pub const FRAME: u32 = 1 << 0;
    pub const OVR: u32 = 1 << 1;
    pub const ERR: u32 = 1 << 2;
    pub const ALL: u32 = 0x1F;
}

/// DCMI_SR: the DCMI FIFO holds data not yet taken by the DMA.
const SR_FNE: u32 = 1 << 2;

/// Polls of the DCMI FIFO and NDTR after frame end, for the last words to
/// reach memory (a handful of bus cycles).
const SETTLE_POLLS: u32 = 1_000;

/// The sensor's sync polarities as DCMI wants them: the level of each
/// signal *during blanking*, and the PIXCLK edge data is sampled on.
#[derive(Debug, Clone, Copy)]
pub struct Sync {
    /// Sample on the rising PIXCLK edge.
    pub pclk_rising: bool,
    /// VSYNC is high during vertical blanking.
    pub vsync_high_in_blanking: bool,
    /// HSYNC (HREF) is high during horizontal blanking.
    pub hsync_high_in_blanking: bool,
}

impl Sync {
    /// The OV5640 as `orbpose_firmware::drivers::ov5640::INIT` sets it up
    /// (0x4740 = 0x21: PCLK active high, HREF active high (data while
    /// high), VSYNC active high (high between frames)).
    pub const OV5640: Self = Self { pclk_rising: true, vsync_high_in_blanking: true, hsync_high_in_blanking: false };
}

#[derive(Debug, Clone, Copy)]
enum State {
    Stopped,
    Armed,
    Ended(DmaEvent),
}

/// DCMI with its DMA stream.
pub struct DcmiDma {
    dcmi: pac::DCMI,
    stream: Stream,
    region: NonCacheable,
    config: u32,
    state: State,
}

impl DcmiDma {
    /// DCMI, 8-bit data, hardware sync with `sync`'s polarities, snapshot
    /// mode, enabled but not capturing; `stream` must be routed to DCMI's
    /// DMAMUX request with 32-bit items and `DCMI_DR` as its peripheral.
    #[must_use]
    pub fn new(dcmi: pac::DCMI, stream: Stream, region: NonCacheable, sync: Sync) -> Self {
        let mut config = cr::CM_SNAPSHOT | cr::ENABLE;
        if sync.pclk_rising {
            config |= cr::PCKPOL;
        }
        if sync.vsync_high_in_blanking {
            config |= cr::VSPOL;
        }
        if sync.hsync_high_in_blanking {
            config |= cr::HSPOL;
        }
        // SAFETY: a valid DCMI_CR value: 8-bit data (EDM = 00), all frames
        // (FCRC = 00), hardware sync (ESS = 0), no crop, no JPEG, every
        // byte and line (BSM = 00, LSM = 0); CAPTURE clear.
        dcmi.cr.write(|w| unsafe { w.bits(config) });
        Self { dcmi, stream, region, config, state: State::Stopped }
    }

    /// The address of `DCMI_DR`, the DMA's peripheral address.
    #[must_use]
    pub fn data_register() -> *const u32 {
        // SAFETY: only the address of the register is taken.
        unsafe { core::ptr::addr_of!((*pac::DCMI::ptr()).dr) }.cast()
    }

    fn end(&mut self, event: DmaEvent) -> DmaEvent {
        // SAFETY: CAPTURE cleared, the rest of the configuration kept.
        self.dcmi.cr.write(|w| unsafe { w.bits(self.config) });
        if !self.stream.disable() {
            // The stream would not stop: a stuck DMA is a transfer fault,
            // and `stop` resets its controller.
            self.stop();
            self.state = State::Ended(DmaEvent::Fault(DmaFault::Transfer));
            return DmaEvent::Fault(DmaFault::Transfer);
        }
        self.state = State::Ended(event);
        event
    }

    /// Bytes in memory once the DCMI FIFO is drained and NDTR stands
    /// still.
    fn settled_bytes(&self) -> usize {
        let mut last = self.stream.transferred();
        for _ in 0..SETTLE_POLLS {
            asm::dsb();
            let now = self.stream.transferred();
            if self.dcmi.sr.read().bits() & SR_FNE == 0 && now == last {
                break;
            }
            last = now;
        }
        last
    }
}

// SAFETY: the stream writes only inside `ptr..ptr + len` (NDTR = len / 4
// words from M0AR = ptr, memory incremented), only between `start` and the
// `FrameEnd`/`Fault`/`stop` that disables it (each path waits for EN to
// read 0, and a stream that does not stop is stopped by resetting its
// controller); the region is in non-cacheable SRAM1–3 (`region` checks
// it), so the bytes are visible when `FrameEnd` is reported.
unsafe impl FrameDma for DcmiDma {
    unsafe fn start(&mut self, ptr: *mut u8, len: usize) {
        self.stop();
        let words = len / 4;
        let Ok(items) = u16::try_from(words) else {
            self.state = State::Ended(DmaEvent::Fault(DmaFault::Transfer));
            return;
        };
        if !self.region.contains(ptr, len) || words == 0 || !len.is_multiple_of(4) || !(ptr as usize).is_multiple_of(4)
        {
            self.state = State::Ended(DmaEvent::Fault(DmaFault::Transfer));
            return;
        }
        // SAFETY: write-1-to-clear of DCMI's flags.
        self.dcmi.icr.write(|w| unsafe { w.bits(ris::ALL) });
        // SAFETY: the caller keeps `ptr..ptr + len` valid and untouched until
        // the transfer ends (this trait's contract), and `items` words of 4
        // bytes are exactly `len` bytes.
        if !unsafe { self.stream.start(ptr, items) } {
            self.state = State::Ended(DmaEvent::Fault(DmaFault::Transfer));
            return;
        }
        // SAFETY: the configuration with CAPTURE set: snapshot of the next
        // frame.
        self.dcmi.cr.write(|w| unsafe { w.bits(self.config | cr::CAPTURE) });
        self.state = State::Armed;
    }

    fn poll(&mut self) -> DmaEvent {
        match self.state {
            State::Stopped => return DmaEvent::Idle,
            State::Ended(event) => return event,
            State::Armed => {}
        }
        let flags = self.stream.flags();
        let raw = self.dcmi.ris.read().bits();
        if flags.transfer_error() {
            return self.end(DmaEvent::Fault(DmaFault::Transfer));
        }
        if raw & ris::OVR != 0 || flags.direct_mode_error() {
            return self.end(DmaEvent::Fault(DmaFault::FifoOverrun));
        }
        if raw & ris::ERR != 0 {
            return self.end(DmaEvent::Fault(DmaFault::Sync));
        }
        if raw & ris::FRAME != 0 {
            let bytes = self.settled_bytes();
            return self.end(DmaEvent::FrameEnd { bytes });
        }
        match self.stream.transferred() {
            0 => DmaEvent::Idle,
            bytes => DmaEvent::Receiving { bytes },
        }
    }

    fn stop(&mut self) {
        // SAFETY: CAPTURE cleared, the rest of the configuration kept.
        self.dcmi.cr.write(|w| unsafe { w.bits(self.config) });
        if !self.stream.disable() {
            self.stream.reset_controller();
        }
        self.state = State::Stopped;
    }
}
