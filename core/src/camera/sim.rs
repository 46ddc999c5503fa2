//! A simulated camera interface + DMA channel: it hands frames held in
//! memory (flash on the QEMU boards) to a [`Capture`](super::Capture) in
//! chunks, one chunk per poll, and injects the faults a flight camera link
//! has — a frame killed mid-transfer, a stalled DMA, a corrupted byte, a
//! bus fault, a frame longer than configured — so that the buffer state
//! machine and the frame loop's recovery run on every board, under QEMU
//! and on the host alike.
//!
//! Each armed transfer takes the next entry of a schedule of
//! `(frame bytes, injection)` pairs, cycling through it; after
//! `idle_polls` polls of [`DmaEvent::Idle`] (waiting for the frame start) it
//! copies `chunk` bytes a poll. It never writes past the region it was
//! given: a frame longer than the region stops there with
//! [`DmaFault::FifoOverrun`], as a camera interface's FIFO would.

use super::{DmaEvent, DmaFault, FrameDma};

/// What goes wrong with one scheduled frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Injection {
    /// Nothing: the frame arrives whole.
    None,
    /// The frame ends (frame-end sync) after this many bytes.
    KillAfter(usize),
    /// The DMA stops making progress after this many bytes.
    StallAfter(usize),
    /// The byte at `offset` arrives XORed with `xor`.
    Corrupt {
        /// Offset in the frame.
        offset: usize,
        /// Bits flipped.
        xor: u8,
    },
    /// A transfer error after this many bytes.
    FaultAfter(usize),
}

/// One scheduled frame.
pub type Scheduled<'a> = (&'a [u8], Injection);

#[derive(Debug, Clone, Copy)]
enum State {
    Stopped,
    Armed { ptr: *mut u8, len: usize, entry: usize, written: usize, idle: u32 },
    Ended(DmaEvent),
}

/// The simulated peripheral.
#[derive(Debug)]
pub struct SimulatedDma<'a> {
    schedule: &'a [Scheduled<'a>],
    chunk: usize,
    idle_polls: u32,
    next_entry: usize,
    state: State,
    transfers: u32,
    completed: Option<usize>,
}

impl<'a> SimulatedDma<'a> {
    /// A peripheral that cycles through `schedule`, `chunk` bytes a poll
    /// (at least 1), after `idle_polls` idle polls per frame. An empty
    /// schedule, or an empty frame in it, never starts a frame.
    #[must_use]
    pub const fn new(schedule: &'a [Scheduled<'a>], chunk: usize, idle_polls: u32) -> Self {
        Self {
            schedule,
            chunk: if chunk == 0 { 1 } else { chunk },
            idle_polls,
            next_entry: 0,
            state: State::Stopped,
            transfers: 0,
            completed: None,
        }
    }

    /// Transfers armed so far.
    #[must_use]
    pub const fn transfers(&self) -> u32 {
        self.transfers
    }

    /// Index of the schedule entry whose transfer last reported
    /// [`DmaEvent::FrameEnd`].
    #[must_use]
    pub const fn completed_entry(&self) -> Option<usize> {
        self.completed
    }

    /// Index of the schedule entry the next armed transfer takes.
    #[must_use]
    pub const fn next_entry(&self) -> usize {
        self.next_entry
    }
}

