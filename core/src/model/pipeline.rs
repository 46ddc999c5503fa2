//! The VIPE pipeline on one registered frame pair at the network grid:
//!
//! ```text
//! visible RGB888 ──max──> V ─┐
//! IR (8-bit) ────────────────┴─> fusion net (int8) ─> fused V
//! visible RGB888 with V replaced by the fused V ─> pose net (int8)
//!   ─> XY, Z (dequantised, scaled to metres) and orientation logits
//!   ─> soft-classification decode ─> Euler angles + confidence
//! ```
//!
//! Images enter the networks as `q = pixel − 128` (real value
//! `(pixel − 128) / 255`, zero point 0): the host quantiser's convention.
//! The fused V leaves the fusion net's sigmoid at scale 1/256, zero point
//! −128, and becomes an 8-bit value `round(255 (q + 128) / 256)`.

use core::fmt;

use super::arch::Arch;
use super::blob::ModelError;
use super::exec::ValidatedModel;
use super::vipe::{FUSED_OUTPUT, ORIENTATION_OUTPUT, XY_OUTPUT, Z_OUTPUT};
use crate::color::{self, ColorError};
use crate::orientation::{self, Orientation, OrientationError, OrientationGrid};
use crate::pose::Pose;

/// How the pose network's XY and Z outputs map to metres: the training
/// targets are `x / xy_m`, `y / xy_m` and `(z − z_offset_m) / z_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoseScaling {
    /// Metres per unit of the XY outputs.
    pub xy_m: f32,
    /// Depth at output 0, metres.
    pub z_offset_m: f32,
    /// Metres per unit of the Z output.
    pub z_m: f32,
}

impl PoseScaling {
    /// Targets at 2–4 m: Z output 0 is 3 m, ±1 is ±1 m; XY in metres.
    pub const DEFAULT: Self = Self { xy_m: 1.0, z_offset_m: 3.0, z_m: 1.0 };
}

/// The result for one frame pair.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoseEstimate {
    /// Position (metres, camera frame) and Euler angles.
    pub pose: Pose,
    /// Orientation confidence in `[0, 1]` (see [`crate::orientation`]).
    pub confidence: f32,
}

/// Why the pipeline could not run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum PipelineError {
    /// A network refused its blob, arena or input.
    Model(ModelError),
    /// The two networks do not fit together or the images have the wrong
    /// size.
    Shape,
    /// A colour buffer has the wrong length.
    Color(ColorError),
    /// The orientation output cannot be decoded (degenerate PMF).
    Orientation(OrientationError),
}

impl fmt::Display for PipelineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Model(e) => write!(f, "model: {e}"),
            Self::Shape => f.write_str("networks or images have mismatched shapes"),
            Self::Color(e) => write!(f, "colour: {e}"),
            Self::Orientation(e) => write!(f, "orientation: {e}"),
        }
    }
}

impl core::error::Error for PipelineError {}

impl From<ModelError> for PipelineError {
    fn from(e: ModelError) -> Self {
        Self::Model(e)
    }
}

impl From<ColorError> for PipelineError {
    fn from(e: ColorError) -> Self {
        Self::Color(e)
    }
}

impl From<OrientationError> for PipelineError {
    fn from(e: OrientationError) -> Self {
        Self::Orientation(e)
    }
}

/// Buffers of one pipeline run, all caller-owned (statics in firmware).
#[derive(Debug)]
pub struct Workspace<'a> {
    /// At least the larger of the two networks' arenas.
    pub arena: &'a mut [i8],
    /// One byte per grid pixel: the fused V.
    pub fused_value: &'a mut [u8],
    /// One byte per grid pixel and channel: the recombined RGB image.
    pub fused_rgb: &'a mut [u8],
    /// M³ floats for the orientation decode.
    pub orientation: &'a mut [f32],
}

/// Raw int8 outputs of the last run, for parity checks.
#[derive(Debug, Clone, Copy)]
pub struct RawOutputs<'a> {
    /// XY head.
    pub xy: &'a [i8],
    /// Z head.
    pub z: &'a [i8],
    /// Orientation logits.
    pub logits: &'a [i8],
}

/// Both networks, validated, and how to read their outputs.
#[derive(Debug, Clone)]
pub struct Vipe<'a> {
    fusion: Option<ValidatedModel<'a>>,
    pose: ValidatedModel<'a>,
    grid: OrientationGrid,
    scaling: PoseScaling,
}

