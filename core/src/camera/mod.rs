//! Frame capture over DMA: double-buffered (ping-pong) ownership, frame
//! sync, timeouts and overruns, shared by every board and by QEMU.
//!
//! ## Guarantees
//!
//! - **One owner per buffer at any time.** A [`Capture`] holds two
//!   [`DmaBuffer`]s. Each is, at every moment, either *free*, *armed* (the
//!   DMA may write it, the CPU may not look) or *lent* to the CPU as the
//!   [`Frame`] that [`Capture::next_frame`] returned. A `Frame` borrows the
//!   `Capture`, so the borrow checker ends the CPU's use of a buffer before
//!   the next call can re-arm it; while the CPU holds one buffer the DMA
//!   fills the other (ping-pong).
//! - **Never a hang.** Every wait is bounded by a tick budget: no frame
//!   start, or no progress within a frame, for `timeout` ticks stops the
//!   transfer and returns [`CaptureError::Timeout`].
//! - **Bad frames are values.** A frame shorter than expected (killed
//!   mid-transfer), longer than expected (overrun) or flagged by the
//!   peripheral is an error for that frame only; the transfer is stopped,
//!   the buffer re-armed, and the next call captures the next frame.
//! - **DMA buffers suit the Cortex-M7's cache.** [`DmaBuffer<N>`] is 32-byte
//!   aligned and a whole number of 32-byte cache lines long (checked at
//!   compile time), so invalidating its lines after a transfer never touches
//!   a neighbour's data. Who does the maintenance is part of the
//!   [`FrameDma`] contract: when it reports [`DmaEvent::FrameEnd`], the
//!   bytes must be visible to the CPU — by invalidating the buffer's D-cache
//!   lines (`SCB::invalidate_dcache_by_slice` on the M7) or by placing the
//!   buffers in a region the MPU marks non-cacheable. Cores without a data
//!   cache (the RISC-V boards, QEMU) need neither.
//!
//! The same loop serves a parallel camera interface (DCMI + DMA: one
//! transfer per frame, frame start and end from VSYNC) and an SPI camera
//! core (VoSPI: one transfer per burst of packets, "frame end" when the
//! burst is in).

pub mod sim;

use core::fmt;

/// Bytes of a data-cache line on the Cortex-M7.
pub const CACHE_LINE: usize = 32;

/// A DMA target: `N` bytes, 32-byte aligned, `N` a multiple of
/// [`CACHE_LINE`] (a compile-time error otherwise).
#[repr(C, align(32))]
pub struct DmaBuffer<const N: usize> {
    bytes: [u8; N],
}

impl<const N: usize> DmaBuffer<N> {
    const WHOLE_LINES: () =
        assert!(N > 0 && N.is_multiple_of(CACHE_LINE), "a DMA buffer is a whole number of cache lines");

    /// A zeroed buffer (in `.bss` when `static`).
    #[must_use]
    pub const fn new() -> Self {
        let () = Self::WHOLE_LINES;
        Self { bytes: [0; N] }
    }

    /// The bytes (the CPU's view; only meaningful while no transfer is
    /// armed on it, which [`Capture`] ensures).
    #[must_use]
    pub const fn as_bytes(&self) -> &[u8; N] {
        &self.bytes
    }

    /// Buffer length in bytes.
    #[must_use]
    pub const fn len(&self) -> usize {
        N
    }

    /// Whether the buffer is empty (never: `N > 0`).
    #[must_use]
    pub const fn is_empty(&self) -> bool {
        N == 0
    }
}

impl<const N: usize> fmt::Debug for DmaBuffer<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "DmaBuffer<{N}>")
    }
}

impl<const N: usize> Default for DmaBuffer<N> {
    fn default() -> Self {
        Self::new()
    }
}

/// A fault the peripheral reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum DmaFault {
    /// The interface's FIFO overflowed (the DMA did not keep up).
    FifoOverrun,
    /// The DMA controller flagged a transfer error (bus error).
    Transfer,
    /// A sync error (e.g. an embedded sync code out of order).
    Sync,
}

/// What a polled camera interface + DMA channel reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum DmaEvent {
    /// Armed, waiting for the next frame start.
    Idle,
    /// A frame started; `bytes` written so far.
    Receiving {
        /// Bytes written into the buffer so far.
        bytes: usize,
    },
    /// The frame ended (frame-end sync, or the burst completed): `bytes`
    /// written in all, visible to the CPU.
    FrameEnd {
        /// Bytes written.
        bytes: usize,
    },
    /// The transfer failed.
    Fault(DmaFault),
}

