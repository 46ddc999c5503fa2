//! `orbpose quantize`: a float network to an int8 weights blob with its
//! manifest.

use std::path::{Path, PathBuf};

use candle_core::Device;
use orbpose_core::model::Arch;
use orbpose_core::model::vipe::{GRID_HEIGHT, GRID_WIDTH};

use crate::eval::pipeline::{Fuser, Input, PoseInputArgs};
use crate::float::FloatNet;
use crate::inspect;
use crate::quantize::{
    Calibration, IMAGE_INPUT, RangeMethod, SeededExport, export, export_bias_corrected, export_seeded,
};
use crate::train::data::Dataset;

/// Options of `orbpose quantize`.
#[derive(Debug, Clone, clap::Args)]
pub struct QuantizeArgs {
    /// Description: vipe-fusion, vipe-fusion-no-eca, vipe-pose,
    /// vipe-pose-no-msf, vipe-pose-m5, vipe-pose-m7, vipe-pose-m11,
    /// test-net.
    #[arg(long)]
    pub model: String,
    /// A trained checkpoint (`orbpose train --out`); needs `--calibration`.
    #[arg(long, conflicts_with = "init_seed")]
    pub checkpoint: Option<PathBuf>,
    /// Instead of a checkpoint: seeded He-initialised weights with batch
    /// norms settled on synthetic images (the parity stand-in).
    #[arg(long, required_unless_present = "checkpoint")]
    pub init_seed: Option<u64>,
    /// Rendered folder whose first `--images` pairs calibrate the ranges.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// The pose network's input.
    #[command(flatten)]
    pub pose_input: PoseInputArgs,
    /// Calibration images (default: 64 rendered pairs for a checkpoint —
    /// eight under-cover the pose heads' output ranges and cost a fifth of
    /// the position accuracy —, 8 synthetic images for seeded weights).
    #[arg(long)]
    pub images: Option<usize>,
    /// Upper percentile of each activation range (100: min/max).
    #[arg(long, default_value_t = 99.99)]
    pub percentile: f32,
    /// Empirical bias correction on the calibration images: each layer's
    /// mean int8 error, measured in graph order, comes off its bias.
    #[arg(long, requires = "checkpoint")]
    pub bias_correction: bool,
    /// Where to write the blob (the manifest goes beside it as `.json`).
    #[arg(long)]
    pub out: PathBuf,
}

/// Inputs of `arch` from the first `n` pairs of a rendered folder, as 8-bit
/// NHWC: (V, IR) for the fusion network; for a pose network the fused RGB
/// (`input` fused, by the fusion checkpoint or blob) or the visible or IR
/// image.
pub fn calibration_pixels(
    arch: &Arch,
    dir: &Path,
    n: usize,
    input: Input,
    fusion: Option<&Fuser>,
) -> Result<Vec<u8>, String> {
    if arch.name().starts_with("implicit-pose") {
        return implicit_crops(arch, dir, n, input, fusion);
    }
    let data = Dataset::load(dir, GRID_WIDTH, GRID_HEIGHT, Some(n))?;
    let channels = arch.shape(arch.input()).c;
    Ok(match channels {
        2 => data.samples.iter().flat_map(crate::train::data::Sample::fusion_input).collect(),
        3 => input.images(&data, fusion)?.concat(),
        c => return Err(format!("no calibration images for a {c}-channel input")),
    })
}

/// The implicit-pose network's inputs: crops around the visible boxes of
/// the first `n` instances (at least 10 % visible) of a folder rendered
/// with `--ground-truth`, zoom 1.5, with their class planes.
fn implicit_crops(arch: &Arch, dir: &Path, n: usize, input: Input, fusion: Option<&Fuser>) -> Result<Vec<u8>, String> {
    use crate::implicit::data::{GtSet, ZOOM_SCALE, roi_sample};
    use crate::implicit::train::{roi_input, trainable};
    let set = GtSet::load(dir, None)?;
    let images = input.images(&set.images, fusion)?;
    let s = arch.shape(arch.input());
    let mut out = Vec::new();
    for i in trainable(&set, 0.1).into_iter().take(n) {
        let inst = &set.instances[i];
        let [x0, y0, x1, y1] = inst.visible_box.ok_or("instance without a box")?;
        let roi = orbpose_core::roi::Roi::around_box(x0, y0, x1, y1, ZOOM_SCALE).map_err(|e| e.to_string())?;
        let sample = roi_sample(&set, i, roi, &images[inst.pair], s.h)?;
        out.extend(roi_input(&sample.image, inst.object, s.c - 3));
    }
    Ok(out)
}

