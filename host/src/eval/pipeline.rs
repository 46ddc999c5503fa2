//! The VIPE pipeline that evaluation and `orbpose run` drive, in either
//! precision:
//!
//! - **int8**: the core's [`Vipe`] on weights blobs, byte for byte what the
//!   boards run;
//! - **float**: the candle checkpoints the blobs were quantised from, with
//!   the same pre- and post-processing (the fused V rounded to 8 bits and
//!   recombined by the core's integer HSV, the orientation PMF decoded by the
//!   core's [`orientation::decode_pmf`]), so the two differ by quantisation
//!   alone.
//!
//! The pose network sees the fused image, or, for the paper's input
//! comparison (its Table 5), the visible image or the IR image alone (grey,
//! replicated to three channels) with no fusion network at all.

use std::path::{Path, PathBuf};

use candle_core::{D, Device};
use orbpose_core::model::exec::ValidatedModel;
use orbpose_core::model::pipeline::{PoseEstimate, PoseScaling, Vipe, Workspace, fuse_in_place};
use orbpose_core::model::vipe::{self, GRID_HEIGHT, GRID_WIDTH, ORIENTATION_OUTPUT, XY_OUTPUT, Z_OUTPUT};
use orbpose_core::model::{self, Arch, blob};
use orbpose_core::orientation::{self, Orientation, OrientationGrid};
use orbpose_core::pose::Pose;
use rayon::prelude::*;

use crate::float::FloatNet;
use crate::inspect;
use crate::parity::AlignedBlob;
use crate::train;

/// What the pose network sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Input {
    /// The fused image (the fusion network's V with the visible H and S).
    #[default]
    Fused,
    /// The visible RGB image alone (no fusion network).
    Visible,
    /// The IR image alone, grey in all three channels (no fusion network).
    Infrared,
}

impl Input {
    /// The name used in JSON and on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Fused => "fused",
            Self::Visible => "visible",
            Self::Infrared => "infrared",
        }
    }

    /// The pose network's input for a single-sensor kind (`None` for
    /// [`Input::Fused`], which needs the fusion network).
    #[must_use]
    pub fn single_sensor_image(self, visible: &[u8], infrared: &[u8]) -> Option<Vec<u8>> {
        match self {
            Self::Fused => None,
            Self::Visible => Some(visible.to_vec()),
            Self::Infrared => Some(infrared.iter().flat_map(|&p| [p, p, p]).collect()),
        }
    }

    /// The RGB image a pose network sees for each pair of `data`: fused by
    /// `fusion` (needed for [`Self::Fused`]), or one sensor's image.
    pub fn images(self, data: &train::data::Dataset, fusion: Option<&Fuser>) -> Result<Vec<Vec<u8>>, String> {
        match (self, fusion) {
            (Self::Fused, Some(fuser)) => fuser.images(data),
            (Self::Fused, None) => {
                Err("the fused input needs --fusion CHECKPOINT or --fusion-blob BLOB (or --input visible|infrared)"
                    .into())
            }
            (single, _) => {
                Ok(data.samples.iter().filter_map(|s| single.single_sensor_image(&s.visible, &s.infrared)).collect())
            }
        }
    }
}

/// What fuses the images a pose network sees.
pub enum Fuser {
    /// The float fusion checkpoint (candle), the fused V rounded to 8 bits.
    Float(Box<FloatNet>),
    /// An int8 fusion blob run by the core: the images the pose network
    /// sees on board, which differ from the float network's by its
    /// quantisation.
    Int8(AlignedBlob),
}

impl Fuser {
    /// The fused RGB image of every pair of `data`.
    pub fn images(&self, data: &train::data::Dataset) -> Result<Vec<Vec<u8>>, String> {
        match self {
            Self::Float(net) => train::fused_images(net, data),
            Self::Int8(blob) => fused_images_int8(blob, data),
        }
    }
}