// SAFETY: `poll` writes only through `ptr` at offsets `written..written + n`
// with `written + n ≤ len` (`n` is clamped to `len − written`), only while
// in `State::Armed`, which `start` enters and `FrameEnd`, `Fault` and `stop`
// leave; nothing is cached.
unsafe impl FrameDma for SimulatedDma<'_> {
    unsafe fn start(&mut self, ptr: *mut u8, len: usize) {
        let entry = self.next_entry;
        self.next_entry = if self.schedule.is_empty() { 0 } else { (entry + 1) % self.schedule.len() };
        self.transfers = self.transfers.wrapping_add(1);
        self.state = State::Armed { ptr, len, entry, written: 0, idle: self.idle_polls };
    }

    fn poll(&mut self) -> DmaEvent {
        let State::Armed { ptr, len, entry, written, idle } = self.state else {
            return match self.state {
                State::Ended(event) => event,
                _ => DmaEvent::Idle,
            };
        };
        let Some(&(frame, injection)) = self.schedule.get(entry) else {
            return DmaEvent::Idle; // nothing scheduled: no frame ever starts
        };
        if frame.is_empty() {
            return DmaEvent::Idle; // the camera sends nothing: no frame start
        }
        if idle > 0 {
            self.state = State::Armed { ptr, len, entry, written, idle: idle - 1 };
            return DmaEvent::Idle;
        }
        let end_at = match injection {
            Injection::KillAfter(k) => k.min(frame.len()),
            _ => frame.len(),
        };
        let halt_at = match injection {
            Injection::StallAfter(k) | Injection::FaultAfter(k) => Some(k),
            _ => None,
        };
        if halt_at.is_some_and(|k| written >= k) {
            if let Injection::FaultAfter(_) = injection {
                return self.end(DmaEvent::Fault(DmaFault::Transfer));
            }
            return DmaEvent::Receiving { bytes: written }; // stalled
        }
        if written >= len && written < end_at {
            return self.end(DmaEvent::Fault(DmaFault::FifoOverrun));
        }
        let stop = halt_at.unwrap_or(usize::MAX).min(end_at);
        let n = self.chunk.min(stop.saturating_sub(written)).min(len.saturating_sub(written));
        for (i, &byte) in frame.iter().enumerate().skip(written).take(n) {
            let byte = match injection {
                Injection::Corrupt { offset, xor } if offset == i => byte ^ xor,
                _ => byte,
            };
            // SAFETY: `i < written + n ≤ len`, inside the region `start` was
            // given, which the caller keeps valid until the transfer ends.
            unsafe { ptr.add(i).write_volatile(byte) };
        }
        let written = written + n;
        self.state = State::Armed { ptr, len, entry, written, idle: 0 };
        if written >= end_at {
            self.completed = Some(entry);
            return self.end(DmaEvent::FrameEnd { bytes: written });
        }
        DmaEvent::Receiving { bytes: written }
    }

    fn stop(&mut self) {
        self.state = State::Stopped;
    }
}

