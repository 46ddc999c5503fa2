//! `orbpose train`: one stage of VIPE training on a rendered folder.

use std::path::PathBuf;

use orbpose_core::model::vipe::{GRID_HEIGHT, GRID_WIDTH};

use crate::eval::pipeline::PoseInputArgs;
use crate::inspect;
use crate::train::{self, TrainOptions, data::Dataset};

/// Options of `orbpose train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// `fusion` (self-supervised), `pose` (needs `--fusion`, unless
    /// `--input` is visible or infrared), `implicit-pose` (the
    /// implicit-pose family's pose network on crops of a folder rendered
    /// with `--ground-truth`; `--fusion` as for `pose`) or `implicit-detect`
    /// (its detector on the whole frames of such a folder).
    #[arg(long)]
    pub stage: String,
    /// Rendered training folder (labels.csv, visible/, infrared/); repeat
    /// to train on several folders as one set, in the order given (e.g.
    /// normal and dark-scene renders).
    #[arg(long, required = true)]
    pub data: Vec<PathBuf>,
    /// Description to train (default: vipe-fusion / vipe-pose).
    #[arg(long)]
    pub model: Option<String>,
    /// The pose network's input.
    #[command(flatten)]
    pub pose_input: PoseInputArgs,
    /// Checkpoint to write (`.safetensors`, sidecar `.json`).
    #[arg(long)]
    pub out: PathBuf,
    /// Epochs to reach.
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    /// Pairs per step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Learning rate (default: 1e-3 fusion, 1e-4 pose).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Seed of the initial weights and the shuffling.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Use only the first N pairs (of all folders together).
    #[arg(long)]
    pub limit: Option<usize>,
    /// Continue from `--out` if it exists.
    #[arg(long)]
    pub resume: bool,
    /// Pose stage: weight of the XY and Z mean squared errors (metres²)
    /// against 10× the orientation cross-entropy; the paper's loss is 1.
    #[arg(long, default_value_t = 1.0)]
    pub position_weight: f64,
    /// Implicit-pose stage: the loss weights λ2..λ5 (segmentation, XYZ,
    /// surface regions, point matching), comma-separated; the paper's best
    /// is 1,0.05,0.05,0.05.
    #[arg(long, default_value = "1,0.05,0.05,0.05")]
    pub loss_weights: String,
    /// Implicit-pose stage: train on these objects' instances only (names
    /// as in the folder's manifest); by default every object's.
    #[arg(long, value_delimiter = ',')]
    pub objects: Vec<String>,
    /// Implicit-pose stage: train these objects modulo a half turn about
    /// their body `z` axis (the XYZ, region and point-matching terms take
    /// the truth or the truth turned by π, whichever is nearer; for an
    /// object that looks nearly the same turned). Names as `--objects`.
    #[arg(long, value_delimiter = ',')]
    pub half_turn: Vec<String>,
    /// Implicit-pose stage: the crops' zoom-in jitter `SHIFT,SCALE`, each
    /// in [0, 1): the centre moved by up to SHIFT of the box's size, the
    /// crop scaled by up to 1 ± SCALE (GDR-Net's 0.25,0.25; 0,0 crops every
    /// instance the same way each epoch, as evaluation does).
    #[arg(long, default_value = "0.25,0.25")]
    pub jitter: String,
    /// Also keep every epoch's checkpoint as `<out stem>.eNN.safetensors`
    /// (for `orbpose average`).
    #[arg(long)]
    pub keep_epochs: bool,
    /// Start a fresh run from this checkpoint for every layer its network
    /// shares with the one trained (same operator and shapes, in order; the
    /// rest keep their seeded weights), e.g. an ablation variant from the
    /// shipped weights. A run that `--resume`s its own checkpoint ignores it.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// The description `--init`'s checkpoint was trained as (default: the
    /// one trained).
    #[arg(long, requires = "init")]
    pub init_model: Option<String>,
}

