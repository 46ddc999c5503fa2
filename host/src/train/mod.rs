//! Training of the VIPE networks on BVPE-synth, in two stages as in the
//! paper:
//!
//! 1. **Fusion**, self-supervised: `L = (1 − SSIM(F, V)) + mean|F − max(V, IR)|`
//!    on the visible value channel V and the IR image (both in [0, 1]);
//!    Adam, lr 1e-3, ×0.8 every 7 epochs.
//! 2. **Pose**, fusion frozen: the fused V replaces the visible V (with the
//!    core's integer HSV arithmetic, as on board), and
//!    `L = λ·(MSE(XY) + MSE(Z)) + ξ·CE(logits, soft label)` with ξ = 10, the
//!    soft labels from [`orbpose_core::orientation::soft_label`]; Adam,
//!    lr 1e-4. The paper's `λ` is 1; with XY and Z in metres and errors of
//!    a few hundred millimetres the position terms are then well under 1 % of
//!    the loss, so `--position-weight` can raise them
//!    ([`TrainOptions::position_weight`]).
//!
//! Targets follow [`PoseScaling::DEFAULT`]. Each epoch ends with a
//! checkpoint (safetensors, with a JSON sidecar: epoch, losses, options), so
//! a run can stop at any time and `--resume` continues from the last
//! finished epoch (Adam's moments restart).

pub mod data;
pub mod head;
pub mod init;

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{D, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use indicatif::{ProgressBar, ProgressStyle};
use orbpose_core::color;
use orbpose_core::model::Arch;
use orbpose_core::model::pipeline::PoseScaling;
use orbpose_core::model::vipe::{ORIENTATION_OUTPUT, XY_OUTPUT, Z_OUTPUT};
use orbpose_core::orientation::{self, OrientationGrid, Smoothing};
use rand_core::{Rng, SeedableRng};
use serde_json::json;

use crate::float::FloatNet;
use data::Dataset;

/// Weight of the orientation cross-entropy (the paper's ξ).
pub const XI: f64 = 10.0;

/// Options of one training stage.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// Epochs to reach (counting those of a resumed checkpoint).
    pub epochs: usize,
    /// Pairs per step.
    pub batch: usize,
    /// Initial learning rate.
    pub lr: f64,
    /// Multiply the learning rate by this every `decay_every` epochs.
    pub decay: f64,
    /// Epochs between decays.
    pub decay_every: usize,
    /// Seed of the initial weights and of the shuffling.
    pub seed: u64,
    /// Continue from `checkpoint` if it exists.
    pub resume: bool,
    /// Where the checkpoint lives (`.safetensors`; sidecar `.json`).
    pub checkpoint: PathBuf,
    /// Show a progress bar.
    pub progress: bool,
    /// Pose stage: weight `λ` of the position terms,
    /// `L = λ·(MSE(XY) + MSE(Z)) + ξ·CE`; the paper's loss is `λ = 1`.
    pub position_weight: f64,
    /// Also keep each epoch's checkpoint beside `checkpoint`, as
    /// `<stem>.eNN.safetensors` (and its sidecar), for [`average`].
    pub keep_epochs: bool,
    /// A fresh run (nothing to resume) starts from this checkpoint for the
    /// layers its description shares with the one trained ([`init`]).
    pub init: Option<init::WarmStart>,
}

/// Where [`TrainOptions::keep_epochs`] keeps epoch `epoch`'s checkpoint.
#[must_use]
pub fn epoch_checkpoint(checkpoint: &Path, epoch: usize) -> PathBuf {
    let stem = checkpoint.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    checkpoint.with_file_name(format!("{stem}.e{epoch:02}.safetensors"))
}

