//! The whole VIPE int8 pipeline on one frame pair, as the boards run it.
//!
//! [`run`] validates the fusion and pose blobs ([`Vipe::new`]), runs
//! [`Vipe::estimate`] on a visible + infrared pair at the network grid and
//! condenses what came out into a [`VipeReport`]: CRCs of the fused V image,
//! of the orientation logits and of their softmax, the raw XY and Z int8
//! values, and the decoded pose. [`report`] is that condensation alone: the
//! frame loop (`crate::frame_loop`) uses it on every frame, and equal
//! reports prove that a board computes, bit for bit, what the host
//! computes.
//!
//! Every buffer is the caller's ([`VipeBuffers`], sized by the constants
//! below; a board takes them from statics with [`take_static_buffers`]);
//! nothing is allocated, and every failure is a [`PipelineError`] value.

use crc::{CRC_32_ISO_HDLC, Crc};
use orbpose_core::model::pipeline::{PipelineError, PoseEstimate, PoseScaling, Vipe, Workspace};
use orbpose_core::model::vipe::{self, FUSION, GRID_HEIGHT, GRID_WIDTH, POSE};
use orbpose_core::orientation::OrientationGrid;

use crate::static_buffer::StaticBuffer;

/// Arena bytes of the pipeline ([`vipe::PIPELINE_ARENA`]): the two networks
/// run one after the other in one arena, so the larger of the two plans.
pub const ARENA_LEN: usize = vipe::PIPELINE_ARENA;

/// Pixels of the network grid (`160 × 128`).
pub const PIXELS: usize = GRID_WIDTH * GRID_HEIGHT;

/// Bytes of a visible RGB888 image at the grid.
pub const VISIBLE_LEN: usize = 3 * PIXELS;

/// Bytes of an 8-bit infrared image at the grid.
pub const INFRARED_LEN: usize = PIXELS;

/// The orientation grid of the default pose network.
pub const GRID: OrientationGrid = OrientationGrid::VIPE;

/// `f32` scratch of the orientation decode: one per grid point (729).
pub const ORIENTATION_LEN: usize = GRID.num_points();

/// The CRC of the report: CRC-32/ISO-HDLC (zlib's `crc32`), as in
/// [`crate::smoke`].
pub const CRC32: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// The caller-owned buffers of one run, each exactly the size it needs.
#[derive(Debug)]
pub struct VipeBuffers<'a> {
    /// The networks' shared arena.
    pub arena: &'a mut [i8; ARENA_LEN],
    /// The fused V image, one byte per pixel.
    pub fused_value: &'a mut [u8; PIXELS],
    /// The recombined RGB image fed to the pose network.
    pub fused_rgb: &'a mut [u8; VISIBLE_LEN],
    /// Scratch of the orientation decode.
    pub orientation: &'a mut [f32; ORIENTATION_LEN],
}

/// The pipeline's arena, for [`take_static_buffers`].
static ARENA: StaticBuffer<i8, ARENA_LEN> = StaticBuffer::new([0; ARENA_LEN]);
/// The fused V image, for [`take_static_buffers`].
static FUSED_VALUE: StaticBuffer<u8, PIXELS> = StaticBuffer::new([0; PIXELS]);
/// The recombined RGB image, for [`take_static_buffers`].
static FUSED_RGB: StaticBuffer<u8, VISIBLE_LEN> = StaticBuffer::new([0; VISIBLE_LEN]);
/// The orientation decode's scratch, for [`take_static_buffers`].
static ORIENTATION: StaticBuffer<f32, ORIENTATION_LEN> = StaticBuffer::new([0.0; ORIENTATION_LEN]);

/// The pipeline's buffers as zero-initialised statics (in `.bss`, about
/// 370 KB of RAM, and only in a program that calls this): `Some` the first
/// time, `None` on every later call.
pub fn take_static_buffers() -> Option<VipeBuffers<'static>> {
    Some(VipeBuffers {
        arena: ARENA.take()?,
        fused_value: FUSED_VALUE.take()?,
        fused_rgb: FUSED_RGB.take()?,
        orientation: ORIENTATION.take()?,
    })
}

/// What one pipeline run produced, condensed for comparison across targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VipeReport {
    /// CRC-32/ISO-HDLC of the fused V image (one byte per pixel) after the
    /// run.
    pub fused_crc: u32,
    /// The raw int8 XY outputs of the pose network.
    pub xy: [i8; 2],
    /// The raw int8 Z output of the pose network.
    pub z: i8,
    /// CRC-32/ISO-HDLC of the raw orientation logits (as two's-complement
    /// bytes).
    pub logits_crc: u32,
    /// CRC-32/ISO-HDLC of the orientation PMF (the softmax of the logits
    /// that the decode leaves in the orientation scratch, `f32`
    /// little-endian): covers the floating-point half of the pipeline bit
    /// for bit.
    pub pmf_crc: u32,
    /// The decoded pose and its confidence.
    pub estimate: PoseEstimate,
}

