//! The implicit-pose networks ("End-to-End Implicit Object Pose
//! Estimation", Sensors 2024, 24(17) 5721), sized for a microcontroller, as
//! [`Arch`] descriptions. GDR-Net's pipeline (Wang et al., CVPR 2021), which
//! the paper builds on: a detector finds each object, its region of interest
//! is cropped from the fused image and resized, and the pose network reads
//! the pose from the crop.
//!
//! - **Detector** ([`detector`]): the fused RGB image `[1, H, W, 3]` through
//!   four stride-2 stages to stride 8; CenterNet-style heads there: a
//!   per-class centre heat map (logits, one channel per object class) and a
//!   box (centre offset within the cell and log width and height, 4
//!   channels). The class and 2D box branches.
//! - **Pose** ([`pose`]): the region of interest `[1, S, S, 3 + K]`: fused RGB
//!   plus one constant plane per object class (one-hot: which of the `K`
//!   objects the crop holds). A backbone of four stride-2 stages (strides 2
//!   to 16), then a top-down feature pyramid to stride 2. At each level the
//!   coarser map is projected to a latent code by a 1×1 convolution,
//!   **queried** at the finer grid by the implicit feature pyramid (I-FPN:
//!   four nearest points and the Fourier codes of their offsets, decoded by
//!   a two-layer 1×1 MLP f_θ), and added to the backbone's map of that level
//!   (the fusion of estimated and original maps). [`Pyramid::Bilinear`] is
//!   the ablation: the latent code bilinearly upsampled and projected by one
//!   1×1 convolution. Heads at stride 2: the visible mask (1 channel), the
//!   surface-region map (SRM, `R + 1` classes with background) and the dense
//!   2D-3D correspondence map (body-frame XYZ, 3 channels, each divided by
//!   the object's half extent).
//! - **DP-PnP** (the pose head, [`Head::DpPnp`]): two streams, one reading
//!   the XYZ map and one the SRM logits with the mask. Each stream is a 1×1
//!   convolution, then two stages of a 3×3 stride-2 convolution with
//!   bidirectional lateral connections (each stream adds a 1×1 projection
//!   of the other) and scSE attention, then a 2×2 max pool. The two streams
//!   are concatenated into a shared fully connected layer, then two heads: a
//!   9D rotation (projected to SO(3) by SVD special orthogonalisation,
//!   [`crate::rotation`]) and a scale-invariant translation (3).
//!   [`Head::Plain`] is the ablation: the same heads regressed from the
//!   pyramid's features by strided convolutions, without the
//!   correspondence maps.

use super::arch::{Arch, Fused, TensorId};
use crate::layout::Shape;
use crate::pnp::{Correspondence, RansacConfig};
use crate::pose::{Camera, Mat3, RigidPose, egocentric};
use crate::roi::Roi;
use crate::rotation::{self, RotationError};

/// Object classes of the built-in scenes: the spacecraft, the rocket body
/// (symmetric about its axis) and the solar-panel fragment.
pub const OBJECTS: usize = 3;
/// Whether each built-in class has a symmetry axis: the rocket body
/// (class 1) has, the spacecraft and the panel fragment have not
/// (`orbpose_host::render::catalogue` records the same; a host test
/// checks it). [`fuse_pose`] reads it on the boards.
pub const SYMMETRIC: [bool; OBJECTS] = [false, true, false];
/// Surface regions of the SRM head (the first `REGIONS` of the renderer's
/// farthest-point keypoints; `REGIONS + 1` classes with the background).
pub const REGIONS: usize = 16;
/// Side of the pose network's square region of interest, pixels.
pub const ROI: usize = 64;

/// How the pyramid brings a coarse map to the next finer level.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pyramid {
    /// The implicit query with `frequencies` Fourier frequencies, decoded by
    /// a two-layer 1×1 MLP.
    Implicit {
        /// `K`: frequencies `π·2^k`, `k < K`.
        frequencies: u8,
    },
    /// Bilinear upsampling and one 1×1 projection (the ablation).
    Bilinear,
}

/// How the pose is read out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Head {
    /// DP-PnP on the XYZ and SRM maps (the paper's TSN).
    DpPnp,
    /// Rotation and translation regressed from the pyramid's features
    /// (the ablation's plain RT head).
    Plain,
}

/// Hyper-parameters of the pose network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoseConfig {
    /// Region-of-interest side (a multiple of 16).
    pub roi: usize,
    /// Object classes (one-hot input planes).
    pub objects: usize,
    /// Surface regions of the SRM head.
    pub regions: usize,
    /// The pyramid's upsampling.
    pub pyramid: Pyramid,
    /// The pose head.
    pub head: Head,
    /// One more 3×3 stride-1 convolution after the backbone's stride-2
    /// ones at strides 4, 8 and 16 (the shipped network underfits: its
    /// backbone is one convolution per scale).
    pub deep: bool,
}

impl PoseConfig {
    /// The default embedded configuration: implicit pyramid with `K = 2`,
    /// DP-PnP.
    pub const DEFAULT: Self = Self {
        roi: ROI,
        objects: OBJECTS,
        regions: REGIONS,
        pyramid: Pyramid::Implicit { frequencies: 2 },
        head: Head::DpPnp,
        deep: false,
    };
}

/// Position of the mask logits in [`Arch::outputs`] of [`pose`].
pub const MASK_OUTPUT: usize = 0;
/// Position of the SRM logits.
pub const SRM_OUTPUT: usize = 1;
/// Position of the XYZ map.
pub const XYZ_OUTPUT: usize = 2;
/// Position of the fused rotation and translation head: 9 rotation values
/// (row-major 3×3, before projection to SO(3)) then 3 translation values.
pub const RT_OUTPUT: usize = 3;