/// Options of `orbpose average`.
#[derive(Debug, Clone, clap::Args)]
pub struct AverageArgs {
    /// Checkpoints of one network, e.g. the last epochs of a run kept by
    /// `train --keep-epochs`.
    #[arg(required = true, num_args = 2..)]
    pub checkpoints: Vec<PathBuf>,
    /// The averaged checkpoint to write (sidecar `.json` beside it).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `orbpose average`: the mean of the checkpoints, with a sidecar that
/// names them and copies the last one's training record.
pub fn average(a: &AverageArgs) -> Result<(), String> {
    refuse_blob_manifest(&a.out)?;
    train::average(&a.checkpoints, &a.out)?;
    write_sidecar(a.checkpoints.last().map(PathBuf::as_path), &a.out, |sidecar| {
        sidecar["averaged_from"] =
            serde_json::json!(a.checkpoints.iter().map(|p| p.display().to_string()).collect::<Vec<_>>());
        sidecar["average_command"] = serde_json::json!(command_line());
    })?;
    println!("averaged {} checkpoints into {}", a.checkpoints.len(), a.out.display());
    Ok(())
}

/// Options of `orbpose refit-heads`.
#[derive(Debug, Clone, clap::Args)]
pub struct RefitHeadsArgs {
    /// The pose network's checkpoint (e.g. `orbpose average`'s).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Its description (default: vipe-pose).
    #[arg(long)]
    pub model: Option<String>,
    /// The training folders, as given to `train`.
    #[arg(long, required = true)]
    pub data: Vec<PathBuf>,
    /// The pose network's input, as in training.
    #[command(flatten)]
    pub pose_input: PoseInputArgs,
    /// Pairs to fit on, drawn at random (seeded) from all folders.
    #[arg(long, default_value_t = 4096)]
    pub pairs: usize,
    /// Seed of the draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// First set every batch norm's statistics to their mean over the same
    /// pairs (precise BN: training's running averages weigh only its last
    /// few dozen batches), then re-centre the heads on the result.
    #[arg(long)]
    pub precise_bn: bool,
    /// The checkpoint to write (sidecar `.json` beside it).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `orbpose refit-heads`: a trained pose network's XY and Z heads
/// re-centred on `--pairs` training pairs ([`train::head`]).
pub fn refit_heads(a: &RefitHeadsArgs) -> Result<(), String> {
    refuse_blob_manifest(&a.out)?;
    let name = a.model.as_deref().unwrap_or("vipe-pose");
    let arch = inspect::arch_by_name(name).ok_or_else(|| format!("unknown model `{name}`"))?;
    let total = Dataset::count_all(&a.data)?;
    let order = train::shuffled(total, a.seed, 0);
    let data = Dataset::load_rows(&a.data, GRID_WIDTH, GRID_HEIGHT, &order[..a.pairs.min(total)])?;
    let inputs = a.pose_input.input.images(&data, a.pose_input.fuser()?.as_ref())?;
    let (h, w) = (data.height, data.width);
    let started = std::time::Instant::now();
    let batches = || {
        inputs.chunks(32).zip(data.samples.chunks(32)).map(|(chunk, samples)| {
            let x = train::centred(&chunk.concat(), chunk.len(), h, w, 3, &candle_core::Device::Cpu)?;
            Ok((x, samples.iter().map(train::position_targets).collect()))
        })
    };
    let (r, precise_bn_pairs) = if a.precise_bn {
        let (net, varmap) = crate::float::FloatNet::load(arch, &a.checkpoint, &candle_core::Device::Cpu)
            .map_err(|e| format!("cannot load {}: {e}", a.checkpoint.display()))?;
        let inputs = batches().map(|b: Result<(candle_core::Tensor, Vec<[f32; 3]>), String>| {
            b.map(|(x, _)| x).map_err(candle_core::Error::Msg)
        });
        let n = net.precise_batch_norm(&varmap, inputs).map_err(|e| format!("precise BN: {e}"))?;
        (train::head::refit_net(arch, &net, &varmap, batches, &a.out)?, Some(n))
    } else {
        (train::head::refit(arch, &a.checkpoint, batches, &a.out)?, None)
    };
    write_sidecar(Some(&a.checkpoint), &a.out, |sidecar| {
        sidecar["refit_heads"] = serde_json::json!({
            "from": a.checkpoint.display().to_string(),
            "data": a.data.iter().map(|d| d.display().to_string()).collect::<Vec<_>>(),
            "pairs": r.pairs,
            "seed": a.seed,
            "precise_bn_pairs": precise_bn_pairs,
            "mean_error_m": {"before": r.bias[0], "after": r.bias[1]},
            "rms_m": {"before": r.rms[0], "after": r.rms[1]},
            "command": command_line(),
        });
    })?;
    let mm = |v: [f64; 3]| v.map(|m| format!("{:.1}", m * 1000.0)).join(" ");
    println!(
        "{name}: {}XY and Z heads re-centred on {} training pairs ({:.0} s); mean error x y z {} -> {} mm, rms {} -> {} mm; wrote {}",
        if precise_bn_pairs.is_some() { "batch norms measured and " } else { "" },
        r.pairs,
        started.elapsed().as_secs_f64(),
        mm(r.bias[0]),
        mm(r.bias[1]),
        mm(r.rms[0]),
        mm(r.rms[1]),
        a.out.display()
    );
    Ok(())
}

/// `Err` if the checkpoint `out`'s sidecar would overwrite a blob's
/// manifest.
fn refuse_blob_manifest(out: &std::path::Path) -> Result<(), String> {
    super::refuse_to_overwrite(&train::sidecar_path(out), "sha256", "a blob's manifest")
}

fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// Writes `out`'s sidecar: `from`'s (its training record), if it has one,
/// with `edit` applied.
fn write_sidecar(
    from: Option<&std::path::Path>,
    out: &std::path::Path,
    edit: impl FnOnce(&mut serde_json::Value),
) -> Result<(), String> {
    let mut sidecar = from
        .and_then(|p| std::fs::read_to_string(train::sidecar_path(p)).ok())
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .unwrap_or_else(|| serde_json::json!({}));
    edit(&mut sidecar);
    let path = train::sidecar_path(out);
    std::fs::write(&path, format!("{sidecar:#}\n")).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// The `N` comma-separated numbers of option `flag`, each finite and in
/// `[0, below)`.
fn numbers<const N: usize>(text: &str, flag: &str, below: f64) -> Result<[f64; N], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|e| format!("{flag} `{t}`: {e}")))
        .collect::<Result<_, _>>()?;
    let v: [f64; N] = v.try_into().map_err(|v: Vec<f64>| format!("{flag} needs {N} values, got {}", v.len()))?;
    if v.iter().any(|w| !w.is_finite() || *w < 0.0 || *w >= below) {
        return Err(if below.is_finite() {
            format!("{flag} values must be in [0, {below})")
        } else {
            format!("{flag} must be finite and non-negative")
        });
    }
    Ok(v)
}

