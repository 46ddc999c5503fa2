//! The implicit-pose network on one region of interest, as the boards run
//! it: crop, int8 network, DP-PnP decode, and the classical baseline on the
//! same maps.
//!
//! [`run`] takes a fused RGB frame at the network grid, a region of
//! interest and the object it holds (a [`Scene`]), and:
//!
//! 0. **detect** (with a detector blob): runs `implicit-detect` on the
//!    frame, decodes its peaks ([`implicit::detections`]) and, when one is
//!    of the scene's class, takes the best one's box at GDR-Net's zoom
//!    ([`ZOOM_SCALE`]) as the region of interest; without one (a miss) the
//!    scene's own region is used and the report says so;
//! 1. **crop**: resamples the ROI to the network's `64 × 64` with
//!    [`orbpose_core::roi::crop_bilinear`] and appends the one-hot class
//!    planes (the input the host trains and evaluates on);
//! 2. **maps**: runs the network's backbone, implicit pyramid and heads
//!    (mask, surface regions, XYZ);
//! 3. **DP-PnP**: the rest of the network, the two-stream head to the 9D
//!    rotation and the scale-invariant translation;
//! 4. **decode**: SVD special orthogonalisation and SITE to an egocentric
//!    pose ([`implicit::decode_pose`]);
//! 5. **EPnP**: the classical baseline on the same maps:
//!    [`implicit::correspondences`] then RANSAC EPnP with Gauss–Newton
//!    refinement ([`pnp::ransac`]), inliers within one output cell, as
//!    `orbpose eval-implicit` scores it;
//! 6. **average**: the network again on the other test-time averaging crops
//!    ([`implicit::averaging_crop`], the ROI shifted by a tenth of its side
//!    or scaled; `crops` of them in all, [`implicit::CROPS`] on the boards), each pose
//!    decoded in its own crop and EPnP on each crop's maps, and the mean of
//!    each over all crops ([`implicit::PoseMean`]);
//! 7. **fuse** ([`implicit::fuse_pose`]): for a class without a symmetry
//!    axis ([`implicit::SYMMETRIC`]), where the two depths agree
//!    ([`pnp::fuse`], CDPN's split), EPnP's mean rotation with the mean of
//!    the two mean translations, else (and for the symmetric class) the
//!    network's mean pose: the estimate `orbpose eval-implicit --crops` reports as
//!    `fused`.
//!
//! and condenses what came out into an [`ImplicitReport`], with the
//! instructions each stage took. Equal reports on the host and a board
//! prove that the board computes, bit for bit, what the host computes.
//!
//! The scene is the fourth fixture file (`implicit.scene`, [`Scene::parse`]):
//! its region of interest is the ground-truth box's, what the host's
//! evaluation crops without a detector. Every buffer is the caller's ([`ImplicitBuffers`]); nothing is
//! allocated and every failure is an [`ImplicitError`] value.

use core::fmt;

use crc::Digest;
use orbpose_core::layout::Shape;
use orbpose_core::model::arch::MAX_LAYERS;
use orbpose_core::model::implicit::{
    self, BOX_OUTPUT, DETECTOR, DecodeError, Detection, DetectorMaps, HEATMAP_OUTPUT, MASK_OUTPUT, OBJECTS, POSE, ROI,
    RT_OUTPUT, SRM_OUTPUT, XYZ_OUTPUT,
};
use orbpose_core::model::pipeline::centre_pixel;
use orbpose_core::model::{ModelError, Plan, TensorQuant, ValidatedModel, blob};
use orbpose_core::pnp::{self, Correspondence, PnpError, PnpSolution};
use orbpose_core::pose::{Camera, RigidPose};
use orbpose_core::roi::{self, Roi, RoiError, ZOOM_SCALE};

use crate::static_buffer::StaticBuffer;
use crate::vipe::CRC32;

/// The shipped blob the boards run (`orbpose-weights`).
pub const BLOB: &str = "implicit-pose.blob";

/// The shipped detector blob, when there is one.
pub const DETECTOR_BLOB: &str = "implicit-detect.blob";

/// The pose networks the boards run: core's list, the shipped description
/// and its variants.
pub use orbpose_core::model::implicit::POSE_VARIANTS;

/// [`POSE_VARIANTS`]' description hashes, worked out by the compiler.
// Compile-time loops: an index out of bounds here fails the build, it
// cannot panic on a board.
#[allow(clippy::indexing_slicing)]
const POSE_HASHES: [u64; POSE_VARIANTS.len()] = {
    let mut hashes = [0; POSE_VARIANTS.len()];
    let mut i = 0;
    while i < POSE_VARIANTS.len() {
        hashes[i] = POSE_VARIANTS[i].hash();
        i += 1;
    }
    hashes
};

const fn same_shape(a: Shape, b: Shape) -> bool {
    a.n == b.n && a.h == b.h && a.w == b.w && a.c == b.c
}

