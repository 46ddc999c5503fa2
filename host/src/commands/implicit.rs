//! `orbpose eval-implicit`: ADD(-S) of the implicit-pose network on a
//! folder rendered with `--ground-truth`, for its own pose and for EPnP on
//! its correspondences.

use std::path::PathBuf;

use clap::builder::TypedValueParser as _;
use serde_json::{Value, json};

use crate::eval::pipeline::{self, PoseInputArgs, blob_arch, load_float};
use crate::implicit::data::GtSet;
use crate::implicit::detect;
use crate::implicit::eval::{Predictor, evaluate, instances_csv, report};
use crate::inspect;
use crate::parity::AlignedBlob;
use orbpose_core::model::Arch;
use orbpose_core::model::implicit;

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
    /// Description of the checkpoint (a blob names its own); by default
    /// the one whose parameters are the checkpoint's tensors.
    #[arg(long)]
    pub model: Option<String>,
    /// The pose network's input.
    #[command(flatten)]
    pub pose_input: PoseInputArgs,
    /// Use only the first N pairs.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Instances less visible than this are left out.
    #[arg(long, default_value_t = 0.1)]
    pub min_visible: f32,
    /// Crop from this detector's boxes (float checkpoint) instead of the
    /// ground-truth ones, and report its AP.
    #[arg(long, conflicts_with = "detector_blob")]
    pub detector: Option<PathBuf>,
    /// The same with an int8 detector blob.
    #[arg(long)]
    pub detector_blob: Option<PathBuf>,
    /// Average the network's and EPnP's poses over this many crops: the
    /// box's, then shifted and scaled copies
    /// (`orbpose_core::model::implicit::averaging_crop`); 1 is the box's
    /// crop alone. The default is what the boards run.
    #[arg(long, default_value_t = orbpose_core::model::implicit::CROPS,
          value_parser = clap::value_parser!(u8).range(1..=orbpose_core::model::implicit::MAX_CROPS as i64).map(usize::from))]
    pub crops: usize,
    /// Print the JSON report (else a summary).
    #[arg(long)]
    pub json: bool,
    /// Also write one CSV row per instance here: its visibility, box and
    /// true translation, its maps' figures and each estimate's ADD(-S)
    /// error, rotation error and signed translation error.
    #[arg(long, value_name = "FILE")]
    pub instances: Option<PathBuf>,
}

/// The pairs' RGB inputs: fused by `--fusion`, or one sensor's image.
pub fn inputs(set: &GtSet, pose_input: &PoseInputArgs) -> Result<Vec<Vec<u8>>, String> {
    pose_input.input.images(&set.images, pose_input.fuser()?.as_ref())
}

/// Reads a blob and the description it names, which must be one of
/// `expected` (the pose network's variants, or the detector).
fn read_blob(path: &std::path::Path, expected: &[&Arch]) -> Result<(AlignedBlob, &'static Arch), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let blob = AlignedBlob::new(&bytes);
    let arch = blob_arch(&blob, "implicit")?;
    if !expected.iter().any(|a| a.hash() == arch.hash()) {
        return Err(format!("{} holds `{}`, not {}", path.display(), name(arch), names(expected)));
    }
    Ok((blob, arch))
}

/// The host name of a known description.
fn name(arch: &Arch) -> &str {
    inspect::name_of(arch).unwrap_or(arch.name())
}

/// `a`, `a or b`, `a, b or c` of the descriptions' names.
fn names(archs: &[&Arch]) -> String {
    let named: Vec<String> = archs.iter().map(|a| format!("`{}`", name(a))).collect();
    match named.split_last() {
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
        None => String::new(),
    }
}

/// One box per instance (`None`: missed) and the detector's AP report.
type Detected = (Vec<Option<[f32; 4]>>, Value);

/// The detector's boxes per instance and its AP report, if one was given.
fn detected(a: &ImplicitEvalArgs, set: &GtSet, images: &[Vec<u8>]) -> Result<Option<Detected>, String> {
    let detections = if let Some(path) = &a.detector_blob {
        let (blob, arch) = read_blob(path, &[&implicit::DETECTOR])?;
        detect::detect_all(&detect::Detector::Int8 { arch, blob: &blob }, images)?
    } else if let Some(path) = &a.detector {
        let net = load_float("implicit-detect", path)?;
        detect::detect_all(&detect::Detector::Float(&net), images)?
    } else {
        return Ok(None);
    };
    let mut r = detect::report(set, &detections, a.min_visible);
    r["precision"] = json!(if a.detector_blob.is_some() { "int8" } else { "float" });
    Ok(Some((detect::matched_boxes(set, &detections), r)))
}