/// The fused RGB image of every pair of `data` as the board makes it: the
/// core's fusion stage ([`fuse_in_place`]) on an int8 fusion blob, the
/// pairs spread over the available cores.
pub fn fused_images_int8(blob: &AlignedBlob, data: &train::data::Dataset) -> Result<Vec<Vec<u8>>, String> {
    let arch = blob_arch(blob, "fusion")?;
    let s = arch.shape(arch.input());
    if (s.h, s.w, s.c) != (data.height, data.width, 2) {
        return Err(format!(
            "the fusion blob takes {}x{} pairs of 2 channels, the data is {}x{}",
            s.w, s.h, data.width, data.height
        ));
    }
    per_worker(&data.samples, |_, part| {
        let mut arena = vec![0i8; vipe::PIPELINE_ARENA];
        let fusion =
            ValidatedModel::new(arch, blob.bytes(), &mut arena).map_err(|e| format!("fusion blob refused: {e}"))?;
        let mut value = vec![0u8; s.h * s.w];
        part.iter()
            .map(|sample| {
                let mut rgb = sample.visible.clone();
                fuse_in_place(&fusion, &sample.infrared, &mut arena, &mut value, &mut rgb)
                    .map_err(|e| format!("pair {}: {e}", sample.index))?;
                Ok(rgb)
            })
            .collect()
    })
}

/// `work(first, chunk)` on one contiguous chunk of `items` per available
/// core (each worker sets up its own arena and validated networks once, as
/// a board does), the results concatenated in the items' order.
fn per_worker<T: Sync, R: Send>(
    items: &[T],
    work: impl Fn(usize, &[T]) -> Result<Vec<R>, String> + Sync,
) -> Result<Vec<R>, String> {
    let size = items.len().div_ceil(rayon::current_num_threads().max(1)).max(1);
    let parts: Vec<Result<Vec<R>, String>> =
        items.par_chunks(size).enumerate().map(|(chunk, part)| work(chunk * size, part)).collect();
    let mut out = Vec::with_capacity(items.len());
    for part in parts {
        out.extend(part?);
    }
    Ok(out)
}

/// Arithmetic of the networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Precision {
    /// The int8 core on weights blobs.
    #[default]
    Int8,
    /// The float checkpoints (candle).
    Float,
}

impl Precision {
    /// The name used in JSON.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Int8 => "int8",
            Self::Float => "float",
        }
    }
}

/// What a pose network sees, for the commands that train, quantise or
/// compare one (`train`, `quantize`, `parity`).
#[derive(Debug, Clone, clap::Args)]
pub struct PoseInputArgs {
    /// The fusion checkpoint whose fused images a pose network sees (for
    /// `--input fused`).
    #[arg(long)]
    pub fusion: Option<PathBuf>,
    /// Description of the fusion checkpoint.
    #[arg(long, default_value = "vipe-fusion")]
    pub fusion_model: String,
    /// Instead of `--fusion`: an int8 fusion blob, run by the core, whose
    /// fused images (those the pose network sees on board) a pose network
    /// sees.
    #[arg(long, conflicts_with = "fusion")]
    pub fusion_blob: Option<PathBuf>,
    /// The fused image, or the visible or IR image alone (the paper's
    /// input comparison and no-fusion ablation).
    #[arg(long, value_enum, default_value_t)]
    pub input: Input,
}

impl PoseInputArgs {
    /// The fusion network of `--fusion` / `--fusion-model` or of
    /// `--fusion-blob`, if given.
    pub fn fuser(&self) -> Result<Option<Fuser>, String> {
        if let Some(p) = &self.fusion_blob {
            return blob_bytes(Some(p), "vipe-fusion.blob").map(|b| Some(Fuser::Int8(b)));
        }
        self.fusion
            .as_deref()
            .map(|p| load_float(&self.fusion_model, p).map(|net| Fuser::Float(Box::new(net))))
            .transpose()
    }
}

/// Which networks to run, from the command line.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PipelineArgs {
    /// int8 (blobs, the core) or float (checkpoints, candle).
    #[arg(long, value_enum, default_value_t)]
    pub precision: Precision,
    /// What the pose network sees; visible and infrared need a pose network
    /// trained on that input (`orbpose train --input`).
    #[arg(long, value_enum, default_value_t)]
    pub input: Input,
    /// Fusion blob (int8; default: the shipped `vipe-fusion.blob`).
    #[arg(long)]
    pub fusion_blob: Option<PathBuf>,
    /// Pose blob (int8; default: the shipped `vipe-pose.blob`).
    #[arg(long)]
    pub pose_blob: Option<PathBuf>,
    /// Fusion checkpoint (float; the shipped one is
    /// `weights/checkpoints/vipe-fusion.safetensors`).
    #[arg(long)]
    pub fusion_checkpoint: Option<PathBuf>,
    /// Pose checkpoint (float; the shipped one is
    /// `weights/checkpoints/vipe-pose.safetensors`).
    #[arg(long)]
    pub pose_checkpoint: Option<PathBuf>,
    /// Description of the fusion checkpoint (float).
    #[arg(long, default_value = "vipe-fusion")]
    pub fusion_model: String,
    /// Description of the pose checkpoint (float).
    #[arg(long, default_value = "vipe-pose")]
    pub pose_model: String,
}