// Every variant reads the input [`run`] writes and gives the outputs it reads.
// A compile-time loop, like POSE_HASHES'.
#[allow(clippy::indexing_slicing)]
const _: () = {
    let mut i = 0;
    while i < POSE_VARIANTS.len() {
        let v = POSE_VARIANTS[i];
        assert!(same_shape(v.shape(v.input()), POSE.shape(POSE.input())), "a pose variant's input differs");
        let outputs = [MASK_OUTPUT, SRM_OUTPUT, XYZ_OUTPUT, RT_OUTPUT];
        let mut k = 0;
        while k < outputs.len() {
            let o = outputs[k];
            assert!(
                same_shape(v.shape(v.output_at(o)), POSE.shape(POSE.output_at(o))),
                "a pose variant's output differs"
            );
            k += 1;
        }
        i += 1;
    }
};

/// Arena bytes of the largest of [`POSE_VARIANTS`] and [`DETECTOR`], which
/// run one after the other in one arena.
// A compile-time loop, like POSE_HASHES'.
#[allow(clippy::indexing_slicing)]
pub const ARENA_LEN: usize = {
    let mut len = Plan::new(&DETECTOR).arena_len();
    let mut i = 0;
    while i < POSE_VARIANTS.len() {
        let pose = Plan::new(POSE_VARIANTS[i]).arena_len();
        if pose > len {
            len = pose;
        }
        i += 1;
    }
    len
};

/// Detections kept per frame ([`implicit::MAX_DETECTIONS`]).
pub const DETECTIONS: usize = implicit::MAX_DETECTIONS;

/// Bytes of the RGB crop.
pub const CROP_LEN: usize = ROI * ROI * 3;

/// Cells per side of the network's maps.
pub const CELLS: usize = POSE.shape(POSE.output_at(MASK_OUTPUT)).h;

/// Most correspondences: one per map cell.
pub const POINTS: usize = CELLS * CELLS;

/// The caller-owned buffers of one run.
#[derive(Debug)]
pub struct ImplicitBuffers<'a> {
    /// The network's arena.
    pub arena: &'a mut [i8; ARENA_LEN],
    /// The RGB crop.
    pub crop: &'a mut [u8; CROP_LEN],
    /// The correspondences of the EPnP baseline.
    pub points: &'a mut [Correspondence; POINTS],
    /// RANSAC's inlier flags.
    pub inliers: &'a mut [bool; POINTS],
    /// The detector's detections.
    pub detections: &'a mut [Detection; DETECTIONS],
}

/// The arena, for [`take_static_buffers`].
static ARENA: StaticBuffer<i8, ARENA_LEN> = StaticBuffer::new([0; ARENA_LEN]);
/// The crop, for [`take_static_buffers`].
static CROP: StaticBuffer<u8, CROP_LEN> = StaticBuffer::new([0; CROP_LEN]);
/// The correspondences, for [`take_static_buffers`].
static POINT_BUFFER: StaticBuffer<Correspondence, POINTS> =
    StaticBuffer::new([Correspondence { object: [0.0; 3], pixel: [0.0; 2] }; POINTS]);
/// The inlier flags, for [`take_static_buffers`].
static INLIERS: StaticBuffer<bool, POINTS> = StaticBuffer::new([false; POINTS]);
/// The detections, for [`take_static_buffers`].
static DETECTION_BUFFER: StaticBuffer<Detection, DETECTIONS> =
    StaticBuffer::new([Detection { object: 0, score: 0.0, bbox: [0.0; 4] }; DETECTIONS]);

/// The buffers as zero-initialised statics (in `.bss`, about 190 KB, and
/// only in a program that calls this): `Some` the first time, `None` after.
pub fn take_static_buffers() -> Option<ImplicitBuffers<'static>> {
    Some(ImplicitBuffers {
        arena: ARENA.take()?,
        crop: CROP.take()?,
        points: POINT_BUFFER.take()?,
        inliers: INLIERS.take()?,
        detections: DETECTION_BUFFER.take()?,
    })
}

/// The object a region of interest holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Its class: the one-hot plane set in the input (below [`OBJECTS`]).
    pub object: u32,
    /// Its diameter, metres (the SITE depth's scale).
    pub diameter: f32,
    /// Half its bounding-box extent per axis, metres (the XYZ map's scale).
    pub half_extent: [f32; 3],
}

/// One frame to run on: the fused RGB image, its camera, the region of
/// interest and its object.
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    /// RGB888, row-major, `camera.width × camera.height`.
    pub image: &'a [u8],
    /// The camera of `image` (its width and height are the image's).
    pub camera: Camera,
    /// The region of interest.
    pub roi: Roi,
    /// What it holds.
    pub target: Target,
}

/// Why a scene file does not parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SceneError {
    /// Shorter than the header.
    Truncated,
    /// The magic is not [`SCENE_MAGIC`].
    Magic,
    /// The image is not `width × height × 3` bytes.
    ImageLength,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Truncated => "scene shorter than its header",
            Self::Magic => "not a scene file (bad magic)",
            Self::ImageLength => "scene image is not width x height x 3 bytes",
        })
    }
}

/// The first four bytes of a scene file.
pub const SCENE_MAGIC: [u8; 4] = *b"OPIS";

