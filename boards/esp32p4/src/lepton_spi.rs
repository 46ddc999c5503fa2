//! The IR camera link: a Lepton 3.5's VoSPI on SPI2 + an AXI-GDMA channel
//! (esp-hal's `SpiDma`), a [`FrameDma`] that moves one segment (60 packets
//! of 164 bytes) per transfer.
//!
//! The Lepton raises its GPIO3 (set to VSYNC over the CCI at boot) once a
//! segment is ready. [`start`](FrameDma::start) arms: it clears any stale
//! edge and waits. [`poll`](FrameDma::poll) sees the next rising edge,
//! latched by the GPIO block (`Input::listen`, no interrupt handler runs),
//! asserts CS and starts a DMA read of the segment (`SpiDma::read_buffer`);
//! the transfer is done when esp-hal says so (`is_done`), and the bytes
//! received are those the DMA descriptors report.
//!
//! | source | event |
//! |---|---|
//! | before the VSYNC edge | `Idle` |
//! | the read cannot start (buffer not DMA-capable, SPI error) | [`DmaFault::Transfer`] |
//! | in flight | `Receiving { bytes: 0 }` (esp-hal exposes no progress count) |
//! | done | [`DmaEvent::FrameEnd`] with the bytes received |
//!
//! esp-hal's blocking SPI DMA reports no bus error or FIFO overrun while a
//! transfer runs (its descriptors only say how much arrived): a short
//! segment shows as `Truncated`, a stall as the capture's timeout.
//!
//! **Cache:** on the ESP32-P4 both L2MEM and PSRAM are reached through the
//! L1 data cache (PSRAM through the L2 cache too), so a finished transfer's
//! lines are invalidated in both before `FrameEnd` is reported; the buffers
//! are whole, 128-byte-aligned cache lines of their own (`crate::dma_memory`),
//! so the invalidation touches nothing else.

use esp_hal::Blocking;
use esp_hal::dma::aligned::DmaAlignedMut;
use esp_hal::dma::{DmaDescriptor, DmaRxBuf};
use esp_hal::gpio::{Input, Output};
use esp_hal::spi::master::{SpiDma, SpiDmaTransfer};
use orbpose_core::camera::{DmaEvent, DmaFault, FrameDma};

use crate::dma_memory;

type Descriptors = DmaAlignedMut<'static, [DmaDescriptor]>;
type Transfer = SpiDmaTransfer<'static, Blocking, DmaRxBuf>;

enum State {
    Stopped,
    /// Waiting for the VSYNC edge.
    Armed {
        ptr: *mut u8,
        len: usize,
    },
    Receiving {
        transfer: Transfer,
        ptr: *mut u8,
        len: usize,
    },
    Ended(DmaEvent),
}

/// SPI2 with its DMA channel, CS and VSYNC.
pub struct LeptonSpiDma {
    /// The SPI and the descriptor list while no transfer owns them
    /// (`None` only if esp-hal did not hand them back, after which every
    /// transfer faults).
    idle: Option<(SpiDma<'static, Blocking>, Descriptors)>,
    cs: Output<'static>,
    vsync: Input<'static>,
    /// Bytes of one transfer: a VoSPI segment.
    segment: usize,
    state: State,
}

impl LeptonSpiDma {
    /// The link over `spi` (mode 3, 20 MHz, its DMA channel attached),
    /// reading `segment` bytes a transfer through `descriptors`; `vsync`
    /// listening for rising edges.
    #[must_use]
    pub fn new(
        spi: SpiDma<'static, Blocking>,
        descriptors: Descriptors,
        mut cs: Output<'static>,
        vsync: Input<'static>,
        segment: usize,
    ) -> Self {
        cs.set_high();
        Self { idle: Some((spi, descriptors)), cs, vsync, segment, state: State::Stopped }
    }

    /// Takes the transfer's SPI and descriptors back (the buffer view is
    /// dropped: the region is the caller's again).
    fn finish(&mut self, transfer: Transfer) -> usize {
        let (spi, buffer) = transfer.wait();
        let received = buffer.number_of_received_bytes();
        let (descriptors, _region) = buffer.split();
        self.idle = Some((spi, descriptors));
        self.cs.set_high();
        received
    }