/// One pyramid step: `coarse` to the grid of `skip` (twice as fine), added
/// to it, through a latent code of `latent` channels (and, implicit, an MLP
/// of `hidden` channels).
const fn pyramid_step(
    a: &mut Arch,
    coarse: TensorId,
    skip: TensorId,
    (latent, hidden): (usize, usize),
    pyramid: Pyramid,
) -> TensorId {
    let out = a.shape(skip).c;
    let latent = a.conv(coarse, latent, 1, 1, 1, Fused::None, false);
    let estimated = match pyramid {
        Pyramid::Implicit { frequencies } => {
            let q = a.implicit_query(latent, 2, frequencies);
            let h = a.conv(q, hidden, 1, 1, 1, Fused::Relu, false);
            a.conv(h, out, 1, 1, 1, Fused::None, false)
        }
        Pyramid::Bilinear => {
            let up = a.resize_bilinear(latent, 2);
            a.conv(up, out, 1, 1, 1, Fused::None, false)
        }
    };
    a.add(estimated, skip, Fused::Relu)
}

/// One backbone stage: a 3×3 stride-2 convolution to `c` channels and, if
/// `deep`, a 3×3 stride-1 one after it.
const fn backbone_stage(a: &mut Arch, x: TensorId, c: usize, deep: bool) -> TensorId {
    let y = a.conv(x, c, 3, 2, 1, Fused::Relu, true);
    if deep { a.conv(y, c, 3, 1, 1, Fused::Relu, true) } else { y }
}

/// One DP-PnP stage on both streams: 3×3 stride-2 convolutions to `c`
/// channels, bidirectional lateral 1×1 projections added, scSE.
const fn dp_pnp_stage(a: &mut Arch, xyz: TensorId, srm: TensorId, c: usize) -> (TensorId, TensorId) {
    let x = a.conv(xyz, c, 3, 2, 1, Fused::Relu, true);
    let s = a.conv(srm, c, 3, 2, 1, Fused::Relu, true);
    let from_s = a.conv(s, c, 1, 1, 1, Fused::None, false);
    let from_x = a.conv(x, c, 1, 1, 1, Fused::None, false);
    let x = a.add(x, from_s, Fused::Relu);
    let s = a.add(s, from_x, Fused::Relu);
    (a.scse(x, 4), a.scse(s, 4))
}

/// The pose network for `cfg`.
#[must_use]
pub const fn pose(cfg: PoseConfig) -> Arch {
    let name = match (cfg.pyramid, cfg.head, cfg.deep) {
        (Pyramid::Implicit { .. }, Head::DpPnp, false) => "implicit-pose",
        (Pyramid::Bilinear, Head::DpPnp, false) => "implicit-pose-bilinear",
        (Pyramid::Implicit { .. }, Head::Plain, false) => "implicit-pose-plain-rt",
        (Pyramid::Bilinear, Head::Plain, false) => "implicit-pose-bilinear-plain-rt",
        (Pyramid::Implicit { .. }, Head::DpPnp, true) => "implicit-pose-deep",
        (Pyramid::Bilinear, Head::DpPnp, true) => "implicit-pose-bilinear-deep",
        (Pyramid::Implicit { .. }, Head::Plain, true) => "implicit-pose-plain-rt-deep",
        (Pyramid::Bilinear, Head::Plain, true) => "implicit-pose-bilinear-plain-rt-deep",
    };
    let mut a = Arch::new(name, Shape::new(1, cfg.roi, cfg.roi, 3 + cfg.objects));
    let x = a.input();
    // Backbone: strides 2, 4, 8, 16.
    let c1 = a.conv(x, 16, 3, 2, 1, Fused::Relu, true);
    let c2 = backbone_stage(&mut a, c1, 32, cfg.deep);
    let c3 = backbone_stage(&mut a, c2, 48, cfg.deep);
    let c4 = backbone_stage(&mut a, c3, 64, cfg.deep);
    // (latent, MLP hidden) channels per level.
    let p3 = pyramid_step(&mut a, c4, c3, (24, 48), cfg.pyramid);
    let p2 = pyramid_step(&mut a, p3, c2, (24, 48), cfg.pyramid);
    let p1 = pyramid_step(&mut a, p2, c1, (16, 32), cfg.pyramid);
    let features = a.conv(p1, 32, 3, 1, 1, Fused::Relu, true);
    let mask = a.conv(features, 1, 1, 1, 1, Fused::None, false);
    let srm = a.conv(features, cfg.regions + 1, 1, 1, 1, Fused::None, false);
    let xyz = a.conv(features, 3, 1, 1, 1, Fused::None, false);
    let pooled = match cfg.head {
        Head::DpPnp => {
            let xs = a.conv(xyz, 32, 1, 1, 1, Fused::Relu, false);
            let srm_mask = a.concat(&[srm, mask]);
            let ss = a.conv(srm_mask, 32, 1, 1, 1, Fused::Relu, false);
            let (xs, ss) = dp_pnp_stage(&mut a, xs, ss, 32);
            let (xs, ss) = dp_pnp_stage(&mut a, xs, ss, 64);
            let xs = a.max_pool(xs, 2, 2);
            let ss = a.max_pool(ss, 2, 2);
            a.concat(&[xs, ss])
        }
        Head::Plain => {
            let d = a.conv(p1, 64, 3, 2, 1, Fused::Relu, true);
            let d = a.conv(d, 128, 3, 2, 1, Fused::Relu, true);
            a.max_pool(d, 2, 2)
        }
    };
    // A 1×1 bottleneck keeps the fully connected layer at 512 × 256.
    let pooled = a.conv(pooled, 32, 1, 1, 1, Fused::Relu, false);
    let hidden = a.fully_connected(pooled, 256, Fused::Relu);
    let rt = a.fully_connected(hidden, 12, Fused::None);
    a.output(mask);
    a.output(srm);
    a.output(xyz);
    a.output(rt);
    a
}

/// Hyper-parameters of the detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DetectorConfig {
    /// Input height (a multiple of 8).
    pub height: usize,
    /// Input width (a multiple of 8).
    pub width: usize,
    /// Object classes (heat-map channels).
    pub objects: usize,
}

impl DetectorConfig {
    /// The default: the VIPE grid, the built-in objects.
    pub const DEFAULT: Self =
        Self { height: super::vipe::GRID_HEIGHT, width: super::vipe::GRID_WIDTH, objects: OBJECTS };
}