/// An 8-bit pixel as the int8 input every network here reads:
/// `q = pixel − 128` (the input quantisation `scale 1/255`, zero point
/// −128 that the quantiser gives image inputs).
#[must_use]
pub fn centre_pixel(p: u8) -> i8 {
    p.wrapping_sub(128).cast_signed()
}

/// The fusion stage on its own, as [`Vipe`] runs it: `rgb` holds the
/// visible RGB888 image on entry and the fused one (the fused V with the
/// visible H and S) on exit, `value` receives the fused V; `infrared` is the
/// 8-bit IR image. `fusion` is a validated fusion network
/// (`[1, H, W, 2] → [1, H, W, 1]`, sigmoid output) and `arena` its arena.
///
/// # Errors
/// [`PipelineError::Shape`] unless the network maps two channels of
/// `pixels` to one of the same size and `infrared` and `value` are
/// `pixels` long and `rgb` `3 · pixels`; the network's errors.
pub fn fuse_in_place(
    fusion: &ValidatedModel<'_>,
    infrared: &[u8],
    arena: &mut [i8],
    value: &mut [u8],
    rgb: &mut [u8],
) -> Result<(), PipelineError> {
    let arch = fusion.arch();
    let s = arch.shape(arch.input());
    let n = s.h * s.w;
    let out = arch.outputs().get(FUSED_OUTPUT).map(|&t| arch.shape(t));
    if s.c != 2
        || out.map(|o| (o.h, o.w, o.c)) != Some((s.h, s.w, 1))
        || infrared.len() != n
        || value.len() != n
        || rgb.len() != 3 * n
    {
        return Err(PipelineError::Shape);
    }
    color::rgb_to_value(rgb, value)?;
    let input = fusion.input_mut(arena)?;
    for ((pair, &v), &ir) in input.chunks_exact_mut(2).zip(value.iter()).zip(infrared) {
        if let [a, b] = pair {
            *a = centre_pixel(v);
            *b = centre_pixel(ir);
        }
    }
    fusion.run(arena)?;
    let fused = fusion.output(arena, FUSED_OUTPUT)?;
    for (v, &q) in value.iter_mut().zip(fused) {
        // Sigmoid output q in -128..=127 is (q + 128) / 256.
        let level = (i32::from(q) + 128) as u32;
        *v = ((level * 255 + 128) / 256) as u8;
    }
    color::replace_value(rgb, value)?;
    Ok(())
}

impl<'a> Vipe<'a> {
    /// Validates the networks (fusion `None`: the "no fusion" ablation,
    /// visible RGB straight into the pose network) and checks that their
    /// shapes chain: fusion `[1, H, W, 2] → [1, H, W, 1]`, pose `[1, H, W, 3]`
    /// with M³ orientation logits for `grid`.
    pub fn new(
        fusion: Option<(&'a Arch, &'a [u8])>,
        pose: (&'a Arch, &'a [u8]),
        grid: OrientationGrid,
        scaling: PoseScaling,
        arena: &mut [i8],
    ) -> Result<Self, PipelineError> {
        let pose_model = ValidatedModel::new(pose.0, pose.1, arena)?;
        let p = pose.0;
        let ps = p.shape(p.input());
        let logits = p.outputs().get(ORIENTATION_OUTPUT).map(|&t| p.shape(t).elements());
        if ps.c != 3 || logits != Some(Ok(grid.num_points())) || p.output_count() != 3 {
            return Err(PipelineError::Shape);
        }
        let fusion_model = match fusion {
            Some((arch, blob)) => {
                let fs = arch.shape(arch.input());
                let out = arch.outputs().get(FUSED_OUTPUT).map(|&t| arch.shape(t));
                if (fs.h, fs.w, fs.c) != (ps.h, ps.w, 2) || out.map(|s| (s.h, s.w, s.c)) != Some((ps.h, ps.w, 1)) {
                    return Err(PipelineError::Shape);
                }
                Some(ValidatedModel::new(arch, blob, arena)?)
            }
            None => None,
        };
        Ok(Self { fusion: fusion_model, pose: pose_model, grid, scaling })
    }

    /// Pixels of the network grid.
    #[must_use]
    pub fn pixels(&self) -> usize {
        let s = self.pose.arch().shape(self.pose.arch().input());
        s.h * s.w
    }