/// Bytes of a scene file's header: the magic, `width` and `height` (`u16`),
/// then little-endian `f32`s `fx, fy, cx, cy`, the ROI's `cx, cy, side`,
/// the object class (`u32`), its diameter and half extents; the RGB888
/// image follows.
pub const SCENE_HEADER_LEN: usize = 56;

impl<'a> Scene<'a> {
    /// Reads a scene file (see [`SCENE_HEADER_LEN`]). Values are not
    /// checked here: [`run`] refuses a bad ROI, camera or class.
    ///
    /// # Errors
    /// A [`SceneError`] for a short file, a wrong magic or an image of the
    /// wrong length.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, SceneError> {
        let (header, image) = bytes.split_at_checked(SCENE_HEADER_LEN).ok_or(SceneError::Truncated)?;
        let word = |k: usize| -> [u8; 4] {
            let mut w = [0; 4];
            w.copy_from_slice(header.get(4 * k..4 * k + 4).unwrap_or(&[0; 4]));
            w
        };
        let f = |k: usize| f32::from_le_bytes(word(k));
        if word(0) != SCENE_MAGIC {
            return Err(SceneError::Magic);
        }
        let [w0, w1, h0, h1] = word(1);
        let (width, height) = (u16::from_le_bytes([w0, w1]), u16::from_le_bytes([h0, h1]));
        if image.len() != usize::from(width) * usize::from(height) * 3 {
            return Err(SceneError::ImageLength);
        }
        Ok(Self {
            image,
            camera: Camera { fx: f(2), fy: f(3), cx: f(4), cy: f(5), width: width.into(), height: height.into() },
            roi: Roi { cx: f(6), cy: f(7), side: f(8) },
            target: Target { object: u32::from_le_bytes(word(9)), diameter: f(10), half_extent: [f(11), f(12), f(13)] },
        })
    }

    /// The header of this scene's file ([`Self::parse`] reads it back);
    /// `None` if the camera's size does not fit `u16`.
    #[must_use]
    pub fn header(&self) -> Option<[u8; SCENE_HEADER_LEN]> {
        let c = &self.camera;
        let (width, height) = (u16::try_from(c.width).ok()?, u16::try_from(c.height).ok()?);
        let t = &self.target;
        let mut out = [0u8; SCENE_HEADER_LEN];
        let [w0, w1] = width.to_le_bytes();
        let [h0, h1] = height.to_le_bytes();
        let words: [[u8; 4]; 14] = [
            SCENE_MAGIC,
            [w0, w1, h0, h1],
            c.fx.to_le_bytes(),
            c.fy.to_le_bytes(),
            c.cx.to_le_bytes(),
            c.cy.to_le_bytes(),
            self.roi.cx.to_le_bytes(),
            self.roi.cy.to_le_bytes(),
            self.roi.side.to_le_bytes(),
            t.object.to_le_bytes(),
            t.diameter.to_le_bytes(),
            t.half_extent[0].to_le_bytes(),
            t.half_extent[1].to_le_bytes(),
            t.half_extent[2].to_le_bytes(),
        ];
        for (chunk, w) in out.chunks_exact_mut(4).zip(words) {
            chunk.copy_from_slice(&w);
        }
        Some(out)
    }
}

/// Why a run failed before it produced its maps.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ImplicitError {
    /// The blob was refused, or the network failed.
    Model(ModelError),
    /// The ROI or the image size is unusable.
    Roi(RoiError),
    /// The object class is not one of the network's.
    Object(u32),
    /// The outputs are not the shapes of [`POSE`]'s.
    Shape,
}

impl fmt::Display for ImplicitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Model(e) => write!(f, "model: {e}"),
            Self::Roi(e) => write!(f, "roi: {e}"),
            Self::Object(k) => write!(f, "object class {k} is not below {OBJECTS}"),
            Self::Shape => f.write_str("outputs are not the implicit-pose shapes"),
        }
    }
}

impl From<ModelError> for ImplicitError {
    fn from(e: ModelError) -> Self {
        Self::Model(e)
    }
}

/// Instructions (or whatever the counter counts) of each stage of [`run`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageCounts {
    /// The detector and its decode (0 without one).
    pub detect: u64,
    /// Crop and input planes.
    pub crop: u64,
    /// Backbone, pyramid and the three map heads.
    pub maps: u64,
    /// The DP-PnP head (the layers after the maps).
    pub dp_pnp: u64,
    /// SVD and SITE decode.
    pub decode: u64,
    /// Correspondences and RANSAC EPnP with refinement.
    pub epnp: u64,
    /// The averaging crops after the first: crop, network, decode and EPnP
    /// each (0 with one crop).
    pub averaging: u64,
    /// The network on the first crop, layer by layer: `maps` is the sum
    /// of the layers up to the last map head's, `dp_pnp` the rest's and
    /// the return from the run.
    pub layers: LayerCounts,
    /// The detector, layer by layer (empty without one); `detect` adds
    /// its input planes and the decode of its peaks.
    pub detector_layers: LayerCounts,
}

/// What each layer of one run of a network cost: the counter's step from
/// the end of the layer before (the run's start for the first) to the end
/// of the layer, one count per layer of the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerCounts {
    counts: [u32; MAX_LAYERS],
    len: usize,
}