/// Position of the centre heat-map logits in [`Arch::outputs`] of
/// [`detector`].
pub const HEATMAP_OUTPUT: usize = 0;
/// Position of the box map: per cell, the centre offset in cells (x, y)
/// from the cell's centre and the log of the box width and height in cells
/// ([`decode_box`]).
pub const BOX_OUTPUT: usize = 1;
/// Stride of the detector's output grid.
pub const DETECTOR_STRIDE: usize = 8;

/// The detector for `cfg`.
#[must_use]
pub const fn detector(cfg: DetectorConfig) -> Arch {
    let mut a = Arch::new("implicit-detect", Shape::new(1, cfg.height, cfg.width, 3));
    let x = a.input();
    let c1 = a.conv(x, 16, 3, 2, 1, Fused::Relu, true);
    let c2 = a.conv(c1, 32, 3, 2, 1, Fused::Relu, true);
    let c3 = a.conv(c2, 48, 3, 2, 1, Fused::Relu, true);
    // Context at stride 8: a dilated 3×3 sees 40 px of the input.
    let c4 = a.conv(c3, 48, 3, 1, 2, Fused::Relu, true);
    let c5 = a.conv(c4, 48, 3, 1, 3, Fused::Relu, true);
    let features = a.add(c3, c5, Fused::None);
    let h = a.conv(features, 32, 3, 1, 1, Fused::Relu, false);
    let heat = a.conv(h, cfg.objects, 1, 1, 1, Fused::None, false);
    let boxes = a.conv(h, 4, 1, 1, 1, Fused::None, false);
    a.output(heat);
    a.output(boxes);
    a
}

/// The default pose network.
pub const POSE: Arch = pose(PoseConfig::DEFAULT);
/// The bilinear pyramid (ablation).
pub const POSE_BILINEAR: Arch = pose(PoseConfig { pyramid: Pyramid::Bilinear, ..PoseConfig::DEFAULT });
/// The plain RT head (ablation).
pub const POSE_PLAIN_RT: Arch = pose(PoseConfig { head: Head::Plain, ..PoseConfig::DEFAULT });
/// The bilinear pyramid with the plain RT head (ablation).
pub const POSE_BILINEAR_PLAIN_RT: Arch =
    pose(PoseConfig { pyramid: Pyramid::Bilinear, head: Head::Plain, ..PoseConfig::DEFAULT });
/// The default pose network with a deeper backbone
/// ([`PoseConfig::deep`]).
pub const POSE_DEEP: Arch = pose(PoseConfig { deep: true, ..PoseConfig::DEFAULT });
/// The default detector.
pub const DETECTOR: Arch = detector(DetectorConfig::DEFAULT);

/// The pose network ([`POSE`]) and its variants (bilinear pyramid, plain
/// RT head, both, deeper backbone), told apart by the description hash a
/// blob records: they all read the same input and give the same four
/// outputs, so the boards and the host's evaluation take any of them.
pub const POSE_VARIANTS: [&Arch; 5] = [&POSE, &POSE_BILINEAR, &POSE_PLAIN_RT, &POSE_BILINEAR_PLAIN_RT, &POSE_DEEP];

/// Activation arena budget: as VIPE's, the Cortex-M7's 512 KiB AXI SRAM
/// less room for everything else.
pub const ARENA_BUDGET: usize = super::vipe::ARENA_BUDGET;
/// Multiply-accumulates of the detector plus one pose network run (one
/// object).
pub const MACS_BUDGET: u64 = 60_000_000;

/// Why a pose could not be read from the pose network's output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum DecodeError {
    /// The 9D rotation has no projection to SO(3).
    Rotation(RotationError),
    /// The translation is not finite, or not in front of the camera.
    Translation,
    /// The mask and XYZ maps are not `cells × cells` (and 3 channels), or
    /// the correspondence buffer is shorter than the map.
    Shape,
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Rotation(e) => write!(f, "rotation: {e}"),
            Self::Translation => f.write_str("the translation is not finite or not in front of the camera"),
            Self::Shape => f.write_str("the maps or the correspondence buffer have the wrong size"),
        }
    }
}

/// The scale-invariant translation (SITE, GDR-Net) of an object at `t`
/// (metres) of diameter `diameter` seen in `roi`: the offset of its
/// projected centre from the ROI's centre in ROI sides, and its depth
/// divided by the depth at which its diameter would span the ROI,
/// `z · side / (f_x · diameter)` (about 1.5 for GDR-Net's zoom). All three
/// are of order one whatever the distance. `None` for a point behind the
/// camera or a degenerate ROI or diameter.
#[must_use]
pub fn site(t: [f32; 3], roi: &Roi, camera: &Camera, diameter: f32) -> Option<[f32; 3]> {
    let [u, v] = camera.project(t)?;
    let out = [(u - roi.cx) / roi.side, (v - roi.cy) / roi.side, t[2] * roi.side / (camera.fx * diameter)];
    out.iter().all(|x| x.is_finite()).then_some(out)
}