/// The element-wise mean of checkpoints of one network (the same tensor
/// names and shapes), written to `out`: averaging the weights of the last
/// epochs of one run (Izmailov et al. 2018, "Averaging Weights Leads to
/// Wider Optima") smooths the epoch-to-epoch wander of a constant learning
/// rate. Batch-norm statistics are averaged with the weights.
pub fn average(inputs: &[PathBuf], out: &Path) -> Result<()> {
    let load = |p: &PathBuf| {
        candle_core::safetensors::load(p, &Device::Cpu).map_err(|e| format!("cannot read {}: {e}", p.display()))
    };
    let (first, rest) = inputs.split_first().ok_or("nothing to average")?;
    let mut sum = load(first)?;
    for p in rest {
        let next = load(p)?;
        if next.len() != sum.len() {
            return Err(format!("{} has {} tensors, {} has {}", p.display(), next.len(), first.display(), sum.len()));
        }
        for (name, acc) in &mut sum {
            let t = next.get(name).ok_or_else(|| format!("{} has no tensor `{name}`", p.display()))?;
            if t.dims() != acc.dims() {
                return Err(format!(
                    "`{name}` is {:?} in {} and {:?} in {}",
                    t.dims(),
                    p.display(),
                    acc.dims(),
                    first.display()
                ));
            }
            *acc = c(acc.add(t))?;
        }
    }
    let n = inputs.len() as f64;
    let mean: std::collections::HashMap<String, Tensor> =
        sum.into_iter().map(|(k, t)| Ok((k, c(t / n)?))).collect::<Result<_>>()?;
    c(candle_core::safetensors::save(&mean, out))
}

/// What a stage did.
#[derive(Debug, Clone)]
pub struct TrainReport {
    /// Epochs finished in total.
    pub epochs: usize,
    /// Mean loss of each epoch.
    pub losses: Vec<f64>,
    /// Seconds this run took.
    pub seconds: f64,
}

type Result<T> = std::result::Result<T, String>;

pub(crate) fn c<T>(r: candle_core::Result<T>) -> Result<T> {
    r.map_err(|e| e.to_string())
}

/// `(pixel − 128) / 255` as NCHW.
pub(crate) fn centred(pixels: &[u8], n: usize, h: usize, w: usize, ch: usize, device: &Device) -> Result<Tensor> {
    c(crate::parity::images_to_nchw(pixels, n, h, w, ch, device))
}

/// `pixel / 255` as `[n, 1, h, w]`.
fn unit(pixels: &[u8], n: usize, h: usize, w: usize, device: &Device) -> Result<Tensor> {
    let v: Vec<f32> = pixels.iter().map(|&p| f32::from(p) / 255.0).collect();
    c(Tensor::from_vec(v, (n, 1, h, w), device))
}