/// Runs `orbpose quantize`.
pub fn run(a: &QuantizeArgs) -> Result<(), String> {
    let manifest_path = a.out.with_extension("json");
    // Checked before anything is written (the checkpoint's record is what
    // `--resume` and `refit-heads` read).
    super::refuse_to_overwrite(&manifest_path, "losses", "a checkpoint's training record")?;
    let arch = inspect::arch_by_name(&a.model)
        .ok_or_else(|| format!("unknown model `{}` (known: {})", a.model, inspect::MODEL_NAMES.join(", ")))?;
    let images = a.images.unwrap_or(if a.checkpoint.is_some() { 64 } else { 8 });
    if !(50.0..=100.0).contains(&a.percentile) || images == 0 {
        return Err("--percentile must be in 50..=100 and --images at least 1".into());
    }
    let method = if a.percentile >= 100.0 { RangeMethod::MinMax } else { RangeMethod::Percentile(a.percentile) };
    let (blob, source) = match (&a.checkpoint, a.init_seed) {
        (Some(ckpt), _) => {
            let dir = a.calibration.as_deref().ok_or("--checkpoint needs --calibration DIR")?;
            let (net, _) = FloatNet::load(arch, ckpt, &Device::Cpu)
                .map_err(|e| format!("cannot load checkpoint {}: {e}", ckpt.display()))?;
            let pixels = calibration_pixels(arch, dir, images, a.pose_input.input, a.pose_input.fuser()?.as_ref())?;
            let s = arch.shape(arch.input());
            let n = pixels.len() / (s.h * s.w * s.c);
            let x =
                crate::parity::images_to_nchw(&pixels, n, s.h, s.w, s.c, &Device::Cpu).map_err(|e| e.to_string())?;
            let calib = Calibration::measure(&net, &[x], method).map_err(|e| e.to_string())?;
            let silent = calib.silent_dense_inputs(arch);
            let blob = if a.bias_correction {
                export_bias_corrected(&net, &calib, &pixels, n).map_err(|e| e.to_string())?.0
            } else {
                export(&net, &calib, IMAGE_INPUT).map_err(|e| e.to_string())?
            };
            (
                blob,
                serde_json::json!({ "checkpoint": ckpt, "calibration": dir, "fusion": a.pose_input.fusion, "fusion_blob": a.pose_input.fusion_blob, "input": a.pose_input.input.name(), "bias_correction": a.bias_correction, "silent_inputs_zeroed": silent }),
            )
        }
        (None, Some(seed)) => {
            let opts = SeededExport { seed, images, method, ..SeededExport::default() };
            (export_seeded(arch, &opts).map_err(|e| e.to_string())?.1, serde_json::json!({ "init_seed": seed }))
        }
        (None, None) => return Err("give --checkpoint or --init-seed".into()),
    };
    let settings = serde_json::json!({ "source": source, "calibration_images": images, "percentile": a.percentile });
    let manifest = inspect::manifest(&blob, &a.out, &std::env::args().collect::<Vec<_>>().join(" "), settings);
    std::fs::write(&a.out, &blob)
        .and_then(|()| std::fs::write(&manifest_path, format!("{manifest:#}\n")))
        .map_err(|e| format!("cannot write {} or its manifest: {e}", a.out.display()))?;
    println!("wrote {} ({} bytes, {}) and {}", a.out.display(), blob.len(), a.model, manifest_path.display());
    Ok(())
}