/// `--loss-weights` as the pose network's weights (λ1, the detector's box
/// loss, stays the paper's).
fn loss_weights(text: &str) -> Result<crate::implicit::train::LossWeights, String> {
    let [segmentation, implicit, keypoints, pose] = numbers(text, "--loss-weights", f64::INFINITY)?;
    Ok(crate::implicit::train::LossWeights {
        segmentation,
        implicit,
        keypoints,
        pose,
        ..crate::implicit::train::LossWeights::PAPER
    })
}

/// Runs `orbpose train`.
pub fn run(a: &TrainArgs) -> Result<(), String> {
    // Before hours of training, not after the first epoch.
    refuse_blob_manifest(&a.out)?;
    let fusion_stage = match a.stage.as_str() {
        "fusion" => true,
        "pose" => false,
        "implicit-pose" => return run_implicit(a),
        "implicit-detect" => return run_detector(a),
        other => return Err(format!("unknown stage `{other}` (fusion, pose, implicit-pose or implicit-detect)")),
    };
    let name = a.model.as_deref().unwrap_or(if fusion_stage { "vipe-fusion" } else { "vipe-pose" });
    let arch = inspect::arch_by_name(name).ok_or_else(|| format!("unknown model `{name}`"))?;
    let data = Dataset::load_all(&a.data, GRID_WIDTH, GRID_HEIGHT, a.limit)?;
    let opts = options(a, name, if fusion_stage { 1e-3 } else { 1e-4 })?;
    let folders: Vec<String> = a.data.iter().map(|d| d.display().to_string()).collect();
    eprintln!("{name}: {} pairs from {}", data.samples.len(), folders.join(" + "));
    let report = if fusion_stage {
        train::train_fusion(arch, &data, &opts)?.1
    } else {
        let inputs = a.pose_input.input.images(&data, a.pose_input.fuser()?.as_ref())?;
        train::train_pose(arch, &data, &inputs, &opts)?.1
    };
    print_report(name, &report, a);
    Ok(())
}

/// The common options; creates the checkpoint's folder. `model`: the
/// description trained.
fn options(a: &TrainArgs, model: &str, default_lr: f64) -> Result<TrainOptions, String> {
    let init = match &a.init {
        None => None,
        Some(checkpoint) => {
            let name = a.init_model.as_deref().unwrap_or(model);
            let arch = *inspect::arch_by_name(name).ok_or_else(|| format!("--init-model: unknown model `{name}`"))?;
            Some(train::init::WarmStart { checkpoint: checkpoint.clone(), arch })
        }
    };
    if let Some(parent) = a.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| format!("cannot create {}: {e}", parent.display()))?;
    }
    Ok(TrainOptions {
        epochs: a.epochs,
        batch: a.batch,
        lr: a.lr.unwrap_or(default_lr),
        decay: 0.8,
        decay_every: 7,
        seed: a.seed,
        resume: a.resume,
        checkpoint: a.out.clone(),
        progress: true,
        position_weight: a.position_weight,
        keep_epochs: a.keep_epochs,
        init,
    })
}

fn print_report(name: &str, report: &train::TrainReport, a: &TrainArgs) {
    println!(
        "{name}: {} epochs, last loss {:.5}, {:.0} s; checkpoint {}",
        report.epochs,
        report.losses.last().copied().unwrap_or(f64::NAN),
        report.seconds,
        a.out.display()
    );
}