/// Mean SSIM of two `[n, 1, h, w]` images in [0, 1] (11×11 Gaussian window,
/// σ 1.5, C1 = 0.01², C2 = 0.03², zero padding).
pub fn ssim(x: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    let (size, sigma) = (11usize, 1.5f64);
    let g: Vec<f64> = (0..size).map(|i| (-((i as f64 - 5.0).powi(2)) / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f64 = g.iter().sum();
    let window: Vec<f32> = (0..size * size).map(|k| (g[k / size] * g[k % size] / (sum * sum)) as f32).collect();
    let w = Tensor::from_vec(window, (1, 1, size, size), x.device())?;
    let blur = |t: &Tensor| crate::float::conv::conv2d(t, &w, 5, 1, 1);
    let (mx, my) = (blur(x)?, blur(y)?);
    let sxx = (blur(&(x * x)?)? - (&mx * &mx)?)?;
    let syy = (blur(&(y * y)?)? - (&my * &my)?)?;
    let sxy = (blur(&(x * y)?)? - (&mx * &my)?)?;
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let num = (((&mx * &my)? * 2.0)? + c1)?.mul(&((sxy * 2.0)? + c2)?)?;
    let den = (((&mx * &mx)? + (&my * &my)?)? + c1)?.mul(&((sxx + syy)? + c2)?)?;
    (num / den)?.mean_all()
}

/// The epochs a run has behind it: their mean losses, the warm start the
/// first of them began from (JSON null if none), which every later sidecar
/// keeps, and the commands that trained them ([`Run`]s, oldest first).
pub(crate) struct History {
    pub(crate) losses: Vec<f64>,
    init: serde_json::Value,
    runs: Vec<Run>,
}

/// One command's share of a checkpoint's epochs: `first..=last` (1-based).
/// A sidecar written before runs were recorded gives its last command with
/// `first` unknown (`None`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Run {
    first: Option<usize>,
    last: usize,
    command: String,
}

impl Run {
    fn to_json(&self) -> serde_json::Value {
        json!({ "first_epoch": self.first, "last_epoch": self.last, "command": self.command })
    }

    fn from_json(v: &serde_json::Value) -> Option<Self> {
        let first = match &v["first_epoch"] {
            serde_json::Value::Null => None,
            n => Some(usize::try_from(n.as_u64()?).ok()?),
        };
        let last = usize::try_from(v["last_epoch"].as_u64()?).ok()?;
        Some(Self { first, last, command: v["command"].as_str()?.to_owned() })
    }
}

/// The JSON sidecar beside a checkpoint.
pub(crate) fn sidecar_path(checkpoint: &Path) -> PathBuf {
    checkpoint.with_extension("json")
}

/// The history of the checkpoint being resumed, from its sidecar: a
/// missing or unreadable one is an error, as resuming without it would
/// restart the epoch count and the learning-rate schedule.
fn read_sidecar(checkpoint: &Path) -> Result<History> {
    let path = sidecar_path(checkpoint);
    let text = std::fs::read_to_string(&path).map_err(|e| format!("cannot resume: {}: {e}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("cannot resume: {}: {e}", path.display()))?;
    let losses = v["losses"]
        .as_array()
        .and_then(|l| l.iter().map(serde_json::Value::as_f64).collect::<Option<Vec<f64>>>())
        .ok_or_else(|| format!("cannot resume: {} has no list of losses", path.display()))?;
    let runs = match (&v["runs"], v["command"].as_str()) {
        (serde_json::Value::Null, Some(command)) if !losses.is_empty() => {
            vec![Run { first: None, last: losses.len(), command: command.to_owned() }]
        }
        (serde_json::Value::Null, _) => Vec::new(),
        (runs, _) => runs
            .as_array()
            .and_then(|r| r.iter().map(Run::from_json).collect::<Option<Vec<Run>>>())
            .ok_or_else(|| format!("cannot resume: {}: `runs` is not a list of runs", path.display()))?,
    };
    Ok(History { losses, init: v["init"].clone(), runs })
}

/// This process's command line, as the sidecar records it.
fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

fn write_sidecar(opts: &TrainOptions, stage: &str, history: &History, extra: serde_json::Value) -> Result<()> {
    let v = json!({
        "stage": stage,
        "epochs": history.losses.len(),
        "losses": history.losses,
        "init": history.init,
        "batch": opts.batch,
        "lr": opts.lr,
        "decay": opts.decay,
        "decay_every": opts.decay_every,
        "seed": opts.seed,
        "position_weight": opts.position_weight,
        "command": command_line(),
        "runs": history.runs.iter().map(Run::to_json).collect::<Vec<_>>(),
        "extra": extra,
    });
    std::fs::write(sidecar_path(&opts.checkpoint), format!("{v:#}\n")).map_err(|e| e.to_string())
}

/// The network to train: resumed from the checkpoint, or freshly seeded
/// (and then warm-started from [`TrainOptions::init`], if given).
pub(crate) fn start(arch: &Arch, opts: &TrainOptions, device: &Device) -> Result<(FloatNet, VarMap, History)> {
    if opts.resume && opts.checkpoint.is_file() {
        let (net, varmap) = c(FloatNet::load(arch, &opts.checkpoint, device))?;
        return Ok((net, varmap, read_sidecar(&opts.checkpoint)?));
    }
    let varmap = VarMap::new();
    let net = c(FloatNet::new(arch, &varmap, opts.seed, device))?;
    let mut history = History { losses: Vec::new(), init: serde_json::Value::Null, runs: Vec::new() };
    if let Some(warm) = &opts.init {
        let transfer = init::warm_start(&varmap, arch, warm, device)?;
        if opts.progress {
            eprintln!("{}", init::summary(&transfer, &warm.checkpoint));
        }
        let model = crate::inspect::name_of(&warm.arch).unwrap_or("unknown");
        history.init = init::record(warm, &transfer, model);
    }
    Ok((net, varmap, history))
}

pub(crate) fn shuffled(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    order
}

fn bar(opts: &TrainOptions, steps: u64, stage: &str, epoch: usize) -> ProgressBar {
    if !opts.progress {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(steps);
    pb.set_style(
        ProgressStyle::with_template("{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} loss {msg} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_prefix(format!("{stage} epoch {}/{}", epoch + 1, opts.epochs));
    pb
}

/// Runs `step(batch indices) -> loss` over epochs with Adam, decay,
/// checkpoints after each epoch.
pub(crate) fn run_epochs(
    stage: &str,
    n: usize,
    opts: &TrainOptions,
    net: &FloatNet,
    varmap: &VarMap,
    mut history: History,
    mut step: impl FnMut(&[usize]) -> Result<Tensor>,
) -> Result<TrainReport> {
    let started = Instant::now();
    let params = ParamsAdamW { lr: opts.lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 };
    let mut optimizer = c(AdamW::new(varmap.all_vars(), params))?;
    // This command's epochs; written with the first one it finishes.
    let first = history.losses.len() + 1;
    history.runs.push(Run { first: Some(first), last: first - 1, command: command_line() });
    for epoch in history.losses.len()..opts.epochs {
        let lr = opts.lr * opts.decay.powi((epoch / opts.decay_every.max(1)) as i32);
        optimizer.set_learning_rate(lr);
        let order = shuffled(n, opts.seed, epoch);
        let batches: Vec<&[usize]> = order.chunks(opts.batch.max(1)).collect();
        let pb = bar(opts, batches.len() as u64, stage, epoch);
        let mut total = 0.0;
        for (k, batch) in batches.iter().enumerate() {
            let loss = step(batch)?;
            let value = f64::from(c(loss.to_scalar::<f32>())?);
            if !value.is_finite() {
                return Err(format!(
                    "{stage} epoch {}, step {k}: the loss is {value}; the checkpoint keeps the last epoch",
                    epoch + 1
                ));
            }
            c(optimizer.backward_step(&loss))?;
            total += value;
            pb.set_message(format!("{:.4}", total / (k + 1) as f64));
            pb.inc(1);
        }
        pb.finish_and_clear();
        let mean = total / batches.len().max(1) as f64;
        history.losses.push(mean);
        if let Some(run) = history.runs.last_mut() {
            run.last = epoch + 1;
        }
        c(net.save(varmap, &opts.checkpoint))?;
        write_sidecar(opts, stage, &history, json!({ "lr": lr }))?;
        if opts.keep_epochs {
            let kept = epoch_checkpoint(&opts.checkpoint, epoch + 1);
            std::fs::copy(&opts.checkpoint, &kept).map_err(|e| format!("cannot write {}: {e}", kept.display()))?;
            std::fs::copy(sidecar_path(&opts.checkpoint), sidecar_path(&kept)).map_err(|e| e.to_string())?;
        }
        if opts.progress {
            eprintln!(
                "{stage} epoch {}/{}: loss {mean:.5} (lr {lr:.2e}, {:.0} s)",
                epoch + 1,
                opts.epochs,
                started.elapsed().as_secs_f64()
            );
        }
    }
    let losses = history.losses;
    Ok(TrainReport { epochs: losses.len(), losses, seconds: started.elapsed().as_secs_f64() })
}

/// Stage 1: the fusion network.
pub fn train_fusion(arch: &Arch, data: &Dataset, opts: &TrainOptions) -> Result<(FloatNet, TrainReport)> {
    let device = Device::Cpu;
    let (net, varmap, history) = start(arch, opts, &device)?;
    let (h, w) = (data.height, data.width);
    let values: Vec<Vec<u8>> = data.samples.iter().map(data::Sample::value).collect();
    let net_ref = &net;
    let report = run_epochs("fusion", data.samples.len(), opts, &net, &varmap, history, |batch| {
        let n = batch.len();
        let mut pair = Vec::with_capacity(n * h * w * 2);
        let (mut v, mut ir) = (Vec::with_capacity(n * h * w), Vec::with_capacity(n * h * w));
        for &i in batch {
            let s = &data.samples[i];
            pair.extend(values[i].iter().zip(&s.infrared).flat_map(|(&v, &ir)| [v, ir]));
            v.extend(&values[i]);
            ir.extend(&s.infrared);
        }
        let x = centred(&pair, n, h, w, 2, &device)?;
        let acts = c(net_ref.forward(&x, true))?;
        let fused = &acts.tensors[usize::from(arch.outputs()[0])];
        let (v, ir) = (unit(&v, n, h, w, &device)?, unit(&ir, n, h, w, &device)?);
        let structure = c(ssim(fused, &v).and_then(|s| s.affine(-1.0, 1.0)))?;
        let content = c(fused.sub(&c(v.maximum(&ir))?).and_then(|d| d.abs()).and_then(|d| d.mean_all()))?;
        c(structure + content)
    })?;
    Ok((net, report))
}

/// The fused RGB image of every pair: the float fusion network's V,
/// rounded to 8 bits and recombined with the visible H and S by the core.
pub fn fused_images(fusion: &FloatNet, data: &Dataset) -> Result<Vec<Vec<u8>>> {
    let mut out = Vec::with_capacity(data.samples.len());
    for chunk in data.samples.chunks(16) {
        let pairs: Vec<(&[u8], &[u8])> = chunk.iter().map(|s| (&s.visible[..], &s.infrared[..])).collect();
        out.extend(fuse(fusion, &pairs, data.height, data.width)?.into_iter().map(|(_, rgb)| rgb));
    }
    Ok(out)
}

/// Runs the float fusion network on `(visible RGB888, IR)` pairs of
/// `h × w` as one batch: per pair the fused V (the network's output rounded
/// to 8 bits) and the fused RGB image (that V with the visible H and S,
/// recombined by the core's integer HSV, as on board).
pub fn fuse(fusion: &FloatNet, pairs: &[(&[u8], &[u8])], h: usize, w: usize) -> Result<Vec<(Vec<u8>, Vec<u8>)>> {
    let device = Device::Cpu;
    let mut input = Vec::with_capacity(pairs.len() * h * w * 2);
    for (visible, infrared) in pairs {
        let mut v = vec![0u8; h * w];
        color::rgb_to_value(visible, &mut v).map_err(|e| e.to_string())?;
        input.extend(v.iter().zip(infrared.iter()).flat_map(|(&v, &ir)| [v, ir]));
    }
    let x = centred(&input, pairs.len(), h, w, 2, &device)?;
    let acts = c(fusion.forward(&x, false))?;
    let fused = &acts.tensors[usize::from(fusion.arch().outputs()[0])];
    let mut out = Vec::with_capacity(pairs.len());
    for (k, (visible, _)) in pairs.iter().enumerate() {
        let f = c(crate::parity::nhwc_item(fused, k))?;
        let v: Vec<u8> = f.iter().map(|x| (x * 255.0).round().clamp(0.0, 255.0) as u8).collect();
        let mut rgb = visible.to_vec();
        color::replace_value(&mut rgb, &v).map_err(|e| e.to_string())?;
        out.push((v, rgb));
    }
    Ok(out)
}

/// The orientation grid of a pose network: `M` bins an axis over the
/// paper's ±45° when its orientation head is `M³` wide.
pub fn orientation_grid(arch: &Arch) -> Result<OrientationGrid> {
    let bins = arch.shape(arch.outputs()[ORIENTATION_OUTPUT]).c;
    let m = (1..=16).find(|m| m * m * m == bins).ok_or("orientation head is not M^3 wide")?;
    Ok(OrientationGrid::uniform(
        orientation::BinGrid::new(m, orientation::BinGrid::VIPE.lo(), orientation::BinGrid::VIPE.hi())
            .map_err(|e| e.to_string())?,
    ))
}

/// Regression targets and soft labels of a pair.
fn targets(s: &data::Sample, grid: &OrientationGrid, smoothing: Smoothing) -> Result<([f32; 3], Vec<f32>)> {
    let mut label = vec![0f32; grid.num_points()];
    orientation::soft_label(s.truth.euler, grid, smoothing, &mut label).map_err(|e| e.to_string())?;
    Ok((position_targets(s), label))
}

/// The XY and Z regression targets of a pair ([`PoseScaling::DEFAULT`]).
pub fn position_targets(s: &data::Sample) -> [f32; 3] {
    let sc = PoseScaling::DEFAULT;
    let t = s.truth.translation;
    [t[0] / sc.xy_m, t[1] / sc.xy_m, (t[2] - sc.z_offset_m) / sc.z_m]
}

/// Stage 2: the pose network on `inputs` (one RGB888 image per pair: fused,
/// or the visible image itself for the no-fusion ablation).
pub fn train_pose(
    arch: &Arch,
    data: &Dataset,
    inputs: &[Vec<u8>],
    opts: &TrainOptions,
) -> Result<(FloatNet, TrainReport)> {
    let device = Device::Cpu;
    let (net, varmap, history) = start(arch, opts, &device)?;
    let (h, w) = (data.height, data.width);
    let grid = orientation_grid(arch)?;
    let bins = grid.num_points();
    let labels: Vec<([f32; 3], Vec<f32>)> =
        data.samples.iter().map(|s| targets(s, &grid, Smoothing::VIPE)).collect::<Result<_>>()?;
    let net_ref = &net;
    let report = run_epochs("pose", data.samples.len(), opts, &net, &varmap, history, |batch| {
        let n = batch.len();
        let pixels: Vec<u8> = batch.iter().flat_map(|&i| inputs[i].iter().copied()).collect();
        let x = centred(&pixels, n, h, w, 3, &device)?;
        let acts = c(net_ref.forward(&x, true))?;
        let out = |o: usize| c(acts.tensors[usize::from(arch.outputs()[o])].flatten_from(1));
        let (xy, z, logits) = (out(XY_OUTPUT)?, out(Z_OUTPUT)?, out(ORIENTATION_OUTPUT)?);
        let t: Vec<f32> = batch.iter().flat_map(|&i| labels[i].0).collect();
        let t = c(Tensor::from_vec(t, (n, 3), &device))?;
        let soft: Vec<f32> = batch.iter().flat_map(|&i| labels[i].1.iter().copied()).collect();
        let soft = c(Tensor::from_vec(soft, (n, bins), &device))?;
        let mse_xy = c(candle_nn::loss::mse(&xy, &c(t.narrow(1, 0, 2))?))?;
        let mse_z = c(candle_nn::loss::mse(&z, &c(t.narrow(1, 2, 1))?))?;
        let log_p = c(candle_nn::ops::log_softmax(&logits, D::Minus1))?;
        let ce = c((soft * log_p).and_then(|p| p.sum(1)).and_then(|s| s.mean_all()).and_then(|m| m.neg()))?;
        c((mse_xy + mse_z).and_then(|l| l * opts.position_weight).and_then(|l| l + (ce * XI)?))
    })?;
    Ok((net, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn epoch_checkpoints_are_named_beside_the_run() {
        let p = epoch_checkpoint(Path::new("/w/pose.safetensors"), 7);
        assert_eq!(p, Path::new("/w/pose.e07.safetensors"));
        assert_eq!(sidecar_path(&p), Path::new("/w/pose.e07.json"));
    }

    #[test]
    fn the_sidecar_keeps_the_losses_and_the_warm_start_and_a_broken_one_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let checkpoint = dir.path().join("pose.safetensors");
        let opts = TrainOptions {
            epochs: 2,
            batch: 8,
            lr: 1e-4,
            decay: 0.8,
            decay_every: 7,
            seed: 1,
            resume: true,
            checkpoint: checkpoint.clone(),
            progress: false,
            position_weight: 100.0,
            keep_epochs: false,
            init: None,
        };
        let init = json!({ "checkpoint": "shipped.safetensors", "model": "vipe-pose", "fresh_layers": [32] });
        let runs = vec![
            Run { first: None, last: 1, command: "orbpose train --epochs 1".into() },
            Run { first: Some(2), last: 2, command: "orbpose train --epochs 2 --resume".into() },
        ];
        let history = History { losses: vec![3.5, 2.25], init: init.clone(), runs: runs.clone() };
        write_sidecar(&opts, "pose", &history, json!({})).unwrap();
        let read = read_sidecar(&checkpoint).unwrap();
        assert_eq!((read.losses, read.init, read.runs), (vec![3.5, 2.25], init, runs));
        // A sidecar from before runs were recorded: its command, first epoch
        // unknown.
        std::fs::write(sidecar_path(&checkpoint), r#"{"losses": [1.0, 0.5], "command": "orbpose train"}"#).unwrap();
        let old = Run { first: None, last: 2, command: "orbpose train".into() };
        assert_eq!(read_sidecar(&checkpoint).unwrap().runs, vec![old]);
        // An unreadable or incomplete sidecar, or none: an error naming it.
        for text in ["{ not json", r#"{"losses": [1.0, "x"]}"#, "{}", r#"{"losses": [], "runs": 3}"#] {
            std::fs::write(sidecar_path(&checkpoint), text).unwrap();
            assert!(read_sidecar(&checkpoint).err().unwrap().contains("pose.json"), "{text}");
        }
        std::fs::remove_file(sidecar_path(&checkpoint)).unwrap();
        assert!(read_sidecar(&checkpoint).err().unwrap().starts_with("cannot resume"));
    }

    #[test]
    fn average_is_the_element_wise_mean_and_refuses_other_networks() {
        let dir = std::env::temp_dir().join(format!("orbpose-average-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let d = Device::Cpu;
        let save = |name: &str, a: &[f32], b: f32| {
            let mut m = HashMap::new();
            m.insert("w".to_string(), Tensor::new(a, &d).unwrap());
            m.insert("bn.mean".to_string(), Tensor::new(&[b], &d).unwrap());
            let p = dir.join(name);
            candle_core::safetensors::save(&m, &p).unwrap();
            p
        };
        let (a, b, c3) = (save("a", &[1.0, 2.0], 0.0), save("b", &[3.0, -2.0], 1.0), save("c", &[2.0, 3.0], 2.0));
        let out = dir.join("mean.safetensors");
        average(&[a.clone(), b.clone(), c3], &out).unwrap();
        let m = candle_core::safetensors::load(&out, &d).unwrap();
        assert_eq!(m["w"].to_vec1::<f32>().unwrap(), vec![2.0, 1.0]);
        assert_eq!(m["bn.mean"].to_vec1::<f32>().unwrap(), vec![1.0]);
        // Another shape, another name, a missing file: errors.
        let wide = save("wide", &[1.0, 2.0, 3.0], 0.0);
        assert!(average(&[a.clone(), wide], &out).unwrap_err().contains("`w`"));
        let mut other = HashMap::new();
        other.insert("v".to_string(), Tensor::new(&[1f32, 2.0], &d).unwrap());
        other.insert("bn.mean".to_string(), Tensor::new(&[0f32], &d).unwrap());
        let renamed = dir.join("renamed");
        candle_core::safetensors::save(&other, &renamed).unwrap();
        assert!(average(&[a.clone(), renamed], &out).unwrap_err().contains("no tensor `w`"));
        assert!(average(&[a, dir.join("missing")], &out).unwrap_err().contains("cannot read"));
        assert!(average(&[], &out).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
