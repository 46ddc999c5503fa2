//! `orbpose parity`: a trained checkpoint against its int8 blob on rendered
//! pairs: per-layer SQNR and the output figures.

use std::path::PathBuf;

use candle_core::Device;

use super::quantize::calibration_pixels;
use crate::eval::pipeline::PoseInputArgs;
use crate::float::FloatNet;
use crate::inspect;
use crate::parity::{self, AlignedBlob, psnr_db, softmax, total_variation};
use orbpose_core::model::vipe::{ORIENTATION_OUTPUT, XY_OUTPUT, Z_OUTPUT};

/// Options of `orbpose parity`.
#[derive(Debug, Clone, clap::Args)]
pub struct ParityArgs {
    /// Description of the checkpoint.
    #[arg(long)]
    pub model: String,
    /// The float checkpoint.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Its int8 blob (`orbpose quantize`).
    #[arg(long)]
    pub blob: PathBuf,
    /// Rendered pairs to compare on.
    #[arg(long)]
    pub data: PathBuf,
    /// The pose network's input.
    #[command(flatten)]
    pub pose_input: PoseInputArgs,
    /// Pairs.
    #[arg(long, default_value_t = 4)]
    pub pairs: usize,
}

/// Runs `orbpose parity`.
pub fn run(a: &ParityArgs) -> Result<(), String> {
    let arch = inspect::arch_by_name(&a.model).ok_or_else(|| format!("unknown model `{}`", a.model))?;
    let (net, _) = FloatNet::load(arch, &a.checkpoint, &Device::Cpu)
        .map_err(|e| format!("cannot load {}: {e}", a.checkpoint.display()))?;
    let blob = AlignedBlob::new(&std::fs::read(&a.blob).map_err(|e| format!("cannot read {}: {e}", a.blob.display()))?);
    let pixels = calibration_pixels(arch, &a.data, a.pairs, a.pose_input.input, a.pose_input.fuser()?.as_ref())?;
    let s = arch.shape(arch.input());
    let n = pixels.len() / (s.h * s.w * s.c);
    let cmp = parity::compare(&net, blob.bytes(), &pixels, n)?;
    for (i, l) in arch.layers().iter().enumerate() {
        println!("layer {i:2} {:?} -> {:?}: SQNR {:5.1} dB", l.op, arch.shape(l.output), cmp.layer_sqnr_db(i));
    }
    let pose = arch.output_count() == 3;
    for k in 0..n {
        if pose {
            let (xy, z, ori) = (
                cmp.output(arch, XY_OUTPUT, k),
                cmp.output(arch, Z_OUTPUT, k),
                cmp.output(arch, ORIENTATION_OUTPUT, k),
            );
            let tv = total_variation(&softmax(&ori.float), &softmax(&ori.int8));
            println!(
                "pair {k}: XY error/range {:.3}, Z error/range {:.3}, orientation PMF TV {tv:.4}",
                xy.max_abs_error() / xy.range,
                z.max_abs_error() / z.range
            );
        } else {
            let out = cmp.output(arch, 0, k);
            let scale = |v: &[f32]| v.iter().map(|x| x * 255.0).collect::<Vec<_>>();
            println!(
                "pair {k}: output PSNR int8 vs float {:.1} dB",
                psnr_db(&scale(&out.float), &scale(&out.int8), 255.0)
            );
        }
    }
    Ok(())
}