fn blob_bytes(path: Option<&Path>, shipped: &str) -> Result<AlignedBlob, String> {
    match path {
        Some(p) => {
            std::fs::read(p).map(|b| AlignedBlob::new(&b)).map_err(|e| format!("cannot read {}: {e}", p.display()))
        }
        None => orbpose_weights::find(shipped)
            .map(|e| AlignedBlob::new(e.bytes))
            .ok_or_else(|| format!("no shipped `{shipped}`: pass --fusion-blob/--pose-blob")),
    }
}

/// The float network of description `name` (`orbpose inspect`'s names)
/// from a checkpoint.
pub fn load_float(name: &str, path: &Path) -> Result<FloatNet, String> {
    let arch = inspect::arch_by_name(name).ok_or_else(|| format!("unknown model `{name}`"))?;
    FloatNet::load(arch, path, &Device::Cpu).map(|(net, _)| net).map_err(|e| {
        // candle names the first missing or misshapen tensor; say which
        // description the file is.
        let hint = match models_of_checkpoint(path)[..] {
            [] => String::new(),
            [one] => format!(" (it holds `{one}`: pass --model {one})"),
            ref many => format!(" (it fits {})", many.join(", ")),
        };
        format!("cannot load {name} checkpoint {}: {e}{hint}", path.display())
    })
}

/// The known descriptions whose parameters are exactly the tensors of the
/// checkpoint at `path`, names and shapes (empty when none is, or the file
/// does not read). The file is read once; each description's parameters
/// are only built, not loaded.
#[must_use]
pub fn models_of_checkpoint(path: &Path) -> Vec<&'static str> {
    let Ok(tensors) = candle_core::safetensors::load(path, &Device::Cpu) else { return Vec::new() };
    let fits = |arch: &Arch| {
        let varmap = candle_nn::VarMap::new();
        if FloatNet::new(arch, &varmap, 0, &Device::Cpu).is_err() {
            return false;
        }
        let Ok(vars) = varmap.data().lock() else { return false };
        vars.len() == tensors.len()
            && vars.iter().all(|(name, var)| tensors.get(name).is_some_and(|t| t.dims() == var.dims()))
    };
    inspect::MODEL_NAMES.iter().filter(|&&name| inspect::arch_by_name(name).is_some_and(fits)).copied().collect()
}

/// The known description a blob (`what`, for the messages) was exported
/// for, from its checked header (validation checks the rest).
///
/// # Errors
/// A refused header or an unknown description.
pub fn blob_arch(blob: &AlignedBlob, what: &str) -> Result<&'static Arch, String> {
    let hash = blob::arch_hash(blob.bytes()).map_err(|e| format!("{what} blob refused: {e}"))?;
    model::find(hash).ok_or_else(|| format!("{what} blob is for an unknown architecture (hash {hash:016x})"))
}