    /// The pose network.
    #[must_use]
    pub fn pose_model(&self) -> &ValidatedModel<'a> {
        &self.pose
    }

    /// The fusion network, if any.
    #[must_use]
    pub fn fusion_model(&self) -> Option<&ValidatedModel<'a>> {
        self.fusion.as_ref()
    }

    /// Estimates the pose from a registered pair at the grid: `visible`
    /// RGB888 (`3 * pixels` bytes), `infrared` 8-bit (`pixels` bytes).
    pub fn estimate(
        &self,
        visible: &[u8],
        infrared: &[u8],
        ws: &mut Workspace<'_>,
    ) -> Result<PoseEstimate, PipelineError> {
        if visible.len() != ws.fused_rgb.len() {
            return Err(PipelineError::Shape);
        }
        ws.fused_rgb.copy_from_slice(visible);
        self.estimate_in_place(infrared, ws)
    }

    /// [`Self::estimate`] with the visible image already in
    /// `ws.fused_rgb` (where the fused image replaces it): the same bytes
    /// out, one RGB image less in RAM.
    ///
    /// # Errors
    /// As [`Self::estimate`].
    pub fn estimate_in_place(&self, infrared: &[u8], ws: &mut Workspace<'_>) -> Result<PoseEstimate, PipelineError> {
        self.estimate_in_place_timed(infrared, ws, || 0).map(|(estimate, _)| estimate)
    }

    /// [`Self::estimate_in_place`], reading `now` (any monotonic count:
    /// cycles, instructions retired) around each network: also returns what
    /// the fusion stage (HSV, fusion network, recombination) and the pose
    /// stage (pose network, orientation decode) cost.
    ///
    /// # Errors
    /// As [`Self::estimate`].
    pub fn estimate_in_place_timed(
        &self,
        infrared: &[u8],
        ws: &mut Workspace<'_>,
        mut now: impl FnMut() -> u64,
    ) -> Result<(PoseEstimate, [u64; 2]), PipelineError> {
        let n = self.pixels();
        if infrared.len() != n
            || ws.fused_value.len() != n
            || ws.fused_rgb.len() != 3 * n
            || ws.orientation.len() < self.grid.num_points()
        {
            return Err(PipelineError::Shape);
        }
        let start = now();
        if let Some(fusion) = &self.fusion {
            fuse_in_place(fusion, infrared, ws.arena, ws.fused_value, ws.fused_rgb)?;
        }
        let fused = now();
        let input = self.pose.input_mut(ws.arena)?;
        for (q, &p) in input.iter_mut().zip(ws.fused_rgb.iter()) {
            *q = centre_pixel(p);
        }
        self.pose.run(ws.arena)?;
        let estimate = self.decode(ws)?;
        let done = now();
        Ok((estimate, [fused.saturating_sub(start), done.saturating_sub(fused)]))
    }

    /// The pose network's raw outputs after [`Self::estimate`].
    pub fn raw_outputs<'b>(&self, arena: &'b [i8]) -> Result<RawOutputs<'b>, PipelineError> {
        Ok(RawOutputs {
            xy: self.pose.output(arena, XY_OUTPUT)?,
            z: self.pose.output(arena, Z_OUTPUT)?,
            logits: self.pose.output(arena, ORIENTATION_OUTPUT)?,
        })
    }

    fn decode(&self, ws: &mut Workspace<'_>) -> Result<PoseEstimate, PipelineError> {
        let raw = self.raw_outputs(ws.arena)?;
        let (qxy, qz, ql) = (
            self.pose.output_quant(XY_OUTPUT),
            self.pose.output_quant(Z_OUTPUT),
            self.pose.output_quant(ORIENTATION_OUTPUT),
        );
        let (x, y) = match raw.xy {
            [x, y] => (qxy.dequantize(*x), qxy.dequantize(*y)),
            _ => return Err(PipelineError::Shape),
        };
        let z = match raw.z {
            [z] => qz.dequantize(*z),
            _ => return Err(PipelineError::Shape),
        };
        let Orientation { euler, confidence } =
            orientation::decode_logits(raw.logits, ql.scale, ql.zero_point, &self.grid, ws.orientation)?;
        let s = self.scaling;
        let translation = [x * s.xy_m, y * s.xy_m, s.z_offset_m + z * s.z_m];
        Ok(PoseEstimate { pose: Pose { translation, euler }, confidence })
    }
}