/// The translation (metres) of a SITE `s` in `roi`; the inverse of
/// [`site`]. `None` unless it is finite and in front of the camera.
#[must_use]
pub fn from_site(s: [f32; 3], roi: &Roi, camera: &Camera, diameter: f32) -> Option<[f32; 3]> {
    let (u, v) = (roi.cx + s[0] * roi.side, roi.cy + s[1] * roi.side);
    let z = s[2] * camera.fx * diameter / roi.side;
    let t = [(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z];
    (t.iter().all(|x| x.is_finite()) && z > 0.0).then_some(t)
}

/// The pose from the pose network's RT output (dequantised) for an object
/// of diameter `diameter` cropped at `roi`: the first 9 values, the
/// allocentric rotation rows first, projected to SO(3) by SVD special
/// orthogonalisation and made egocentric along the translation's ray; the
/// last 3, the [`site`].
///
/// # Errors
/// [`DecodeError::Translation`] for a translation that is not finite or
/// behind the camera; [`DecodeError::Rotation`] if the rotation cannot be
/// projected.
pub fn decode_pose(rt: &[f32; 12], roi: &Roi, camera: &Camera, diameter: f32) -> Result<RigidPose, DecodeError> {
    let [r0, r1, r2, r3, r4, r5, r6, r7, r8, s0, s1, s2] = *rt;
    let t = from_site([s0, s1, s2], roi, camera, diameter).ok_or(DecodeError::Translation)?;
    let m = rotation::from_nine(&[r0, r1, r2, r3, r4, r5, r6, r7, r8]);
    let allo = rotation::special_orthogonalize(&m).map_err(DecodeError::Rotation)?;
    Ok(RigidPose { rotation: egocentric(&allo, t), translation: t })
}

/// Crops of test-time averaging ([`averaging_crop`]): the region of
/// interest, four shifted copies of it and four scaled ones.
pub const MAX_CROPS: usize = 9;
/// The crops the shipped pipeline averages (`orbpose eval-implicit
/// --crops`): on the selection set, float, fused single / multi-object
/// ADD(-S) 88.0 / 45.5 % with one crop, 90.3 / 47.4 % with five (the
/// network's and EPnP's poses averaged), 91.7 / 47.7 % with seven,
/// 92.7 / 48.3 % with nine, the symmetric object's pose the network's in
/// each (README).
pub const CROPS: usize = MAX_CROPS;
const _: () = assert!(CROPS >= 1 && CROPS <= MAX_CROPS);
/// The shift of [`averaging_crop`]'s shifted crops, in ROI sides: within
/// the zoom-in jitter the network is trained on (±25 % of the box, which
/// is ±1/6 of the side at a zoom of 1.5).
pub const CROP_SHIFT: f32 = 0.1;
/// The crops of [`averaging_crop`]: shift right and down in
/// [`CROP_SHIFT`]s, and the side's scale. The ROI, four shifts, then
/// scales in pairs about 1 (×1.15 and ×0.87, ×1.3 and ×0.77: zooms of
/// 1.15 to 1.95 of the box, where training's jitter spans 1.125 to 1.875).
pub const AVERAGING_CROPS: [(f32, f32, f32); MAX_CROPS] = [
    (0.0, 0.0, 1.0),
    (1.0, 0.0, 1.0),
    (-1.0, 0.0, 1.0),
    (0.0, 1.0, 1.0),
    (0.0, -1.0, 1.0),
    (0.0, 0.0, 1.15),
    (0.0, 0.0, 0.87),
    (0.0, 0.0, 1.3),
    (0.0, 0.0, 0.77),
];

/// The `k`-th crop of test-time averaging around `roi`: `k = 0` is `roi`
/// itself, 1 to 4 are `roi` shifted by [`CROP_SHIFT`] sides right, left,
/// down and up, 5 to 8 `roi` with its side scaled by 1.15, 0.87, 1.3 and
/// 0.77 (so the first `k` crops are balanced for odd `k`). The network's
/// pose on each, decoded in its own crop, and EPnP's on each crop's maps
/// are estimates of the same pose with partly separate errors;
/// [`PoseMean`] averages each kind (GDR-Net trains on such shifted and
/// scaled crops, so they are in distribution). `None` for `k ≥`
/// [`MAX_CROPS`] or a crop that is not a valid [`Roi`].
#[must_use]
pub fn averaging_crop(roi: &Roi, k: usize) -> Option<Roi> {
    let (dx, dy, scale) = AVERAGING_CROPS.get(k).copied()?;
    let d = CROP_SHIFT * roi.side;
    Roi::new(roi.cx + dx * d, roi.cy + dy * d, roi.side * scale).ok()
}

/// The averaging crops after the first (`roi` itself) of `crops` in all:
/// [`averaging_crop`] `1..crops`, the invalid ones left out.
pub fn other_averaging_crops(roi: &Roi, crops: usize) -> impl Iterator<Item = Roi> + '_ {
    (1..crops).filter_map(move |k| averaging_crop(roi, k))
}

/// RANSAC's settings for EPnP on the [`correspondences`] of one crop of
/// `cells × cells` cells over `roi`: inliers within one cell (at least
/// 2 px), the correspondences' own resolution. The boards and `orbpose
/// eval-implicit` both use it.
#[must_use]
pub fn crop_ransac_config(roi: &Roi, cells: usize) -> RansacConfig {
    RansacConfig { threshold_px: (roi.side / cells as f32).max(2.0), ..RansacConfig::DEFAULT }
}

/// The mean of several estimates of one pose: the translations' mean and
/// the rotations' chordal L2 mean (the rotation nearest, in the Frobenius
/// norm, to the mean of the matrices: Hartley et al., "Rotation
/// Averaging", IJCV 2013), projected by SVD special orthogonalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMean {
    rotation: Mat3,
    translation: [f32; 3],
    count: u32,
}

impl Default for PoseMean {
    fn default() -> Self {
        Self::new()
    }
}

impl PoseMean {
    /// No estimate yet.
    #[must_use]
    pub const fn new() -> Self {
        Self { rotation: [[0.0; 3]; 3], translation: [0.0; 3], count: 0 }
    }

    /// Adds one estimate.
    pub fn add(&mut self, pose: &RigidPose) {
        for (sum, row) in self.rotation.iter_mut().zip(&pose.rotation) {
            for (s, &v) in sum.iter_mut().zip(row) {
                *s += v;
            }
        }
        for (s, &v) in self.translation.iter_mut().zip(&pose.translation) {
            *s += v;
        }
        self.count = self.count.saturating_add(1);
    }

    /// Estimates added.
    #[must_use]
    pub const fn count(&self) -> u32 {
        self.count
    }

    /// The mean pose; `None` without an estimate or when a sum is not
    /// finite. (Rotations that cancel out, a mean of rank 2 or less, still
    /// give a rotation: one of the nearest, see
    /// [`rotation::special_orthogonalize`].)
    #[must_use]
    pub fn mean(&self) -> Option<RigidPose> {
        if self.count == 0 {
            return None;
        }
        let n = self.count as f32;
        let translation = self.translation.map(|v| v / n);
        let rotation = rotation::special_orthogonalize(&self.rotation).ok()?;
        translation.iter().all(|v| v.is_finite()).then_some(RigidPose { rotation, translation })
    }
}

