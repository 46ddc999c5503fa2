//! The DMA capture state machine (`camera::Capture`) driven by the
//! simulated peripheral on an arbitrary schedule: frames of arbitrary
//! lengths, every kind of injected fault at arbitrary offsets, arbitrary
//! chunk sizes, idle polls and timeouts. Nothing may panic or hang; every
//! call returns a frame of exactly the configured length or an error; a
//! frame is the scheduled bytes (with the one scheduled corruption); the
//! statistics account for every call.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orbpose_core::camera::sim::{Injection, Scheduled, SimulatedDma};
use orbpose_core::camera::{Capture, CaptureError, DmaBuffer};

const N: usize = 256;

fuzz_target!(|data: &[u8]| {
    let [frame_len, chunk, idle, timeout, entries, rest @ ..] = data else { return };
    let frame_len = usize::from(*frame_len).max(1).min(N);
    let entries = usize::from(entries % 6) + 1;
    // Each entry: a length byte and an injection (kind, offset, xor) from
    // the input, its bytes a pattern of its index.
    let mut frames: Vec<Vec<u8>> = Vec::new();
    let mut injections = Vec::new();
    for k in 0..entries {
        let b = |i: usize| rest.get(4 * k + i).copied().unwrap_or(0);
        let len = usize::from(b(0)) * 2;
        frames.push((0..len).map(|i| (i as u8).wrapping_mul(7).wrapping_add(k as u8)).collect());
        let at = usize::from(b(2)) * 2;
        injections.push(match b(1) % 5 {
            0 => Injection::None,
            1 => Injection::KillAfter(at),
            2 => Injection::StallAfter(at),
            3 => Injection::Corrupt { offset: at, xor: b(3) | 1 },
            _ => Injection::FaultAfter(at),
        });
    }
    let schedule: Vec<Scheduled<'_>> = frames.iter().zip(&injections).map(|(f, &i)| (&f[..], i)).collect();
    let dma = SimulatedDma::new(&schedule, usize::from(*chunk), u32::from(idle % 8));
    let (mut a, mut b) = (Box::new(DmaBuffer::<N>::new()), Box::new(DmaBuffer::<N>::new()));
    let Ok(mut capture) = Capture::new(dma, [&mut *a, &mut *b], frame_len, u32::from(*timeout).max(1)) else {
        return;
    };
    let mut t = 0u32;
    let calls = 2 * entries;
    for call in 0..calls {
        match capture.next_frame(|| {
            t = t.wrapping_add(1);
            t
        }) {
            Ok(frame) => {
                assert_eq!(frame.bytes().len(), frame_len, "call {call}");
                let bytes = frame.bytes().to_vec();
                let entry = capture.dma().completed_entry().expect("a frame ended");
                let mut expected = frames[entry][..frame_len].to_vec();
                if let Injection::Corrupt { offset, xor } = injections[entry] {
                    if let Some(byte) = expected.get_mut(offset) {
                        *byte ^= xor;
                    }
                }
                assert_eq!(bytes, expected, "call {call}: not the scheduled frame");
            }
            Err(CaptureError::Truncated { bytes }) => assert!(bytes < frame_len),
            Err(CaptureError::Overrun { bytes }) => assert!(bytes > frame_len),
            Err(CaptureError::Timeout { bytes }) => assert!(bytes <= frame_len),
            Err(_) => {}
        }
    }
    let s = capture.stats();
    let total = s.frames + s.timeouts + s.truncated + s.overruns + s.faults;
    assert_eq!(total as usize, calls);
});