/// The pose network under evaluation: a blob and its description, or a
/// float checkpoint.
enum PoseNet {
    Int8(AlignedBlob, &'static Arch),
    Float(Box<crate::float::FloatNet>),
}

/// Reads `--blob` or `--checkpoint`, refusing anything but an implicit-pose
/// description; without `--model`, a checkpoint's description is the one
/// its tensors fit.
fn pose_net(a: &ImplicitEvalArgs) -> Result<PoseNet, String> {
    if let Some(path) = &a.blob {
        let (blob, arch) = read_blob(path, &implicit::POSE_VARIANTS)?;
        return Ok(PoseNet::Int8(blob, arch));
    }
    let path = a.checkpoint.as_ref().ok_or("give --checkpoint or --blob")?;
    let pose = |arch: &Arch| implicit::POSE_VARIANTS.iter().any(|a| a.hash() == arch.hash());
    let wanted = || names(&implicit::POSE_VARIANTS);
    let model = match &a.model {
        Some(model) => model.as_str(),
        None => {
            let fits = pipeline::models_of_checkpoint(path);
            let fits: Vec<&str> = fits.into_iter().filter(|&m| inspect::arch_by_name(m).is_some_and(pose)).collect();
            match fits[..] {
                [one] => one,
                [] => return Err(format!("{} is no checkpoint of {}", path.display(), wanted())),
                _ => return Err(format!("{} fits {}: pass --model", path.display(), fits.join(", "))),
            }
        }
    };
    let arch = inspect::arch_by_name(model).ok_or_else(|| format!("unknown model `{model}`"))?;
    if !pose(arch) {
        return Err(format!("`{model}` is not {}", wanted()));
    }
    Ok(PoseNet::Float(Box::new(load_float(model, path)?)))
}

/// Runs `orbpose eval-implicit`.
pub fn run(a: &ImplicitEvalArgs) -> Result<(), String> {
    let net = pose_net(a)?;
    let set = GtSet::load(&a.data, a.limit)?;
    let images = inputs(&set, &a.pose_input)?;
    let detection = detected(a, &set, &images)?;
    let boxes = detection.as_ref().map(|(b, _)| &b[..]);
    let (predictor, precision) = match &net {
        PoseNet::Int8(blob, arch) => (Predictor::Int8 { arch, blob }, "int8"),
        PoseNet::Float(net) => (Predictor::Float(net), "float"),
    };
    let results = evaluate(&set, &images, &predictor, a.min_visible, boxes, a.crops)?;
    if let Some(path) = &a.instances {
        std::fs::write(path, instances_csv(&set, &results))
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    let mut r = report(&set, &results, precision);
    r["crops"] = json!(a.crops);
    if let Some((_, d)) = detection {
        r["rois"] = json!("the detector's boxes (best of the class at IoU >= 0.5), zoom 1.5; a miss counts wrong");
        r["detection"] = d;
    }
    if a.json {
        println!("{r:#}");
        return Ok(());
    }
    if let Some(d) = r.get("detection") {
        println!(
            "detector ({}): mAP50 {:.3}",
            d["precision"].as_str().unwrap_or(""),
            d["map50"].as_f64().unwrap_or(0.0)
        );
        for o in d["per_object"].as_array().into_iter().flatten() {
            println!(
                "    {:<16} AP50 {:.3} of {}",
                o["object"].as_str().unwrap_or(""),
                o["ap50"].as_f64().unwrap_or(0.0),
                o["instances"]
            );
        }
    }
    println!(
        "{} instances ({precision}; ROIs: {}; network pose over {} crops): mask IoU {:.3}, XYZ error {:.1} mm; \
         ADD(-S) at 0.1 d:",
        r["instances"],
        r["rois"].as_str().unwrap_or(""),
        a.crops,
        r["mean_mask_iou"].as_f64().unwrap_or(f64::NAN),
        r["mean_xyz_error_mm"].as_f64().unwrap_or(f64::NAN)
    );
    println!("  maps:");
    for o in r["maps_per_object"].as_array().into_iter().flatten() {
        println!(
            "    {:<16} mask IoU {:.3}, XYZ error {:.1} mm, XYZ spread {:.2} of the truth's; \
             SRM regions right {:.3}, SRM spread {:.2}",
            o["object"].as_str().unwrap_or(""),
            o["mean_mask_iou"].as_f64().unwrap_or(f64::NAN),
            o["mean_xyz_error_mm"].as_f64().unwrap_or(f64::NAN),
            o["mean_xyz_spread_ratio"].as_f64().unwrap_or(f64::NAN),
            o["mean_srm_accuracy"].as_f64().unwrap_or(f64::NAN),
            o["mean_srm_spread_ratio"].as_f64().unwrap_or(f64::NAN)
        );
    }
    for (label, key) in [("network", "network"), ("EPnP + RANSAC", "epnp"), ("fused", "fused")] {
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