/// The fused pose of one object: for an object without a symmetry axis
/// the network's (mean) pose and PnP's combined by [`crate::pnp::fuse`]
/// at [`crate::pnp::FUSE_DEPTH_TOLERANCE`]; for a `symmetric` one the
/// network's alone. The XYZ map of an object symmetric about an axis is
/// made canonical about it, and the network shrinks it most (the rocket
/// body's spread is about 0.8 of the truth's, EPnP on it alone scores
/// 17 % ADD-S), so PnP's rotation there costs more than its translation
/// gains: on the selection set (float, five crops) the rocket body's
/// ADD-S was 54.4 % fused, 57.4 % with the network's pose (README).
#[must_use]
pub fn fuse_pose(network: &RigidPose, pnp: Option<&RigidPose>, symmetric: bool) -> RigidPose {
    if symmetric { *network } else { crate::pnp::fuse(network, pnp, crate::pnp::FUSE_DEPTH_TOLERANCE) }
}

/// The mask and XYZ maps of one crop, on a `cells × cells` grid over its
/// region of interest: `mask` one value per cell, `xyz` three (NHWC).
#[derive(Debug, Clone, Copy)]
pub struct Maps<'a, T> {
    /// The mask logits.
    pub mask: &'a [T],
    /// The XYZ map, each axis divided by the object's half extent.
    pub xyz: &'a [T],
    /// Cells per side.
    pub cells: usize,
}

/// The 2D-3D correspondences of one crop, for a classical PnP on the
/// network's maps: the centre of every cell over `roi` whose mask logit is
/// positive, paired with its XYZ estimate scaled back to metres by the
/// object's `half_extent`. The mask is read through `mask_value` and the
/// XYZ map through `xyz_value`, so the float model's outputs and the int8
/// core's (each map with its own
/// [`TensorQuant::dequantize`](super::TensorQuant::dequantize)) go through
/// the same code. Writes the points to the front of `out` and returns how
/// many.
///
/// # Errors
/// [`DecodeError::Shape`] if the mask is not `cells²` long, the XYZ map
/// not three times that, or `out` shorter than the mask.
pub fn correspondences<T: Copy>(
    maps: Maps<'_, T>,
    mask_value: impl Fn(T) -> f32,
    xyz_value: impl Fn(T) -> f32,
    roi: &Roi,
    half_extent: [f32; 3],
    out: &mut [Correspondence],
) -> Result<usize, DecodeError> {
    let Maps { mask, xyz, cells } = maps;
    let n = cells.checked_mul(cells).ok_or(DecodeError::Shape)?;
    if mask.len() != n || xyz.len() != 3 * n || out.len() < n {
        return Err(DecodeError::Shape);
    }
    let mut count = 0;
    for (k, (&m, v)) in mask.iter().zip(xyz.chunks_exact(3)).enumerate() {
        if mask_value(m) <= 0.0 {
            continue;
        }
        let (x, y) = roi.cell_centre(k / cells, k % cells, cells);
        let mut object = [0.0; 3];
        for ((o, &q), h) in object.iter_mut().zip(v).zip(half_extent) {
            *o = xyz_value(q) * h;
        }
        if let Some(slot) = out.get_mut(count) {
            *slot = Correspondence { object, pixel: [x, y] };
            count += 1;
        }
    }
    Ok(count)
}

/// Heat-map logit above which a peak counts as a detection (`sigmoid =
/// 0.1`): what the boards crop from and what `orbpose eval-implicit`
/// scores.
pub const DETECTION_THRESHOLD: f32 = -2.197_224_5;

/// Detections kept per frame, best first.
pub const MAX_DETECTIONS: usize = 16;

/// One detection: an object class, its heat-map logit and its box (pixels
/// of the detector's input, `x1`, `y1` exclusive as the ground truth's).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Detection {
    /// The class (heat-map channel).
    pub object: usize,
    /// The heat-map logit at its peak.
    pub score: f32,
    /// `[x0, y0, x1, y1]`, pixels.
    pub bbox: [f32; 4],
}

/// The box that the box map's four values `b` at cell `(row, col)` of a
/// grid of stride `stride` stand for: centre at `((col + ½ + b₀)·stride,
/// (row + ½ + b₁)·stride)`, width `stride·e^{b₂}`, height `stride·e^{b₃}`
/// (the log sizes are clamped to ±8: a box is never infinite).
#[must_use]
pub fn decode_box(b: [f32; 4], row: usize, col: usize, stride: usize) -> [f32; 4] {
    let s = stride as f32;
    let cx = (col as f32 + 0.5 + b[0]) * s;
    let cy = (row as f32 + 0.5 + b[1]) * s;
    let w = s * libm::expf(b[2].clamp(-8.0, 8.0));
    let h = s * libm::expf(b[3].clamp(-8.0, 8.0));
    [cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h]
}

/// The detector's output maps: `heat` (`rows × cols × objects`, NHWC) and
/// `boxes` (`rows × cols × 4`).
#[derive(Debug, Clone, Copy)]
pub struct DetectorMaps<'a, T> {
    /// Centre heat-map logits.
    pub heat: &'a [T],
    /// The box map.
    pub boxes: &'a [T],
    /// Grid rows.
    pub rows: usize,
    /// Grid columns.
    pub cols: usize,
    /// Classes.
    pub objects: usize,
}