/// Condenses the pipeline's state after [`Vipe::estimate`] returned
/// `estimate` into a [`VipeReport`].
///
/// # Errors
/// [`PipelineError::Shape`] if the pose network's outputs are not the
/// default heads' sizes.
pub fn report(vipe: &Vipe<'_>, workspace: &Workspace<'_>, estimate: PoseEstimate) -> Result<VipeReport, PipelineError> {
    let raw = vipe.raw_outputs(workspace.arena)?;
    let xy = match raw.xy {
        &[x, y] => [x, y],
        _ => return Err(PipelineError::Shape),
    };
    let z = match raw.z {
        &[z] => z,
        _ => return Err(PipelineError::Shape),
    };
    let mut logits = CRC32.digest();
    for &logit in raw.logits {
        logits.update(&[logit.cast_unsigned()]);
    }
    let mut pmf = CRC32.digest();
    for p in workspace.orientation.iter() {
        pmf.update(&p.to_le_bytes());
    }
    Ok(VipeReport {
        fused_crc: CRC32.checksum(workspace.fused_value),
        xy,
        z,
        logits_crc: logits.finalize(),
        pmf_crc: pmf.finalize(),
        estimate,
    })
}

/// Runs the pipeline ([`FUSION`] then [`POSE`], [`OrientationGrid::VIPE`],
/// [`PoseScaling::DEFAULT`]) on `visible` (RGB888, [`VISIBLE_LEN`] bytes)
/// and `infrared` (8-bit, [`INFRARED_LEN`] bytes).
///
/// Both blobs must be 4-byte aligned in memory. A blob that does not
/// validate, an image of the wrong size or a degenerate orientation output
/// is a [`PipelineError`], never a panic.
pub fn run(
    fusion_blob: &[u8],
    pose_blob: &[u8],
    visible: &[u8],
    infrared: &[u8],
    buffers: VipeBuffers<'_>,
) -> Result<VipeReport, PipelineError> {
    let VipeBuffers { arena, fused_value, fused_rgb, orientation } = buffers;
    let vipe = Vipe::new(Some((&FUSION, fusion_blob)), (&POSE, pose_blob), GRID, PoseScaling::DEFAULT, arena)?;
    let mut workspace = Workspace { arena, fused_value, fused_rgb, orientation };
    let estimate = vipe.estimate(visible, infrared, &mut workspace)?;
    report(&vipe, &workspace, estimate)
}

#[cfg(test)]
mod tests {
    use super::*;
    use orbpose_core::model::ModelError;
    use std::boxed::Box;
    use std::vec;
    use std::vec::Vec;

    /// Heap buffers of the right sizes.
    struct HostBuffers {
        arena: Box<[i8; ARENA_LEN]>,
        fused_value: Box<[u8; PIXELS]>,
        fused_rgb: Box<[u8; VISIBLE_LEN]>,
        orientation: Box<[f32; ORIENTATION_LEN]>,
    }

    impl HostBuffers {
        fn new() -> Self {
            Self {
                arena: Box::new([0; ARENA_LEN]),
                fused_value: Box::new([0; PIXELS]),
                fused_rgb: Box::new([0; VISIBLE_LEN]),
                orientation: Box::new([0.0; ORIENTATION_LEN]),
            }
        }

        fn buffers(&mut self) -> VipeBuffers<'_> {
            VipeBuffers {
                arena: &mut self.arena,
                fused_value: &mut self.fused_value,
                fused_rgb: &mut self.fused_rgb,
                orientation: &mut self.orientation,
            }
        }
    }

    #[test]
    fn sizes_are_the_default_descriptions() {
        assert!(ARENA_LEN >= orbpose_core::model::Plan::new(&FUSION).arena_len());
        assert!(ARENA_LEN >= orbpose_core::model::Plan::new(&POSE).arena_len());
        assert_eq!(PIXELS, 160 * 128);
        assert_eq!(ORIENTATION_LEN, 9 * 9 * 9);
    }

    #[test]
    fn bad_blobs_are_errors() {
        let mut host = HostBuffers::new();
        let visible = vec![0u8; VISIBLE_LEN];
        let infrared = vec![0u8; INFRARED_LEN];
        let err = run(&[], &[], &visible, &infrared, host.buffers()).unwrap_err();
        assert!(matches!(err, PipelineError::Model(_)), "{err:?}");
        let words = [0u32; 64];
        let zeros: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let err = run(&zeros, &zeros, &visible, &infrared, host.buffers()).unwrap_err();
        assert!(matches!(err, PipelineError::Model(e) if e != ModelError::Misaligned), "{err:?}");
    }
}