    /// The VSYNC edge came: starts reading the segment into `ptr..ptr + len`.
    fn begin(&mut self, ptr: *mut u8, len: usize) -> DmaEvent {
        let Some((spi, descriptors)) = self.idle.take() else {
            return self.end(DmaEvent::Fault(DmaFault::Transfer));
        };
        // SAFETY: `ptr..ptr + len` is the region `start` was given, valid for
        // writes and untouched by anyone else until this transfer ends (the
        // `FrameDma` contract). The `'static` slice made here lives only
        // inside the `DmaRxBuf` below, which `finish` consumes when the
        // transfer ends or is stopped, before the region goes back to the
        // capture; it is never read through.
        let region: &'static mut [u8] = unsafe { core::slice::from_raw_parts_mut(ptr, len) };
        let Ok(region) = DmaAlignedMut::new(region) else {
            self.idle = Some((spi, descriptors));
            return self.end(DmaEvent::Fault(DmaFault::Transfer));
        };
        let Ok(mut buffer) = DmaRxBuf::new(descriptors, region) else {
            // The descriptors went into the failed constructor: gone. The
            // link reports every later transfer as a fault.
            return self.end(DmaEvent::Fault(DmaFault::Transfer));
        };
        let bytes = self.segment.min(len);
        buffer.set_length(bytes);
        self.cs.set_low();
        match spi.read_buffer(bytes, buffer) {
            Ok(transfer) => {
                self.state = State::Receiving { transfer, ptr, len };
                DmaEvent::Receiving { bytes: 0 }
            }
            Err((_, spi, buffer)) => {
                let (descriptors, _region) = buffer.split();
                self.idle = Some((spi, descriptors));
                self.end(DmaEvent::Fault(DmaFault::Transfer))
            }
        }
    }

    fn end(&mut self, event: DmaEvent) -> DmaEvent {
        self.cs.set_high();
        self.state = State::Ended(event);
        event
    }
}

// SAFETY: the DMA writes only inside `ptr..ptr + len`: the `DmaRxBuf` built
// in `begin` spans exactly that region and the read is for at most `len`
// bytes; it writes only between the VSYNC edge after `start` and the end of
// the transfer, which `poll` (on completion) and `stop` (cancelling, then
// waiting for the SPI to go idle) both wait for before the region is
// released; the region's cache lines are invalidated before `FrameEnd`.
unsafe impl FrameDma for LeptonSpiDma {
    unsafe fn start(&mut self, ptr: *mut u8, len: usize) {
        self.stop();
        if len == 0 {
            self.state = State::Ended(DmaEvent::Fault(DmaFault::Transfer));
            return;
        }
        // Only an edge from now on starts the segment.
        self.vsync.clear_interrupt();
        self.state = State::Armed { ptr, len };
    }

    fn poll(&mut self) -> DmaEvent {
        match core::mem::replace(&mut self.state, State::Stopped) {
            State::Stopped => DmaEvent::Idle,
            State::Ended(event) => {
                self.state = State::Ended(event);
                event
            }
            State::Armed { ptr, len } => {
                if self.vsync.is_interrupt_set() {
                    self.vsync.clear_interrupt();
                    self.begin(ptr, len)
                } else {
                    self.state = State::Armed { ptr, len };
                    DmaEvent::Idle
                }
            }
            State::Receiving { transfer, ptr, len } => {
                if !transfer.is_done() {
                    self.state = State::Receiving { transfer, ptr, len };
                    return DmaEvent::Receiving { bytes: 0 };
                }
                let bytes = self.finish(transfer);
                dma_memory::invalidate(ptr, len);
                self.end(DmaEvent::FrameEnd { bytes })
            }
        }
    }

    fn stop(&mut self) {
        if let State::Receiving { mut transfer, .. } = core::mem::replace(&mut self.state, State::Stopped) {
            transfer.cancel();
            let _ = self.finish(transfer);
        }
        self.cs.set_high();
        self.state = State::Stopped;
    }
}