impl Default for LayerCounts {
    fn default() -> Self {
        Self { counts: [0; MAX_LAYERS], len: 0 }
    }
}

impl LayerCounts {
    /// One count per layer, in the network's order (empty when the
    /// network did not run). A layer's count saturates at `u32::MAX`.
    #[must_use]
    pub fn as_slice(&self) -> &[u32] {
        self.counts.get(..self.len).unwrap_or(&[])
    }

    fn record(&mut self, layer: usize, count: u64) {
        if let Some(slot) = self.counts.get_mut(layer) {
            *slot = u32::try_from(count).unwrap_or(u32::MAX);
            self.len = self.len.max(layer + 1);
        }
    }
}

/// Runs `model` on the input already in `arena`, reading `counter` after
/// every layer, from `start` (the counter's value just before the call);
/// `after(layer, value)` sees each value read.
pub(crate) fn run_counted(
    model: &ValidatedModel<'_>,
    arena: &mut [i8],
    start: u64,
    counter: &mut impl FnMut() -> u64,
    mut after: impl FnMut(usize, u64),
) -> Result<LayerCounts, ModelError> {
    let mut layers = LayerCounts::default();
    let mut last = start;
    model.run_observed(arena, |i, _| {
        let now = counter();
        layers.record(i, now.saturating_sub(last));
        last = now;
        after(i, now);
    })?;
    Ok(layers)
}

/// Where the region of interest came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RoiSource {
    /// The scene's (no detector).
    Scene,
    /// The best detection of the scene's class.
    Detected(Detection),
    /// The detector found none of the scene's class among its `found`
    /// detections; the scene's region was used.
    Missed {
        /// Detections of other classes.
        found: usize,
    },
}

/// What one run produced, condensed for comparison across targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImplicitReport {
    /// Where the region of interest came from.
    pub source: RoiSource,
    /// The region of interest cropped.
    pub roi: Roi,
    /// CRC-32/ISO-HDLC of the raw int8 mask, SRM and XYZ maps, in that
    /// order (two's-complement bytes).
    pub maps_crc: u32,
    /// The raw int8 head: 9 rotation values then 3 SITE values.
    pub rt: [i8; 12],
    /// The network's decoded pose on the region of interest.
    pub network: Result<RigidPose, DecodeError>,
    /// Crops run and averaged, the region of interest's among them: the
    /// count asked for (1 to [`implicit::MAX_CROPS`]) less the averaging
    /// crops that are no valid [`Roi`] (an enlarged crop of a box already
    /// near [`orbpose_core::roi::MAX_SIDE`]).
    pub crops: usize,
    /// The mean of the network's poses over the crops ([`implicit::PoseMean`]);
    /// none when no crop's pose decoded.
    pub averaged: Option<RigidPose>,
    /// The mean of EPnP's poses over the crops, each on its crop's maps;
    /// none when it found none.
    pub epnp_averaged: Option<RigidPose>,
    /// Correspondences the mask marked.
    pub correspondences: usize,
    /// The EPnP baseline on them.
    pub epnp: Result<PnpSolution, PnpError>,
    /// The two means combined ([`implicit::fuse_pose`]); none without a
    /// network mean pose.
    pub fused: Option<RigidPose>,
    /// What each stage cost.
    pub counts: StageCounts,
}

/// The pose network on `blob`, whichever of [`POSE_VARIANTS`] its header
/// names, validated (which runs it once on a zero input) in `arena`.
///
/// # Errors
/// [`ImplicitError::Model`] for a blob that does not validate or was
/// exported for another description.
pub fn validate<'b>(blob: &'b [u8], arena: &mut [i8]) -> Result<ValidatedModel<'b>, ImplicitError> {
    let hash = blob::arch_hash(blob)?;
    let variant = POSE_HASHES.iter().position(|&h| h == hash).and_then(|i| POSE_VARIANTS.get(i));
    let arch = variant.ok_or(ImplicitError::Model(ModelError::ArchHash))?;
    Ok(ValidatedModel::new(arch, blob, arena)?)
}

/// The detector on `blob`, validated in `arena`.
///
/// # Errors
/// [`ImplicitError::Model`] for a blob that does not validate.
pub fn validate_detector<'b>(blob: &'b [u8], arena: &mut [i8]) -> Result<ValidatedModel<'b>, ImplicitError> {
    Ok(ValidatedModel::new(&DETECTOR, blob, arena)?)
}

