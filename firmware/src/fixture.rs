//! The camera fixture: frames held in flash, as the sensors would send
//! them, embedded at build time.
//!
//! `build.rs` copies `visible.rgb565` (whole visible frames of
//! [`VISIBLE_FRAME_LEN`] bytes each: RGB565, big-endian words, what the
//! OV5640 sends at 200×160) and `infrared.vospi` (whole Lepton frames of
//! [`vospi::SEGMENTS`] segments of [`SEGMENT_LEN`] bytes each: the VoSPI
//! packets a Lepton 3.5 sends) and `implicit.scene` (the implicit-pose
//! network's input, [`crate::implicit::Scene`]) from the directory named by the environment
//! variable `ORBPOSE_VIPE_FIXTURE` into `OUT_DIR`, or writes empty files
//! there when it is unset; this module embeds them with `include_bytes!`.
//! The QEMU tests (`orbpose-tests`) render the scenes deterministically and
//! build the board bins with the variable set; the simulated DMA
//! peripheral then hands these bytes to the frame loop exactly as DCMI and
//! SPI would.
//!
//! The weights are not part of the fixture: the boards run the shipped
//! blobs of `orbpose-weights`.

use orbpose_core::vospi;

use crate::frame_loop::{SEGMENT_LEN, VISIBLE_FRAME_LEN};

/// Bytes stored 16-byte aligned.
#[repr(C, align(16))]
pub struct Aligned<const N: usize>(pub [u8; N]);

impl<const N: usize> Aligned<N> {
    /// The bytes.
    #[must_use]
    pub const fn bytes(&self) -> &[u8] {
        &self.0
    }
}

/// The bytes of `OUT_DIR/<file>` in a 16-aligned static.
macro_rules! embed {
    ($file:literal) => {{
        const LEN: usize = include_bytes!(concat!(env!("OUT_DIR"), "/", $file)).len();
        static DATA: Aligned<LEN> = Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/", $file)));
        DATA.bytes()
    }};
}

/// Every visible frame, back to back (empty without a fixture).
pub static VISIBLE_FRAMES: &[u8] = embed!("visible.rgb565");

/// Every IR frame as VoSPI segments, back to back (empty without a
/// fixture).
pub static INFRARED_SEGMENTS: &[u8] = embed!("infrared.vospi");

/// The implicit-pose scene: a fused frame, its camera, a region of
/// interest and its object ([`crate::implicit::Scene::parse`]); empty
/// without one.
pub static IMPLICIT_SCENE: &[u8] = embed!("implicit.scene");

/// Bytes of one IR frame's segments.
pub const INFRARED_FRAME_LEN: usize = vospi::SEGMENTS as usize * SEGMENT_LEN;

/// Scenes in the fixture: whole visible frames that have their IR frame
/// (0 without a fixture).
#[must_use]
pub fn scenes() -> usize {
    (VISIBLE_FRAMES.len() / VISIBLE_FRAME_LEN).min(INFRARED_SEGMENTS.len() / INFRARED_FRAME_LEN)
}

/// Whether the build embedded a fixture (`ORBPOSE_VIPE_FIXTURE` was set).
#[must_use]
pub fn is_present() -> bool {
    scenes() > 0
}

/// The visible frame of scene `k`.
#[must_use]
pub fn visible(k: usize) -> Option<&'static [u8]> {
    VISIBLE_FRAMES.get(k * VISIBLE_FRAME_LEN..(k + 1) * VISIBLE_FRAME_LEN)
}

/// Segment `s` (0-based) of scene `k`'s IR frame.
#[must_use]
pub fn infrared_segment(k: usize, s: usize) -> Option<&'static [u8]> {
    let start = k * INFRARED_FRAME_LEN + s * SEGMENT_LEN;
    INFRARED_SEGMENTS.get(start..start + SEGMENT_LEN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_files_are_aligned_and_whole() {
        for bytes in [VISIBLE_FRAMES, INFRARED_SEGMENTS, IMPLICIT_SCENE] {
            assert!((bytes.as_ptr() as usize).is_multiple_of(16));
        }
        if is_present() {
            assert!(visible(scenes() - 1).is_some() && infrared_segment(scenes() - 1, 3).is_some());
        }
        assert!(visible(scenes()).is_none());
    }
}