/// The int8 pipeline: blobs run by the core.
pub struct Int8Pipeline {
    fusion: Option<(&'static Arch, AlignedBlob)>,
    pose: (&'static Arch, AlignedBlob),
    input: Input,
}

/// The float pipeline: checkpoints run by candle.
pub struct FloatPipeline {
    fusion: Option<FloatNet>,
    pose: FloatNet,
    input: Input,
}

/// A pipeline of either precision.
pub enum Pipeline {
    /// The core on blobs.
    Int8(Int8Pipeline),
    /// candle on checkpoints.
    Float(Box<FloatPipeline>),
}

/// Pairs a float batch holds (memory, not results: results are per pair).
const FLOAT_BATCH: usize = 16;

impl PipelineArgs {
    /// The shipped int8 pipeline on fused input.
    #[must_use]
    pub fn shipped() -> Self {
        Self { fusion_model: "vipe-fusion".into(), pose_model: "vipe-pose".into(), ..Self::default() }
    }

    /// Loads (and for int8 validates) the networks.
    pub fn build(&self) -> Result<Pipeline, String> {
        let fused = self.input == Input::Fused;
        match self.precision {
            Precision::Int8 => {
                let pose = blob_bytes(self.pose_blob.as_deref(), "vipe-pose.blob")?;
                let fusion = if fused {
                    let b = blob_bytes(self.fusion_blob.as_deref(), "vipe-fusion.blob")?;
                    Some((blob_arch(&b, "fusion")?, b))
                } else {
                    None
                };
                Ok(Pipeline::Int8(Int8Pipeline { fusion, pose: (blob_arch(&pose, "pose")?, pose), input: self.input }))
            }
            Precision::Float => {
                let load = |name: &str, path: Option<&Path>, flag: &str| -> Result<FloatNet, String> {
                    load_float(name, path.ok_or_else(|| format!("--precision float needs {flag} CHECKPOINT"))?)
                };
                let fusion = if fused {
                    Some(load(&self.fusion_model, self.fusion_checkpoint.as_deref(), "--fusion-checkpoint")?)
                } else {
                    None
                };
                let pose = load(&self.pose_model, self.pose_checkpoint.as_deref(), "--pose-checkpoint")?;
                if fusion.as_ref().is_some_and(|f| f.arch().shape(f.arch().input()).c != 2) {
                    return Err(format!("`{}` is not a fusion network", self.fusion_model));
                }
                Ok(Pipeline::Float(Box::new(FloatPipeline { fusion, pose, input: self.input })))
            }
        }
    }
}

impl Pipeline {
    /// The precision.
    #[must_use]
    pub fn precision(&self) -> Precision {
        match self {
            Self::Int8(_) => Precision::Int8,
            Self::Float(_) => Precision::Float,
        }
    }

    /// The input kind.
    #[must_use]
    pub fn input(&self) -> Input {
        match self {
            Self::Int8(p) => p.input,
            Self::Float(p) => p.input,
        }
    }

    /// Estimates the pose of each `(visible RGB888, IR 8-bit)` pair at the
    /// network grid, calling `f(k, estimate, pose input RGB, fused V)` in
    /// order; the fused V is `None` without a fusion network.
    pub fn each(
        &self,
        pairs: impl IntoIterator<Item = (Vec<u8>, Vec<u8>)>,
        f: impl FnMut(usize, PoseEstimate, &[u8], Option<&[u8]>),
    ) -> Result<(), String> {
        match self {
            Self::Int8(p) => p.each(pairs, f),
            Self::Float(p) => p.each(pairs, f),
        }
    }
}

fn c<T>(r: candle_core::Result<T>) -> Result<T, String> {
    r.map_err(|e| e.to_string())
}

fn check_pair(k: usize, visible: &[u8], infrared: &[u8]) -> Result<(), String> {
    let n = GRID_WIDTH * GRID_HEIGHT;
    if visible.len() != 3 * n || infrared.len() != n {
        return Err(format!("pair {k}: images are not {GRID_WIDTH}x{GRID_HEIGHT} RGB888 + 8-bit IR"));
    }
    Ok(())
}

/// One pair's result, kept until the callback sees it in order.
type Outcome = (PoseEstimate, Vec<u8>, Option<Vec<u8>>);

impl Int8Pipeline {
    /// Runs pairs on the available cores (one validated pipeline and arena
    /// per worker, as many as a board has one), then reports them in order.
    fn each(
        &self,
        pairs: impl IntoIterator<Item = (Vec<u8>, Vec<u8>)>,
        mut f: impl FnMut(usize, PoseEstimate, &[u8], Option<&[u8]>),
    ) -> Result<(), String> {
        let pairs: Vec<(Vec<u8>, Vec<u8>)> = pairs.into_iter().collect();
        for (k, (v, ir)) in pairs.iter().enumerate() {
            check_pair(k, v, ir)?;
        }
        let outcomes = per_worker(&pairs, |first, part| self.run_chunk(first, part))?;
        for (k, (estimate, rgb, fused)) in outcomes.into_iter().enumerate() {
            f(k, estimate, &rgb, fused.as_deref());
        }
        Ok(())
    }

    fn run_chunk(&self, first: usize, pairs: &[(Vec<u8>, Vec<u8>)]) -> Result<Vec<Outcome>, String> {
        let mut arena = vec![0i8; vipe::PIPELINE_ARENA];
        let grid = train::orientation_grid(self.pose.0)?;
        let vipe = Vipe::new(
            self.fusion.as_ref().map(|(arch, blob)| (*arch, blob.bytes())),
            (self.pose.0, self.pose.1.bytes()),
            grid,
            PoseScaling::DEFAULT,
            &mut arena,
        )
        .map_err(|e| format!("weights refused: {e}"))?;
        let n = GRID_WIDTH * GRID_HEIGHT;
        let (mut v, mut rgb, mut scratch) = (vec![0u8; n], vec![0u8; 3 * n], vec![0f32; orientation::MAX_POINTS]);
        let mut ws =
            Workspace { arena: &mut arena, fused_value: &mut v, fused_rgb: &mut rgb, orientation: &mut scratch };
        let mut out = Vec::with_capacity(pairs.len());
        for (j, (visible, infrared)) in pairs.iter().enumerate() {
            let single = self.input.single_sensor_image(visible, infrared);
            let image = single.as_deref().unwrap_or(visible);
            let estimate = vipe.estimate(image, infrared, &mut ws).map_err(|e| format!("pair {}: {e}", first + j))?;
            out.push((estimate, ws.fused_rgb.to_vec(), self.fusion.is_some().then(|| ws.fused_value.to_vec())));
        }
        Ok(out)
    }
}

impl FloatPipeline {
    fn each(
        &self,
        pairs: impl IntoIterator<Item = (Vec<u8>, Vec<u8>)>,
        mut f: impl FnMut(usize, PoseEstimate, &[u8], Option<&[u8]>),
    ) -> Result<(), String> {
        let grid = train::orientation_grid(self.pose.arch())?;
        let mut batch: Vec<(Vec<u8>, Vec<u8>)> = Vec::with_capacity(FLOAT_BATCH);
        let mut k = 0;
        let mut iter = pairs.into_iter().peekable();
        while iter.peek().is_some() {
            batch.clear();
            batch.extend(iter.by_ref().take(FLOAT_BATCH));
            for (j, (v, ir)) in batch.iter().enumerate() {
                check_pair(k + j, v, ir)?;
            }
            let fused: Vec<(Option<Vec<u8>>, Vec<u8>)> = match &self.fusion {
                Some(fusion) => {
                    let refs: Vec<(&[u8], &[u8])> = batch.iter().map(|(v, ir)| (&v[..], &ir[..])).collect();
                    train::fuse(fusion, &refs, GRID_HEIGHT, GRID_WIDTH)?
                        .into_iter()
                        .map(|(v, rgb)| (Some(v), rgb))
                        .collect()
                }
                None => batch
                    .iter()
                    .map(|(v, ir)| (None, self.input.single_sensor_image(v, ir).unwrap_or_else(|| v.clone())))
                    .collect(),
            };
            let images: Vec<u8> = fused.iter().flat_map(|(_, rgb)| rgb.iter().copied()).collect();
            for (j, estimate) in self.estimate_batch(&images, fused.len(), &grid)?.into_iter().enumerate() {
                let (v, rgb) = &fused[j];
                f(k + j, estimate, rgb, v.as_deref());
            }
            k += batch.len();
        }
        Ok(())
    }

    /// The pose of each of `n` RGB888 grid images in `images`.
    fn estimate_batch(&self, images: &[u8], n: usize, grid: &OrientationGrid) -> Result<Vec<PoseEstimate>, String> {
        let x = c(crate::parity::images_to_nchw(images, n, GRID_HEIGHT, GRID_WIDTH, 3, &Device::Cpu))?;
        let acts = c(self.pose.forward(&x, false))?;
        let arch = self.pose.arch();
        let out = |o: usize| -> Result<Vec<Vec<f32>>, String> {
            c(acts.tensors[usize::from(arch.outputs()[o])].flatten_from(1).and_then(|t| t.to_vec2::<f32>()))
        };
        let (xy, z) = (out(XY_OUTPUT)?, out(Z_OUTPUT)?);
        let logits = c(acts.tensors[usize::from(arch.outputs()[ORIENTATION_OUTPUT])].flatten_from(1))?;
        let probs = c(candle_nn::ops::softmax(&logits, D::Minus1).and_then(|t| t.to_vec2::<f32>()))?;
        let s = PoseScaling::DEFAULT;
        let mut out = Vec::with_capacity(n);
        for ((xy, z), p) in xy.iter().zip(&z).zip(&probs) {
            let Orientation { euler, confidence } =
                orientation::decode_pmf(p, grid).map_err(|e| format!("orientation: {e}"))?;
            let (x, y, z) = (xy.first().copied(), xy.get(1).copied(), z.first().copied());
            let (Some(x), Some(y), Some(z)) = (x, y, z) else { return Err("pose head has the wrong width".into()) };
            let translation = [x * s.xy_m, y * s.xy_m, s.z_offset_m + z * s.z_m];
            out.push(PoseEstimate { pose: Pose { translation, euler }, confidence });
        }
        Ok(out)
    }
}