/// The detector on the scene's frame: where the region of interest comes
/// from.
fn detect(
    detector: &ValidatedModel<'_>,
    scene: &Scene<'_>,
    arena: &mut [i8],
    out: &mut [Detection],
    counter: &mut impl FnMut() -> u64,
    layers: &mut LayerCounts,
) -> Result<RoiSource, ImplicitError> {
    let input = detector.input_mut(arena)?;
    if input.len() != scene.image.len() {
        return Err(ImplicitError::Shape);
    }
    for (slot, &p) in input.iter_mut().zip(scene.image) {
        *slot = centre_pixel(p);
    }
    let start = counter();
    *layers = run_counted(detector, arena, start, counter, |_, _| {})?;
    let (heat, boxes) = (detector.output(arena, HEATMAP_OUTPUT)?, detector.output(arena, BOX_OUTPUT)?);
    let (hq, bq) = (detector.output_quant(HEATMAP_OUTPUT), detector.output_quant(BOX_OUTPUT));
    let grid = DETECTOR.shape(DETECTOR.output_at(HEATMAP_OUTPUT));
    let maps = DetectorMaps { heat, boxes, rows: grid.h, cols: grid.w, objects: grid.c };
    let deq = |q: TensorQuant| move |v| q.dequantize(v);
    let n = implicit::detections(maps, deq(hq), deq(bq), implicit::DETECTION_THRESHOLD, out)
        .map_err(|_| ImplicitError::Shape)?;
    let found = out.get(..n).unwrap_or(&[]);
    // Best first: the first of the scene's class is the best one.
    Ok(match found.iter().find(|d| u32::try_from(d.object).is_ok_and(|k| k == scene.target.object)) {
        Some(d) => RoiSource::Detected(*d),
        None => RoiSource::Missed { found: n },
    })
}

/// Feeds every byte of `tensor` (two's complement) to `digest`.
fn digest_i8(digest: &mut Digest<'_, u32>, tensor: &[i8]) {
    for &q in tensor {
        digest.update(&[q.cast_unsigned()]);
    }
}

/// Crops `roi` from the scene's frame into `crop` and writes the network's
/// input: the crop's pixels and the one-hot plane of `object`.
fn load_crop(
    model: &ValidatedModel<'_>,
    scene: &Scene<'_>,
    roi: &Roi,
    object: usize,
    arena: &mut [i8],
    crop: &mut [u8; CROP_LEN],
) -> Result<(), ImplicitError> {
    let (width, height) = (scene.camera.width as usize, scene.camera.height as usize);
    roi::crop_bilinear(scene.image, width, height, 3, roi, ROI, crop).map_err(ImplicitError::Roi)?;
    let input = model.input_mut(arena)?;
    if input.len() != ROI * ROI * (3 + OBJECTS) {
        return Err(ImplicitError::Shape);
    }
    for (pixel, rgb) in input.chunks_exact_mut(3 + OBJECTS).zip(crop.chunks_exact(3)) {
        for (slot, &p) in pixel.iter_mut().zip(rgb) {
            *slot = centre_pixel(p);
        }
        for (k, slot) in pixel.iter_mut().skip(3).enumerate() {
            *slot = centre_pixel(if k == object { 255 } else { 0 });
        }
    }
    Ok(())
}

/// The network's pose from its RT head after a run on `roi`.
fn decoded(
    model: &ValidatedModel<'_>,
    arena: &[i8],
    roi: &Roi,
    scene: &Scene<'_>,
) -> Result<([i8; 12], Result<RigidPose, DecodeError>), ImplicitError> {
    let rt: [i8; 12] = model.output(arena, RT_OUTPUT)?.try_into().map_err(|_| ImplicitError::Shape)?;
    let q = model.output_quant(RT_OUTPUT);
    Ok((rt, implicit::decode_pose(&rt.map(|v| q.dequantize(v)), roi, &scene.camera, scene.target.diameter)))
}

/// RANSAC EPnP on the correspondences of the maps `model` left in `arena`
/// after a run on `roi` (inliers within one output cell, at least 2 px):
/// how many there were, and the solution.
fn epnp_on_maps(
    model: &ValidatedModel<'_>,
    arena: &[i8],
    roi: &Roi,
    scene: &Scene<'_>,
    points: &mut [Correspondence; POINTS],
    inliers: &mut [bool; POINTS],
) -> Result<(usize, Result<PnpSolution, PnpError>), ImplicitError> {
    let (mask, xyz) = (model.output(arena, MASK_OUTPUT)?, model.output(arena, XYZ_OUTPUT)?);
    let (mq, xq) = (model.output_quant(MASK_OUTPUT), model.output_quant(XYZ_OUTPUT));
    let deq = |q: TensorQuant| move |v| q.dequantize(v);
    let maps = implicit::Maps { mask, xyz, cells: CELLS };
    let n = implicit::correspondences(maps, deq(mq), deq(xq), roi, scene.target.half_extent, points)
        .map_err(|_| ImplicitError::Shape)?;
    let config = implicit::crop_ransac_config(roi, CELLS);
    let (points, inliers) = (points.get(..n).unwrap_or(&[]), inliers.get_mut(..n).unwrap_or(&mut []));
    Ok((n, pnp::ransac(points, &scene.camera, &config, inliers)))
}

