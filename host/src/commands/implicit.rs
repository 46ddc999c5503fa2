//! `orbpose eval-implicit`: ADD(-S) of the implicit-pose network on a
//! folder rendered with `--ground-truth`, for its own pose and for EPnP on
//! its correspondences.

use std::path::PathBuf;

use crate::eval::pipeline::{PoseInputArgs, load_float};
use crate::implicit::data::GtSet;
use crate::implicit::eval::{Predictor, evaluate, report};
use crate::inspect;
use crate::parity::AlignedBlob;

/// Options of `orbpose eval-implicit`.
#[derive(Debug, Clone, clap::Args)]
pub struct ImplicitEvalArgs {
    /// Rendered folder with ground truth (`render --ground-truth`).
    #[arg(long)]
    pub data: PathBuf,
    /// Float checkpoint of the pose network.
    #[arg(long, conflicts_with = "blob", required_unless_present = "blob")]
    pub checkpoint: Option<PathBuf>,
    /// int8 blob of the pose network.
    #[arg(long)]
    pub blob: Option<PathBuf>,
    /// Description of the checkpoint (a blob names its own).
    #[arg(long, default_value = "implicit-pose")]
    pub model: String,
    /// The pose network's input.
    #[command(flatten)]
    pub pose_input: PoseInputArgs,
    /// Use only the first N pairs.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Instances less visible than this are left out.
    #[arg(long, default_value_t = 0.1)]
    pub min_visible: f32,
    /// Print the JSON report (else a summary).
    #[arg(long)]
    pub json: bool,
}

/// The pairs' RGB inputs: fused by `--fusion`, or one sensor's image.
pub fn inputs(set: &GtSet, pose_input: &PoseInputArgs) -> Result<Vec<Vec<u8>>, String> {
    pose_input.input.images(&set.images, pose_input.fusion_net()?.as_ref())
}

/// Runs `orbpose eval-implicit`.
pub fn run(a: &ImplicitEvalArgs) -> Result<(), String> {
    let set = GtSet::load(&a.data, a.limit)?;
    let images = inputs(&set, &a.pose_input)?;
    let (results, precision) = if let Some(path) = &a.blob {
        let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let blob = AlignedBlob::new(&bytes);
        let header = orbpose_core::model::blob::parse_header(blob.bytes()).map_err(|e| format!("blob refused: {e}"))?;
        let arch = orbpose_core::model::find(header.arch_hash).ok_or("the blob is for no known description")?;
        (evaluate(&set, &images, &Predictor::Int8 { arch, blob: &blob }, a.min_visible)?, "int8")
    } else {
        let path = a.checkpoint.as_ref().ok_or("give --checkpoint or --blob")?;
        inspect::arch_by_name(&a.model).ok_or_else(|| format!("unknown model `{}`", a.model))?;
        let net = load_float(&a.model, path)?;
        (evaluate(&set, &images, &Predictor::Float(&net), a.min_visible)?, "float")
    };
    let r = report(&set, &results, precision);
    if a.json {
        println!("{r:#}");
        return Ok(());
    }
    println!(
        "{} instances ({precision}; ROIs from the ground-truth boxes): mask IoU {:.3}, XYZ error {:.1} mm; ADD(-S) at 0.1 d:",
        r["instances"],
        r["mean_mask_iou"].as_f64().unwrap_or(f64::NAN),
        r["mean_xyz_error_mm"].as_f64().unwrap_or(f64::NAN)
    );
    for (label, key) in [("network", "network"), ("EPnP + RANSAC", "epnp")] {
        println!(
            "  {label}: {:.1} % (occluded: {:.1} % of {})",
            100.0 * r[key]["recall"].as_f64().unwrap_or(0.0),
            100.0 * r["occluded"][key]["recall"].as_f64().unwrap_or(0.0),
            r["occluded"]["instances"]
        );
        for o in r[key]["per_object"].as_array().into_iter().flatten() {
            println!(
                "    {:<16} {:>5} {:5.1} % of {:>4}, mean {:.1} mm, {} failed",
                o["object"].as_str().unwrap_or(""),
                o["metric"].as_str().unwrap_or(""),
                100.0 * o["recall"].as_f64().unwrap_or(0.0),
                o["instances"],
                o["mean_error_mm"].as_f64().unwrap_or(f64::NAN),
                o["failed"]
            );
        }
    }
    Ok(())
}