/// A camera interface with a DMA channel: DCMI + DMA on the STM32H7, SPI +
/// DMA for a Lepton, a simulated peripheral under QEMU.
///
/// # Safety
///
/// An implementation writes only inside the region given to
/// [`start`](Self::start), only from that call until it reports
/// [`DmaEvent::FrameEnd`] or [`DmaEvent::Fault`] or until
/// [`stop`](Self::stop) returns, and never more than the region's length;
/// when it reports `FrameEnd` the written bytes are visible to the CPU
/// (cache maintenance done, see the [module docs](self)).
pub unsafe trait FrameDma {
    /// Arms a transfer of the next frame into `len` bytes at `ptr`.
    ///
    /// # Safety
    ///
    /// `ptr..ptr + len` must be valid for writes and not be read or written
    /// by anything else until the transfer ends (`FrameEnd` or `Fault`
    /// polled, or `stop` returned).
    unsafe fn start(&mut self, ptr: *mut u8, len: usize);

    /// The state of the armed transfer.
    fn poll(&mut self) -> DmaEvent;

    /// Stops any transfer; when this returns the DMA no longer writes.
    fn stop(&mut self);
}

/// Why a frame was not captured. The capture stays usable: the next call
/// starts on the next frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum CaptureError {
    /// No frame start, or no progress within a frame, for the timeout
    /// (`bytes` received when it stalled).
    Timeout {
        /// Bytes received before the stall (0: no frame start).
        bytes: usize,
    },
    /// The frame ended early: `bytes` of the expected frame arrived (a
    /// frame killed mid-transfer).
    Truncated {
        /// Bytes received.
        bytes: usize,
    },
    /// More bytes than a frame has arrived before its end.
    Overrun {
        /// Bytes received when it was stopped.
        bytes: usize,
    },
    /// The peripheral reported a fault.
    Fault(DmaFault),
}

impl fmt::Display for CaptureError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Timeout { bytes: 0 } => f.write_str("capture timeout: no frame start"),
            Self::Timeout { bytes } => write!(f, "capture timeout: DMA stalled after {bytes} bytes"),
            Self::Truncated { bytes } => write!(f, "frame truncated after {bytes} bytes"),
            Self::Overrun { bytes } => write!(f, "frame overrun: {bytes} bytes, more than a frame"),
            Self::Fault(DmaFault::FifoOverrun) => f.write_str("camera FIFO overrun"),
            Self::Fault(DmaFault::Transfer) => f.write_str("DMA transfer error"),
            Self::Fault(DmaFault::Sync) => f.write_str("camera sync error"),
        }
    }
}

impl core::error::Error for CaptureError {}

/// Counts of what [`Capture`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct CaptureStats {
    /// Frames delivered.
    pub frames: u32,
    /// [`CaptureError::Timeout`]s.
    pub timeouts: u32,
    /// [`CaptureError::Truncated`] frames.
    pub truncated: u32,
    /// [`CaptureError::Overrun`] frames.
    pub overruns: u32,
    /// [`CaptureError::Fault`]s.
    pub faults: u32,
}

/// A captured frame: the first `frame_len` bytes of the buffer the CPU now
/// owns, until this is dropped.
#[derive(Debug)]
pub struct Frame<'a> {
    bytes: &'a [u8],
}

impl Frame<'_> {
    /// The frame's bytes.
    #[must_use]
    pub fn bytes(&self) -> &[u8] {
        self.bytes
    }
}

/// Double-buffered capture of fixed-size frames through a [`FrameDma`].
pub struct Capture<'b, D: FrameDma, const N: usize> {
    dma: D,
    buffers: [&'b mut DmaBuffer<N>; 2],
    /// The buffer the DMA owns, if a transfer is armed.
    armed: Option<usize>,
    /// The buffer lent out by the last [`Self::next_frame`].
    lent: Option<usize>,
    frame_len: usize,
    timeout: u32,
    stats: CaptureStats,
}

/// Why a [`Capture`] could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum CaptureConfigError {
    /// The frame is empty or longer than a buffer.
    FrameLength,
    /// A zero timeout.
    Timeout,
}

impl fmt::Display for CaptureConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::FrameLength => "frame length is zero or exceeds the DMA buffer",
            Self::Timeout => "capture timeout is zero",
        })
    }
}