/// CenterNet's decode: every cell whose logit (read through `heat_value`)
/// exceeds `threshold` and is a maximum of its 3×3 neighbourhood in its
/// class (ties go to the first cell in row-major order) is a detection,
/// with the box [`decode_box`] reads there (through `box_value`). The
/// highest-scoring `out.len()` go to `out`, best first; returns how many.
///
/// # Errors
/// [`DecodeError::Shape`] if the maps are not `rows × cols × objects` and
/// `rows × cols × 4`.
pub fn detections<T: Copy>(
    maps: DetectorMaps<'_, T>,
    heat_value: impl Fn(T) -> f32,
    box_value: impl Fn(T) -> f32,
    threshold: f32,
    out: &mut [Detection],
) -> Result<usize, DecodeError> {
    let DetectorMaps { heat, boxes, rows, cols, objects } = maps;
    let cells = rows.checked_mul(cols).ok_or(DecodeError::Shape)?;
    if heat.len() != cells.checked_mul(objects).ok_or(DecodeError::Shape)? || boxes.len() != 4 * cells {
        return Err(DecodeError::Shape);
    }
    let at = |r: usize, c: usize, k: usize| heat.get((r * cols + c) * objects + k).map(|&v| heat_value(v));
    let mut count = 0;
    for (cell, b) in boxes.chunks_exact(4).enumerate() {
        let (r, c) = (cell / cols, cell % cols);
        for k in 0..objects {
            let Some(v) = at(r, c, k).filter(|&v| v > threshold) else { continue };
            let mut peak = true;
            for (dr, dc) in [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)] {
                let (Some(nr), Some(nc)) = (r.checked_add_signed(dr), c.checked_add_signed(dc)) else { continue };
                if nr >= rows || nc >= cols {
                    continue;
                }
                let Some(n) = at(nr, nc, k) else { continue };
                // Earlier cells win ties, so a plateau has one peak.
                let before = (dr, dc) < (0, 0);
                if n > v || (before && n == v) {
                    peak = false;
                }
            }
            if !peak {
                continue;
            }
            let mut values = [0.0f32; 4];
            for (slot, &q) in values.iter_mut().zip(b) {
                *slot = box_value(q);
            }
            let d = Detection { object: k, score: v, bbox: decode_box(values, r, c, DETECTOR_STRIDE) };
            // Insert into the sorted prefix; the lowest falls off a full buffer.
            let pos = out.get(..count).map_or(0, |kept| kept.iter().take_while(|e| e.score >= v).count());
            if pos < out.len() {
                let end = (count + 1).min(out.len());
                if let Some(tail) = out.get_mut(pos..end) {
                    tail.rotate_right(1);
                    if let Some(first) = tail.first_mut() {
                        *first = d;
                    }
                }
                count = end;
            }
        }
    }
    Ok(count)
}