impl SimulatedDma<'_> {
    fn end(&mut self, event: DmaEvent) -> DmaEvent {
        self.state = State::Ended(event);
        event
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::super::{Capture, CaptureError, DmaBuffer};
    use super::*;
    use std::boxed::Box;
    use std::vec::Vec;

    const N: usize = 256;

    fn frame(seed: u8, len: usize) -> Vec<u8> {
        (0..len).map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed)).collect()
    }

    fn buffers() -> [&'static mut DmaBuffer<N>; 2] {
        [Box::leak(Box::new(DmaBuffer::new())), Box::leak(Box::new(DmaBuffer::new()))]
    }

    /// A clock that advances one tick a read.
    fn clock() -> impl FnMut() -> u32 {
        let mut t = 0u32;
        move || {
            t = t.wrapping_add(1);
            t
        }
    }

    #[test]
    fn faults_are_reported_and_the_next_frame_arrives() {
        let (a, b, c) = (frame(1, 200), frame(2, 200), frame(3, 200));
        let long = frame(4, 240);
        let schedule: [Scheduled<'_>; 8] = [
            (&a, Injection::None),
            (&b, Injection::KillAfter(120)),
            (&c, Injection::StallAfter(64)),
            (&a, Injection::FaultAfter(10)),
            (&long, Injection::None),
            (&b, Injection::Corrupt { offset: 7, xor: 0x40 }),
            (&c, Injection::None),
            (&[], Injection::None),
        ];
        let dma = SimulatedDma::new(&schedule, 48, 2);
        let mut capture = Capture::new(dma, buffers(), 200, 50).unwrap();
        let mut tick = clock();
        assert_eq!(capture.next_frame(&mut tick).unwrap().bytes(), &a[..]);
        assert_eq!(capture.next_frame(&mut tick).unwrap_err(), CaptureError::Truncated { bytes: 120 });
        assert_eq!(capture.next_frame(&mut tick).unwrap_err(), CaptureError::Timeout { bytes: 64 });
        assert_eq!(capture.next_frame(&mut tick).unwrap_err(), CaptureError::Fault(DmaFault::Transfer));
        assert!(matches!(capture.next_frame(&mut tick).unwrap_err(), CaptureError::Overrun { bytes } if bytes > 200));
        let corrupted = capture.next_frame(&mut tick).unwrap().bytes().to_vec();
        let mut expect = b.to_vec();
        expect[7] ^= 0x40;
        assert_eq!(corrupted, expect);
        assert_eq!(capture.next_frame(&mut tick).unwrap().bytes(), &c[..]);
        // An empty frame never starts: a timeout with nothing received.
        assert_eq!(capture.next_frame(&mut tick).unwrap_err(), CaptureError::Timeout { bytes: 0 });
        let s = capture.stats();
        assert_eq!((s.frames, s.truncated, s.timeouts, s.faults, s.overruns), (3, 1, 2, 1, 1));
    }

    #[test]
    fn buffers_alternate_and_the_lent_one_is_never_armed() {
        let frames: Vec<Vec<u8>> = (0..6).map(|k| frame(k, 200)).collect();
        let schedule: Vec<Scheduled<'_>> = frames.iter().map(|f| (&f[..], Injection::None)).collect();
        let dma = SimulatedDma::new(&schedule, 64, 0);
        let mut capture = Capture::new(dma, buffers(), 200, 10).unwrap();
        let mut tick = clock();
        let mut addresses = Vec::new();
        for expected in &frames {
            let frame = capture.next_frame(&mut tick).unwrap();
            assert_eq!(frame.bytes(), &expected[..]);
            addresses.push(frame.bytes().as_ptr() as usize);
        }
        // Ping-pong: consecutive frames sit in different buffers.
        for w in addresses.windows(2) {
            assert_ne!(w[0], w[1]);
        }
        assert_eq!(addresses[0], addresses[2]);
        // One transfer armed per frame, plus the one for the frame after.
        assert_eq!(capture.dma().transfers(), 7);
    }

    #[test]
    fn a_frame_longer_than_the_buffer_stops_at_its_end() {
        let long = frame(9, 300);
        let schedule: [Scheduled<'_>; 1] = [(&long, Injection::None)];
        // Frames of the whole buffer: the excess is a FIFO overrun.
        let mut capture = Capture::new(SimulatedDma::new(&schedule, 100, 0), buffers(), N, 10).unwrap();
        assert_eq!(capture.next_frame(clock()).unwrap_err(), CaptureError::Fault(DmaFault::FifoOverrun));
    }

    #[test]
    fn bad_configurations_are_refused() {
        let schedule: [Scheduled<'_>; 0] = [];
        assert!(Capture::new(SimulatedDma::new(&schedule, 1, 0), buffers(), 0, 1).is_err());
        assert!(Capture::new(SimulatedDma::new(&schedule, 1, 0), buffers(), N + 1, 1).is_err());
        assert!(Capture::new(SimulatedDma::new(&schedule, 1, 0), buffers(), N, 0).is_err());
    }

    #[test]
    fn dma_buffers_are_aligned_to_cache_lines() {
        let b = Box::new(DmaBuffer::<64>::new());
        assert_eq!(b.as_bytes().as_ptr() as usize % super::super::CACHE_LINE, 0);
        assert_eq!(core::mem::align_of::<DmaBuffer<32>>(), 32);
    }
}