impl<'b, D: FrameDma, const N: usize> Capture<'b, D, N> {
    /// A capture of `frame_len`-byte frames through `dma` into the two
    /// buffers, giving up on a frame after `timeout` ticks without progress.
    ///
    /// # Errors
    /// [`CaptureConfigError`] unless `0 < frame_len ≤ N` and `timeout > 0`.
    pub fn new(
        dma: D,
        buffers: [&'b mut DmaBuffer<N>; 2],
        frame_len: usize,
        timeout: u32,
    ) -> Result<Self, CaptureConfigError> {
        if frame_len == 0 || frame_len > N {
            return Err(CaptureConfigError::FrameLength);
        }
        if timeout == 0 {
            return Err(CaptureConfigError::Timeout);
        }
        Ok(Self { dma, buffers, armed: None, lent: None, frame_len, timeout, stats: CaptureStats::default() })
    }

    /// What the capture has seen so far.
    #[must_use]
    pub fn stats(&self) -> CaptureStats {
        self.stats
    }

    /// Bytes of one frame.
    #[must_use]
    pub fn frame_len(&self) -> usize {
        self.frame_len
    }

    /// The DMA channel (e.g. to read a simulated peripheral's counters).
    #[must_use]
    pub fn dma(&self) -> &D {
        &self.dma
    }

    fn arm(&mut self, index: usize) {
        if let Some(buffer) = self.buffers.get_mut(index) {
            let ptr = buffer.bytes.as_mut_ptr();
            // SAFETY: `buffer` is one of the two buffers this capture holds
            // by `&mut` for `'b`; it is neither lent (the caller picked a
            // buffer that is not `lent`) nor read until the transfer ends:
            // `armed` marks it, and every path that ends the transfer
            // (`FrameEnd`, `Fault`, or `stop` on a timeout or overrun)
            // clears `armed` before the bytes are read.
            unsafe { self.dma.start(ptr, N) };
            self.armed = Some(index);
        }
    }

    fn abort(&mut self) {
        self.dma.stop();
        self.armed = None;
    }

    /// Waits for the next complete frame, reading the tick counter `now`
    /// (any wrapping monotonic count) to bound the wait. While the returned
    /// [`Frame`] lives the other buffer is armed for the frame after.
    ///
    /// # Errors
    /// [`CaptureError`] for a frame that timed out, ended early, overran or
    /// faulted; the capture is ready for the next frame.
    pub fn next_frame(&mut self, mut now: impl FnMut() -> u32) -> Result<Frame<'_>, CaptureError> {
        // The caller's borrow of the last frame has ended: its buffer is free.
        self.lent = None;
        let armed = match self.armed {
            Some(i) => i,
            None => {
                self.arm(0);
                0
            }
        };
        let mut last_bytes = usize::MAX;
        let mut since = now();
        let outcome = loop {
            let event = self.dma.poll();
            let bytes = match event {
                DmaEvent::Idle => 0,
                DmaEvent::Receiving { bytes } => bytes,
                DmaEvent::FrameEnd { bytes } => break Ok(bytes),
                DmaEvent::Fault(fault) => break Err(CaptureError::Fault(fault)),
            };
            if bytes > self.frame_len {
                self.dma.stop();
                break Err(CaptureError::Overrun { bytes });
            }
            let t = now();
            if bytes != last_bytes {
                last_bytes = bytes;
                since = t;
            } else if t.wrapping_sub(since) >= self.timeout {
                self.dma.stop();
                break Err(CaptureError::Timeout { bytes });
            }
        };
        self.armed = None;
        let result = match outcome {
            Ok(bytes) if bytes == self.frame_len => Ok(()),
            Ok(bytes) if bytes < self.frame_len => Err(CaptureError::Truncated { bytes }),
            Ok(bytes) => Err(CaptureError::Overrun { bytes }),
            Err(e) => Err(e),
        };
        match result {
            Ok(()) => {
                self.stats.frames = self.stats.frames.wrapping_add(1);
                // Ping-pong: the DMA takes the other buffer for the next
                // frame while the CPU reads this one.
                self.arm(1 - armed);
                self.lent = Some(armed);
                let frame_len = self.frame_len;
                let bytes = self.buffers.get(armed).and_then(|b| b.bytes.get(..frame_len)).unwrap_or(&[]);
                Ok(Frame { bytes })
            }
            Err(e) => {
                let counter = match e {
                    CaptureError::Timeout { .. } => &mut self.stats.timeouts,
                    CaptureError::Truncated { .. } => &mut self.stats.truncated,
                    CaptureError::Overrun { .. } => &mut self.stats.overruns,
                    CaptureError::Fault(_) => &mut self.stats.faults,
                };
                *counter = counter.wrapping_add(1);
                // Whatever the DMA did, it no longer writes; the same buffer
                // takes the next frame.
                self.abort();
                self.arm(armed);
                Err(e)
            }
        }
    }
}

impl<D: FrameDma, const N: usize> Drop for Capture<'_, D, N> {
    fn drop(&mut self) {
        // The buffers outlive the capture; the DMA must not write them after.
        self.dma.stop();
    }
}