const _: () = assert!(POSE.check().is_ok(), "implicit pose description is malformed");
const _: () = assert!(POSE_BILINEAR.check().is_ok(), "bilinear pose description is malformed");
const _: () = assert!(POSE_PLAIN_RT.check().is_ok(), "plain-RT pose description is malformed");
const _: () = assert!(POSE_BILINEAR_PLAIN_RT.check().is_ok(), "bilinear plain-RT description is malformed");
const _: () = assert!(POSE_DEEP.check().is_ok(), "deep pose description is malformed");
const _: () = assert!(DETECTOR.check().is_ok(), "detector description is malformed");
const _: () = assert!(super::Plan::new(&POSE).arena_len() <= ARENA_BUDGET, "pose arena over budget");
const _: () = assert!(super::Plan::new(&DETECTOR).arena_len() <= ARENA_BUDGET, "detector arena over budget");
const _: () = assert!(DETECTOR.macs() + POSE.macs() <= MACS_BUDGET, "MACs over budget");
const _: () = assert!(DETECTOR.macs() + POSE_DEEP.macs() <= MACS_BUDGET, "deep pose network's MACs over budget");

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;
    use crate::model::Plan;
    use crate::model::vipe::parameter_bytes;

    #[test]
    fn budgets() {
        for a in [&POSE, &POSE_BILINEAR, &POSE_PLAIN_RT, &POSE_BILINEAR_PLAIN_RT, &POSE_DEEP, &DETECTOR] {
            let plan = Plan::new(a);
            std::println!(
                "{}: {} layers, arena {} B (no reuse {} B), {} MACs, {} parameter bytes",
                a.name(),
                a.layer_count(),
                plan.arena_len(),
                plan.tensor_bytes(),
                a.macs(),
                parameter_bytes(a)
            );
            assert!(plan.arena_len() <= ARENA_BUDGET, "{}: arena {}", a.name(), plan.arena_len());
        }
    }

    #[test]
    fn averaging_crops_are_the_roi_four_shifts_and_four_scales_about_it() {
        let roi = Roi { cx: 70.0, cy: 60.0, side: 50.0 };
        assert_eq!(averaging_crop(&roi, 0), Some(roi));
        let crops: std::vec::Vec<Roi> = (0..MAX_CROPS).filter_map(|k| averaging_crop(&roi, k)).collect();
        assert_eq!(crops.len(), MAX_CROPS);
        let (mut sx, mut sy) = (0.0, 0.0);
        for c in &crops[1..5] {
            assert_eq!(c.side, roi.side);
            let shift = libm::hypotf(c.cx - roi.cx, c.cy - roi.cy);
            assert!((shift - CROP_SHIFT * roi.side).abs() < 1e-4, "{c:?}");
            (sx, sy) = (sx + c.cx - roi.cx, sy + c.cy - roi.cy);
        }
        assert!(sx.abs() < 1e-4 && sy.abs() < 1e-4, "the shifts are not balanced: {sx}, {sy}");
        for pair in crops[5..].chunks(2) {
            let [up, down] = pair else { panic!("the scales come in pairs") };
            assert!(up.side > roi.side && down.side < roi.side, "{up:?} {down:?}");
            assert_eq!((up.cx, up.cy, down.cx, down.cy), (roi.cx, roi.cy, roi.cx, roi.cy));
            // Each pair is balanced in log scale to 1 %.
            let log_mean = (libm::logf(up.side / roi.side) + libm::logf(down.side / roi.side)) / 2.0;
            assert!(log_mean.abs() < 0.01, "{up:?} {down:?}");
        }
        assert_eq!(averaging_crop(&roi, MAX_CROPS), None);
        let far = Roi { cx: crate::roi::MAX_CENTRE, ..roi };
        assert_eq!(averaging_crop(&far, 1), None);
    }

    #[test]
    fn a_symmetric_object_keeps_the_network_pose() {
        let network =
            RigidPose { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0, 0.0, 3.0] };
        let turned = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        let pnp = RigidPose { rotation: turned, translation: [0.0, 0.0, 3.1] };
        assert_eq!(fuse_pose(&network, Some(&pnp), true), network);
        let fused = fuse_pose(&network, Some(&pnp), false);
        assert_eq!(fused.rotation, turned);
        assert!((fused.translation[2] - 3.05).abs() < 1e-6, "{fused:?}");
        assert_eq!(SYMMETRIC.iter().filter(|&&s| s).count(), 1);
    }

    #[test]
    fn the_pose_mean_of_symmetric_estimates_is_the_middle() {
        use crate::pose::Euler;
        let centre = Euler { rx: 0.3, ry: -0.5, rz: 1.1 }.to_matrix();
        let turn = |a: f32| {
            let r = Euler { rx: a, ry: 0.0, rz: 0.0 }.to_matrix();
            let mut m = [[0f32; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] = (0..3).map(|k| centre[i][k] * r[k][j]).sum();
                }
            }
            m
        };
        let mut mean = PoseMean::new();
        assert_eq!(mean.mean(), None);
        mean.add(&RigidPose { rotation: turn(0.2), translation: [0.1, -0.2, 3.0] });
        mean.add(&RigidPose { rotation: turn(-0.2), translation: [0.3, 0.0, 3.4] });
        let m = mean.mean().expect("a mean");
        assert_eq!(mean.count(), 2);
        assert!(rotation::angle_between(&m.rotation, &centre) < 1e-3, "{:?}", m.rotation);
        let want = [0.2, -0.1, 3.2];
        assert!(m.translation.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-5), "{:?}", m.translation);
        // One estimate is its own mean.
        let mut one = PoseMean::default();
        let pose = RigidPose { rotation: turn(0.7), translation: [1.0, 2.0, 5.0] };
        one.add(&pose);
        let back = one.mean().expect("a mean");
        assert!(rotation::angle_between(&back.rotation, &pose.rotation) < 1e-3);
        assert_eq!(back.translation, pose.translation);
        one.add(&RigidPose { rotation: pose.rotation, translation: [f32::INFINITY, 0.0, 1.0] });
        assert_eq!(one.mean(), None);
    }

    #[test]
    fn site_round_trips_and_is_scale_invariant() {
        let cam = Camera::VIPE_1920.resampled(160, 128);
        let roi = Roi { cx: 70.0, cy: 60.0, side: 50.0 };
        let t = [-0.2f32, 0.1, 3.0];
        let s = site(t, &roi, &cam, 1.5).expect("in front");
        let back = from_site(s, &roi, &cam, 1.5).expect("finite");
        for (a, b) in back.iter().zip(&t) {
            assert!((a - b).abs() < 1e-5, "{back:?} {t:?}");
        }
        // Twice as far, seen in a ROI half the side around the same centre
        // ray: the same depth term.
        let far = [t[0] * 2.0, t[1] * 2.0, t[2] * 2.0];
        let [u, v] = cam.project(far).expect("in front");
        let small = Roi { cx: u, cy: v, side: 25.0 };
        let s2 = site(far, &small, &cam, 1.5).expect("in front");
        assert!((s2[2] - s[2]).abs() < 1e-5 && s2[0].abs() < 1e-5 && s2[1].abs() < 1e-5, "{s2:?}");
        assert_eq!(site([0.0, 0.0, -1.0], &roi, &cam, 1.5), None);
        assert_eq!(from_site([0.0, 0.0, -1.0], &roi, &cam, 1.5), None);
    }

    #[test]
    fn decode_pose_reads_allocentric_rotation_and_site() {
        use crate::pose::{Euler, allocentric};
        let cam = Camera::VIPE_1920.resampled(160, 128);
        let roi = Roi { cx: 90.0, cy: 40.0, side: 60.0 };
        let truth =
            RigidPose { rotation: Euler { rx: 0.2, ry: -0.4, rz: 0.9 }.to_matrix(), translation: [0.3, -0.4, 2.5] };
        let allo = allocentric(&truth.rotation, truth.translation);
        let s = site(truth.translation, &roi, &cam, 1.2).expect("in front");
        let mut rt = [0.0f32; 12];
        for (slot, v) in rt.iter_mut().zip(allo.iter().flatten().chain(&s)) {
            *slot = *v;
        }
        // A scaled, slightly perturbed 9D output still projects to it.
        for v in rt.iter_mut().take(9) {
            *v *= 1.7;
        }
        let pose = decode_pose(&rt, &roi, &cam, 1.2).expect("decodes");
        assert!(rotation::angle_between(&pose.rotation, &truth.rotation) < 1e-5);
        for (a, b) in pose.translation.iter().zip(&truth.translation) {
            assert!((a - b).abs() < 1e-5);
        }
        rt[0] = f32::NAN;
        assert!(matches!(decode_pose(&rt, &roi, &cam, 1.2), Err(DecodeError::Rotation(_))));
        rt[11] = -1.0;
        assert_eq!(decode_pose(&rt, &roi, &cam, 1.2), Err(DecodeError::Translation));
    }

    #[test]
    fn shapes_follow_the_design() {
        let out = |a: &Arch, o: usize| a.shape(a.outputs()[o]);
        for a in [&POSE, &POSE_BILINEAR, &POSE_PLAIN_RT, &POSE_DEEP] {
            assert_eq!(a.shape(a.input()), Shape::new(1, ROI, ROI, 3 + OBJECTS));
            assert_eq!(out(a, MASK_OUTPUT), Shape::new(1, ROI / 2, ROI / 2, 1));
            assert_eq!(out(a, SRM_OUTPUT), Shape::new(1, ROI / 2, ROI / 2, REGIONS + 1));
            assert_eq!(out(a, XYZ_OUTPUT), Shape::new(1, ROI / 2, ROI / 2, 3));
            assert_eq!(out(a, RT_OUTPUT), Shape::new(1, 1, 1, 12));
        }
        assert_eq!(out(&DETECTOR, HEATMAP_OUTPUT), Shape::new(1, 16, 20, OBJECTS));
        assert_eq!(out(&DETECTOR, BOX_OUTPUT), Shape::new(1, 16, 20, 4));
        // The variants are distinct descriptions (blobs cannot be swapped).
        let hashes =
            [POSE.hash(), POSE_BILINEAR.hash(), POSE_PLAIN_RT.hash(), POSE_BILINEAR_PLAIN_RT.hash(), POSE_DEEP.hash()];
        for (i, a) in hashes.iter().enumerate() {
            for b in &hashes[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }

    #[test]
    fn correspondences_are_the_marked_cells() {
        // A 2×2 grid over a 40-pixel ROI centred at (100, 50): cell centres
        // at 90 / 110 (x) and 40 / 60 (y).
        let roi = Roi { cx: 100.0, cy: 50.0, side: 40.0 };
        let mask = [1.0f32, -1.0, 0.5, 0.0];
        let xyz = [0.5f32, -0.5, 1.0, 9.0, 9.0, 9.0, -1.0, 0.25, 0.0, 9.0, 9.0, 9.0];
        let mut out = [Correspondence { object: [0.0; 3], pixel: [0.0; 2] }; 4];
        let n =
            correspondences(Maps { mask: &mask, xyz: &xyz, cells: 2 }, |v| v, |v| v, &roi, [2.0, 4.0, 0.5], &mut out)
                .unwrap();
        assert_eq!(n, 2);
        assert_eq!(out[0], Correspondence { object: [1.0, -2.0, 0.5], pixel: [90.0, 40.0] });
        assert_eq!(out[1], Correspondence { object: [-2.0, 1.0, 0.0], pixel: [90.0, 60.0] });
        // int8 through a quantisation: zero point 3, so q = 3 is logit 0.
        let q = crate::model::TensorQuant { scale: 0.5, zero_point: 3 };
        let x = crate::model::TensorQuant { scale: 0.25, zero_point: 1 };
        let deq = |q: crate::model::TensorQuant| move |v| q.dequantize(v);
        let n = correspondences(
            Maps { mask: &[4i8, 3, 2, 127], xyz: &[5i8; 12], cells: 2 },
            deq(q),
            deq(x),
            &roi,
            [1.0; 3],
            &mut out,
        );
        assert_eq!(n, Ok(2));
        assert_eq!(out[1].pixel, [110.0, 60.0]);
        assert_eq!(out[1].object, [1.0; 3]);
        for (m, x, buf) in [(&mask[..3], &xyz[..], 4), (&mask[..], &xyz[..11], 4), (&mask[..], &xyz[..], 3)] {
            let r = correspondences(Maps { mask: m, xyz: x, cells: 2 }, |v| v, |v| v, &roi, [1.0; 3], &mut out[..buf]);
            assert_eq!(r, Err(DecodeError::Shape));
        }
    }

    #[test]
    fn boxes_decode_from_cell_offsets_and_log_sizes() {
        let b = decode_box([0.0, 0.0, 0.0, 0.0], 0, 0, 8);
        assert_eq!(b, [0.0, 0.0, 8.0, 8.0]);
        let b = decode_box([0.25, -0.5, 2f32.ln(), 0.5f32.ln()], 3, 4, 8);
        // centre (4.75 · 8, 3 · 8) = (38, 24); 16 × 4.
        for (a, e) in b.iter().zip([30.0, 22.0, 46.0, 26.0]) {
            assert!((a - e).abs() < 1e-4, "{b:?}");
        }
        assert!(decode_box([0.0, 0.0, f32::INFINITY, 100.0], 0, 0, 8).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn detections_are_the_peaks_best_first() {
        // 3 rows × 4 columns, 2 classes.
        let (rows, cols, objects) = (3, 4, 2);
        let mut heat = [-5.0f32; 24];
        let set = |heat: &mut [f32; 24], r: usize, c: usize, k: usize, v: f32| heat[(r * cols + c) * objects + k] = v;
        set(&mut heat, 0, 0, 0, 2.0); // a peak of class 0
        set(&mut heat, 1, 1, 0, 1.0); // its neighbour: not a peak
        set(&mut heat, 2, 3, 0, 3.0); // the best
        set(&mut heat, 1, 2, 1, 0.5); // a plateau of class 1: the first cell wins
        set(&mut heat, 1, 3, 1, 0.5);
        set(&mut heat, 0, 3, 1, -1.0); // below the threshold
        let mut boxes = [0.0f32; 48];
        boxes[4 * (2 * cols + 3) + 2] = 1f32.ln() + 1.0; // wider box at (2, 3)
        let maps = DetectorMaps { heat: &heat, boxes: &boxes, rows, cols, objects };
        let mut out = [Detection { object: 9, score: 0.0, bbox: [0.0; 4] }; 5];
        let n = detections(maps, |v| v, |v| v, 0.0, &mut out).unwrap();
        assert_eq!(n, 3);
        let found: std::vec::Vec<(usize, f32)> = out[..n].iter().map(|d| (d.object, d.score)).collect();
        assert_eq!(found, [(0, 3.0), (0, 2.0), (1, 0.5)]);
        assert_eq!(out[2].bbox, decode_box([0.0; 4], 1, 2, DETECTOR_STRIDE));
        let w = out[0].bbox[2] - out[0].bbox[0];
        assert!((w - 8.0 * 1f32.exp()).abs() < 1e-4, "{:?}", out[0]);
        // A short buffer keeps the best.
        let n = detections(maps, |v| v, |v| v, 0.0, &mut out[..2]).unwrap();
        assert_eq!((n, out[0].score, out[1].score), (2, 3.0, 2.0));
        // Shapes.
        let bad = DetectorMaps { rows: 4, ..maps };
        assert_eq!(detections(bad, |v| v, |v| v, 0.0, &mut out), Err(DecodeError::Shape));
        let bad = DetectorMaps { boxes: &boxes[..47], ..maps };
        assert_eq!(detections(bad, |v| v, |v| v, 0.0, &mut out), Err(DecodeError::Shape));
    }
}