/// Runs `model` (one of [`POSE_VARIANTS`], validated) on `scene` in `buffers`, after
/// `detector` (validated [`DETECTOR`]) when given, its pose averaged over
/// `crops` crops (1 to [`implicit::MAX_CROPS`]; more count as the most),
/// reading `counter` between stages.
///
/// # Errors
/// An [`ImplicitError`] for an unusable scene or a failing network; a
/// pose that does not decode and an EPnP that finds none are results in
/// the report, not errors.
pub fn run(
    detector: Option<&ValidatedModel<'_>>,
    model: &ValidatedModel<'_>,
    scene: &Scene<'_>,
    crops: usize,
    buffers: ImplicitBuffers<'_>,
    mut counter: impl FnMut() -> u64,
) -> Result<ImplicitReport, ImplicitError> {
    let ImplicitBuffers { arena, crop, points, inliers, detections } = buffers;
    let object = usize::try_from(scene.target.object).ok().filter(|&k| k < OBJECTS);
    let object = object.ok_or(ImplicitError::Object(scene.target.object))?;
    let td = counter();
    let mut detector_layers = LayerCounts::default();
    let source = match detector {
        Some(d) => {
            detect(d, scene, arena.as_mut_slice(), detections.as_mut_slice(), &mut counter, &mut detector_layers)?
        }
        None => RoiSource::Scene,
    };
    let roi = match source {
        RoiSource::Detected(d) => {
            let [x0, y0, x1, y1] = d.bbox;
            Roi::around_box(x0, y0, x1, y1, ZOOM_SCALE).map_err(ImplicitError::Roi)?
        }
        RoiSource::Scene | RoiSource::Missed { .. } => scene.roi,
    };
    let t0 = counter();
    load_crop(model, scene, &roi, object, arena.as_mut_slice(), crop)?;
    let t1 = counter();

    // The last layer that writes one of the three maps: what follows is
    // the DP-PnP head.
    let arch = model.arch();
    let heads = [MASK_OUTPUT, SRM_OUTPUT, XYZ_OUTPUT].map(|o| arch.output_at(o));
    let last_map = arch.layers().iter().rposition(|l| heads.contains(&l.output)).ok_or(ImplicitError::Shape)?;
    let mut t2 = t1;
    let layers = run_counted(model, arena.as_mut_slice(), t1, &mut counter, |i, now| {
        if i == last_map {
            t2 = now;
        }
    })?;
    let t3 = counter();

    let (rt, network) = decoded(model, arena.as_slice(), &roi, scene)?;
    let t4 = counter();

    let mut maps_crc = CRC32.digest();
    for o in [MASK_OUTPUT, SRM_OUTPUT, XYZ_OUTPUT] {
        digest_i8(&mut maps_crc, model.output(arena, o)?);
    }
    let (n, epnp) = epnp_on_maps(model, arena.as_slice(), &roi, scene, points, inliers)?;
    let t5 = counter();

    // The other crops overwrite the maps: the first crop's are read.
    let crops = crops.clamp(1, implicit::MAX_CROPS);
    let (mut mean, mut epnp_mean) = (implicit::PoseMean::new(), implicit::PoseMean::new());
    if let Ok(pose) = &network {
        mean.add(pose);
    }
    if let Ok(solution) = &epnp {
        epnp_mean.add(&solution.pose);
    }
    let mut ran = 1;
    for shifted in implicit::other_averaging_crops(&roi, crops) {
        ran += 1;
        load_crop(model, scene, &shifted, object, arena.as_mut_slice(), crop)?;
        model.run(arena.as_mut_slice())?;
        if let (_, Ok(pose)) = decoded(model, arena.as_slice(), &shifted, scene)? {
            mean.add(&pose);
        }
        if let (_, Ok(solution)) = epnp_on_maps(model, arena.as_slice(), &shifted, scene, points, inliers)? {
            epnp_mean.add(&solution.pose);
        }
    }
    let (averaged, epnp_averaged) = (mean.mean(), epnp_mean.mean());
    let symmetric = implicit::SYMMETRIC.get(object).copied().unwrap_or(false);
    let fused = averaged.as_ref().map(|n| implicit::fuse_pose(n, epnp_averaged.as_ref(), symmetric));
    let t6 = counter();

    let d = |a: u64, b: u64| b.saturating_sub(a);
    Ok(ImplicitReport {
        source,
        roi,
        maps_crc: maps_crc.finalize(),
        rt,
        network,
        crops: ran,
        averaged,
        epnp_averaged,
        correspondences: n,
        epnp,
        fused,
        counts: StageCounts {
            detect: d(td, t0),
            crop: d(t0, t1),
            maps: d(t1, t2),
            dp_pnp: d(t2, t3),
            decode: d(t3, t4),
            epnp: d(t4, t5),
            averaging: d(t5, t6),
            layers,
            detector_layers,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::boxed::Box;
    use std::vec;
    use std::vec::Vec;

    /// Heap buffers of the right sizes.
    struct HostBuffers {
        arena: Box<[i8; ARENA_LEN]>,
        crop: Box<[u8; CROP_LEN]>,
        points: Box<[Correspondence; POINTS]>,
        inliers: Box<[bool; POINTS]>,
        detections: Box<[Detection; DETECTIONS]>,
    }

    impl HostBuffers {
        fn new() -> Self {
            Self {
                arena: vec![0; ARENA_LEN].into_boxed_slice().try_into().unwrap(),
                crop: Box::new([0; CROP_LEN]),
                points: Box::new([Correspondence { object: [0.0; 3], pixel: [0.0; 2] }; POINTS]),
                inliers: Box::new([false; POINTS]),
                detections: Box::new([Detection { object: 0, score: 0.0, bbox: [0.0; 4] }; DETECTIONS]),
            }
        }

        fn buffers(&mut self) -> ImplicitBuffers<'_> {
            ImplicitBuffers {
                arena: &mut self.arena,
                crop: &mut self.crop,
                points: &mut self.points,
                inliers: &mut self.inliers,
                detections: &mut self.detections,
            }
        }
    }

    const CAMERA: Camera = Camera { fx: 147.0, fy: 209.0, cx: 80.0, cy: 64.0, width: 160, height: 128 };

    /// A scene file: a gradient frame with a bright square, a ROI on it.
    fn scene_file(object: u32, roi: Roi) -> Vec<u8> {
        let image: Vec<u8> = (0..160 * 128 * 3)
            .map(|i| {
                let (p, c) = (i / 3, i % 3);
                let (x, y) = (p % 160, p / 160);
                if (60..100).contains(&x) && (40..90).contains(&y) { 200 + 20 * c as u8 } else { (x + y) as u8 / 4 }
            })
            .collect();
        let scene = Scene {
            image: &image,
            camera: CAMERA,
            roi,
            target: Target { object, diameter: 1.5, half_extent: [0.7, 0.5, 0.4] },
        };
        let mut bytes = scene.header().unwrap().to_vec();
        bytes.extend_from_slice(&image);
        bytes
    }

    fn shipped() -> &'static [u8] {
        orbpose_weights::find(BLOB).expect("the shipped implicit-pose blob").bytes
    }

    #[test]
    fn scene_files_round_trip_and_bad_ones_are_errors() {
        let roi = Roi { cx: 80.0, cy: 65.0, side: 60.0 };
        let bytes = scene_file(2, roi);
        let scene = Scene::parse(&bytes).unwrap();
        assert_eq!(scene.camera, CAMERA);
        assert_eq!(scene.roi, roi);
        assert_eq!(scene.target, Target { object: 2, diameter: 1.5, half_extent: [0.7, 0.5, 0.4] });
        assert_eq!(scene.image, &bytes[SCENE_HEADER_LEN..]);
        assert_eq!(Scene::parse(&bytes[..SCENE_HEADER_LEN - 1]).unwrap_err(), SceneError::Truncated);
        assert_eq!(Scene::parse(&bytes[..bytes.len() - 1]).unwrap_err(), SceneError::ImageLength);
        let mut bad = bytes.clone();
        bad[0] ^= 1;
        assert_eq!(Scene::parse(&bad).unwrap_err(), SceneError::Magic);
        let wide = Scene { camera: Camera { width: 70_000, ..CAMERA }, ..scene };
        assert!(wide.header().is_none());
    }

    #[test]
    fn shipped_blob_runs_and_is_deterministic() {
        let mut host = HostBuffers::new();
        let model = validate(shipped(), host.arena.as_mut_slice()).unwrap();
        let bytes = scene_file(0, Roi { cx: 80.0, cy: 65.0, side: 75.0 });
        let scene = Scene::parse(&bytes).unwrap();
        let mut ticks = 0;
        let first = run(None, &model, &scene, implicit::CROPS, host.buffers(), || {
            ticks += 1;
            ticks
        })
        .unwrap();
        // One counter read after each layer of the first crop's network
        // and one per other stage boundary, seven (the maps' end is their
        // last layer's read).
        let layers = model.arch().layer_count();
        assert_eq!(ticks, 7 + layers as u64);
        let c = &first.counts;
        assert_eq!((c.detect, c.crop, c.decode, c.epnp, c.averaging), (1, 1, 1, 1, 1));
        assert_eq!(c.maps + c.dp_pnp, layers as u64 + 1);
        assert_eq!(c.layers.as_slice(), vec![1; layers]);
        assert!(c.detector_layers.as_slice().is_empty());
        assert_eq!((first.source, first.roi, first.crops), (RoiSource::Scene, scene.roi, implicit::CROPS));
        assert!(first.correspondences <= POINTS);
        // One crop: the same network outputs and EPnP, and the mean is the
        // network's own pose (re-projected onto SO(3)).
        let single = run(None, &model, &scene, 1, host.buffers(), || 0).unwrap();
        assert_eq!(
            (single.rt, single.maps_crc, single.network, single.epnp),
            (first.rt, first.maps_crc, first.network, first.epnp)
        );
        let (network, mean) = (single.network.unwrap(), single.averaged.unwrap());
        assert_eq!(mean.translation, network.translation);
        assert!(orbpose_core::rotation::angle_between(&mean.rotation, &network.rotation) < 1e-3);
        let (epnp, epnp_mean) = (single.epnp.unwrap().pose, single.epnp_averaged.unwrap());
        assert_eq!(epnp_mean.translation, epnp.translation);
        // The shipped crops: means other than the first crop's poses, in
        // front of the camera. (This drawn box is no object: the crops'
        // poses scatter, so how near their means stay to the first is not
        // a property of the code; the QEMU tests' rendered scene gives the
        // errors.)
        let epnp_averaged = first.epnp_averaged.unwrap();
        assert_ne!(epnp_averaged, epnp_mean);
        assert!(epnp_averaged.translation[2] > 0.0, "{epnp_averaged:?} vs {epnp:?}");
        let averaged = first.averaged.unwrap();
        assert_ne!(averaged, mean);
        assert!(averaged.translation[2] > 0.0, "{averaged:?} vs {network:?}");
        assert_eq!(run(None, &model, &scene, 99, host.buffers(), || 0).unwrap().crops, implicit::MAX_CROPS);
        // A box at the largest side: its two enlarged crops are no region
        // of interest, so seven crops ran.
        let bytes = scene_file(0, Roi { cx: 80.0, cy: 65.0, side: roi::MAX_SIDE });
        let huge = Scene::parse(&bytes).unwrap();
        let enlarged = implicit::AVERAGING_CROPS.iter().filter(|c| c.2 > 1.0).count();
        assert_eq!(enlarged, 2);
        let report = run(None, &model, &huge, implicit::CROPS, host.buffers(), || 0).unwrap();
        assert_eq!(report.crops, implicit::CROPS - enlarged);
        // Fused: the mean pose, or EPnP's mean rotation with a translation
        // between the two means.
        let (network, fused) = (averaged, first.fused.unwrap());
        if fused != network {
            let epnp = first.epnp_averaged.unwrap();
            assert_eq!(fused.rotation, epnp.rotation);
            for k in 0..3 {
                let (lo, hi) =
                    (network.translation[k].min(epnp.translation[k]), network.translation[k].max(epnp.translation[k]));
                assert!((lo..=hi).contains(&fused.translation[k]), "{fused:?}");
            }
        }
        // The same scene gives the same report; another class does not.
        let again = run(None, &model, &scene, implicit::CROPS, host.buffers(), || 0).unwrap();
        assert_eq!(ImplicitReport { counts: first.counts, ..again }, first);
        let other = Scene::parse(&scene_file(1, scene.roi)).map(|s| run(None, &model, &s, 1, host.buffers(), || 0));
        assert_ne!(other.unwrap().unwrap().maps_crc, first.maps_crc);
    }

    #[test]
    fn the_detector_picks_the_region_or_says_it_missed() {
        let Some(entry) = orbpose_weights::find(DETECTOR_BLOB) else {
            panic!("no shipped {DETECTOR_BLOB}");
        };
        let mut host = HostBuffers::new();
        let model = validate(shipped(), host.arena.as_mut_slice()).unwrap();
        let detector = validate_detector(entry.bytes, host.arena.as_mut_slice()).unwrap();
        let bytes = scene_file(0, Roi { cx: 80.0, cy: 65.0, side: 75.0 });
        let scene = Scene::parse(&bytes).unwrap();
        let mut ticks = 0;
        let r = run(Some(&detector), &model, &scene, 1, host.buffers(), || {
            ticks += 1;
            ticks
        })
        .unwrap();
        match r.source {
            RoiSource::Detected(d) => {
                assert_eq!(d.object, 0);
                let [x0, y0, x1, y1] = d.bbox;
                assert_eq!(r.roi, Roi::around_box(x0, y0, x1, y1, ZOOM_SCALE).unwrap());
            }
            RoiSource::Missed { found } => {
                assert!(found <= DETECTIONS);
                assert_eq!(r.roi, scene.roi);
            }
            RoiSource::Scene => panic!("the detector did not run"),
        }
        // A frame of another size than the detector's input is refused.
        let small = Scene { image: &scene.image[..3 * 80 * 128], camera: Camera { width: 80, ..CAMERA }, ..scene };
        assert_eq!(run(Some(&detector), &model, &small, 1, host.buffers(), || 0).unwrap_err(), ImplicitError::Shape);
    }

    #[test]
    fn bad_scenes_and_blobs_are_errors() {
        let mut host = HostBuffers::new();
        assert!(matches!(validate(&[], host.arena.as_mut_slice()), Err(ImplicitError::Model(_))));
        let model = validate(shipped(), host.arena.as_mut_slice()).unwrap();
        let roi = Roi { cx: 80.0, cy: 65.0, side: 75.0 };
        let bytes = scene_file(OBJECTS as u32, roi);
        let scene = Scene::parse(&bytes).unwrap();
        assert_eq!(run(None, &model, &scene, 1, host.buffers(), || 0).unwrap_err(), ImplicitError::Object(3));
        for side in [0.0, f32::NAN, -3.0] {
            let bytes = scene_file(0, Roi { side, ..roi });
            let scene = Scene::parse(&bytes).unwrap();
            assert!(matches!(run(None, &model, &scene, 1, host.buffers(), || 0), Err(ImplicitError::Roi(_))), "{side}");
        }
        // A camera whose size disagrees with the image.
        let bytes = scene_file(0, roi);
        let scene = Scene { camera: Camera { width: 100, ..CAMERA }, ..Scene::parse(&bytes).unwrap() };
        assert!(matches!(run(None, &model, &scene, 1, host.buffers(), || 0), Err(ImplicitError::Roi(_))));
    }
}