/// The one ground-truth folder of an implicit-family stage.
fn gt_folder(a: &TrainArgs) -> Result<crate::implicit::data::GtSet, String> {
    let [dir] = &a.data[..] else {
        return Err(format!("the {} stage trains on one --data folder", a.stage));
    };
    crate::implicit::data::GtSet::load(dir, a.limit)
}

/// `--stage implicit-detect`.
fn run_detector(a: &TrainArgs) -> Result<(), String> {
    use crate::implicit::detect;
    let name = a.model.as_deref().unwrap_or("implicit-detect");
    let arch = inspect::arch_by_name(name).ok_or_else(|| format!("unknown model `{name}`"))?;
    let set = gt_folder(a)?;
    let images = crate::commands::implicit::inputs(&set, &a.pose_input)?;
    let opts = options(a, name, 1e-3)?;
    eprintln!("{name}: {} pairs, {} instances from {}", set.pairs.len(), set.instances.len(), a.data[0].display());
    let report = detect::train_detector(arch, &set, &images, &opts, &detect::DetectTrainConfig::DEFAULT)?.1;
    print_report(name, &report, a);
    Ok(())
}

/// The bit mask of the objects `names` (an option's, `flag`), one bit per
/// index into the folder's objects; `None` when it names none.
fn object_mask(set: &crate::implicit::data::GtSet, names: &[String], flag: &str) -> Result<Option<u64>, String> {
    if names.is_empty() {
        return Ok(None);
    }
    names.iter().try_fold(Some(0u64), |mask, name| {
        let known = || set.objects.iter().map(|o| o.name.as_str()).collect::<Vec<_>>().join(", ");
        match set.objects.iter().position(|o| &o.name == name) {
            Some(k) if k < 64 => Ok(mask.map(|m| m | 1 << k)),
            _ => Err(format!("{flag}: no object `{name}` in the folder (it has {})", known())),
        }
    })
}

/// `--stage implicit-pose`.
fn run_implicit(a: &TrainArgs) -> Result<(), String> {
    use crate::implicit::train as implicit_train;
    let name = a.model.as_deref().unwrap_or("implicit-pose");
    let arch = inspect::arch_by_name(name).ok_or_else(|| format!("unknown model `{name}`"))?;
    let set = gt_folder(a)?;
    let dir = &a.data[0];
    // The options first, so that a bad one is told before the fusion runs.
    let [shift, scale_jitter] = numbers(&a.jitter, "--jitter", 1.0)?;
    let cfg = implicit_train::PoseTrainConfig {
        weights: loss_weights(&a.loss_weights)?,
        objects: object_mask(&set, &a.objects, "--objects")?.unwrap_or(u64::MAX),
        half_turn: object_mask(&set, &a.half_turn, "--half-turn")?.unwrap_or(0),
        shift: shift as f32,
        scale_jitter: scale_jitter as f32,
        ..implicit_train::PoseTrainConfig::DEFAULT
    };
    let opts = options(a, name, 1e-3)?;
    let images = crate::commands::implicit::inputs(&set, &a.pose_input)?;
    eprintln!(
        "{name}: {} instances ({} trainable) in {} pairs from {}",
        set.instances.len(),
        implicit_train::trained_on(&set, &cfg).len(),
        set.pairs.len(),
        dir.display()
    );
    let report = implicit_train::train_pose(arch, &set, &images, &opts, &cfg)?.1;
    print_report(name, &report, a);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_parse_or_say_what_is_wrong() {
        assert_eq!(numbers::<2>("0.25, 0", "--jitter", 1.0), Ok([0.25, 0.0]));
        assert_eq!(numbers::<2>("0.25", "--jitter", 1.0), Err("--jitter needs 2 values, got 1".into()));
        assert_eq!(numbers::<2>("0.5,1", "--jitter", 1.0), Err("--jitter values must be in [0, 1)".into()));
        assert_eq!(numbers::<2>("-0.1,0", "--jitter", 1.0), Err("--jitter values must be in [0, 1)".into()));
        assert!(numbers::<2>("0.1,x", "--jitter", 1.0).unwrap_err().starts_with("--jitter `x`: "));
        let w = loss_weights("1,1,0.05,2").unwrap();
        assert_eq!([w.segmentation, w.implicit, w.keypoints, w.pose], [1.0, 1.0, 0.05, 2.0]);
        assert_eq!(loss_weights("1,nan,0,0").map(|_| ()), Err("--loss-weights must be finite and non-negative".into()));
        assert_eq!(loss_weights("1,1,1").map(|_| ()), Err("--loss-weights needs 4 values, got 3".into()));
    }
}
