//! `orbpose eval` and `orbpose demo`: the int8 pipeline against ground
//! truth, with the paper's metrics.

use std::path::PathBuf;

use orbpose_core::model::vipe::{GRID_HEIGHT, GRID_WIDTH};
use serde_json::{Value, json};

use crate::eval::metrics::{FusionMetrics, GreyImage, PoseMetrics, PoseSample};
use crate::eval::pipeline::{Pipeline, PipelineArgs};
use crate::plots;
use crate::samples;
use crate::train::data::{Dataset, Sample};

/// Options of `orbpose eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// Rendered folder (labels.csv, visible/, infrared/).
    #[arg(long)]
    pub data: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Only the first N pairs.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Write pictures into DIR: per-axis error histograms, predicted vs true
    /// angles, visible / IR / fused images and pose overlays.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// The networks.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// Options of `orbpose demo`.
#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// The networks.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// Pairs whose images an evaluation keeps for pictures.
pub const KEPT_IMAGES: usize = 6;

/// What [`evaluate`] measured.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The `orbpose eval --json` report.
    pub report: Value,
    /// Each pair's truth and estimate.
    pub samples: Vec<PoseSample>,
    /// The pose network's input image (RGB888) of the first
    /// [`KEPT_IMAGES`] pairs.
    pub inputs: Vec<Vec<u8>>,
}

/// Pose (and, with fusion, fused-image) metrics of `pipeline` on `data`.
pub fn evaluate(data: &Dataset, pipeline: &Pipeline) -> Result<Evaluation, String> {
    let mut samples = Vec::with_capacity(data.samples.len());
    let mut inputs = Vec::new();
    let mut fusion = [0f64; 5];
    let mut fused_pairs = 0usize;
    let pairs = data.samples.iter().map(|s| (s.visible.clone(), s.infrared.clone()));
    let mut fusion_error = None;
    pipeline.each(pairs, |k, e, input, fused| {
        let s: &Sample = &data.samples[k];
        samples.push(PoseSample { truth: s.truth, estimate: e.pose });
        if k < KEPT_IMAGES {
            inputs.push(input.to_vec());
        }
        let Some(fused) = fused else { return };
        let v = s.value();
        let img = |p| GreyImage::new(p, GRID_WIDTH, GRID_HEIGHT);
        match (img(&v), img(&s.infrared), img(fused)) {
            (Ok(a), Ok(b), Ok(f)) => match FusionMetrics::new(a, b, f) {
                Ok(m) => {
                    for (acc, x) in fusion.iter_mut().zip([m.en, m.sd, m.ag, m.sf, m.qabf]) {
                        *acc += x;
                    }
                    fused_pairs += 1;
                }
                Err(e) => fusion_error = Some(e.to_string()),
            },
            _ => fusion_error = Some("grid images have the wrong size".into()),
        }
    })?;
    if let Some(e) = fusion_error {
        return Err(format!("fusion metrics: {e}"));
    }
    let metrics = PoseMetrics::new(&samples).map_err(|e| e.to_string())?;
    let mut report = metrics.to_json();
    report["precision"] = json!(pipeline.precision().name());
    report["input"] = json!(pipeline.input().name());
    if fused_pairs > 0 {
        let n = fused_pairs as f64;
        report["fusion"] = json!({ "en": fusion[0] / n, "sd": fusion[1] / n, "ag": fusion[2] / n, "sf": fusion[3] / n, "qabf": fusion[4] / n });
    }
    Ok(Evaluation { report, samples, inputs })
}

fn summary(report: &Value) -> String {
    format!(
        "{} pairs: E_pos {:.1} mm, E_ori {:.2}°, ESA score {:.4} ({}, {} input)",
        report["pairs"],
        report["e_pos_mm"].as_f64().unwrap_or(f64::NAN),
        report["e_ori_deg"].as_f64().unwrap_or(f64::NAN),
        report["esa_score"].as_f64().unwrap_or(f64::NAN),
        report["precision"].as_str().unwrap_or("?"),
        report["input"].as_str().unwrap_or("?"),
    )
}

/// Runs `orbpose eval`.
pub fn run(a: &EvalArgs) -> Result<(), String> {
    let data = Dataset::load(&a.data, GRID_WIDTH, GRID_HEIGHT, a.limit)?;
    let pipeline = a.pipeline.build()?;
    let eval = evaluate(&data, &pipeline)?;
    if let Some(dir) = &a.plots {
        write_plots(dir, &data, &eval)?;
    }
    if a.json {
        println!("{}", eval.report);
    } else {
        println!("{}", summary(&eval.report));
    }
    Ok(())
}

/// The pictures of an evaluation, into `dir`.
fn write_plots(dir: &std::path::Path, data: &Dataset, eval: &Evaluation) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let metrics = PoseMetrics::new(&eval.samples).map_err(|e| e.to_string())?;
    let rows: Vec<plots::FusionRow<'_>> = data
        .samples
        .iter()
        .zip(&eval.inputs)
        .map(|(s, input)| plots::FusionRow { visible: &s.visible, infrared: &s.infrared, fused: input })
        .collect();
    let written = plots::write_eval_plots(dir, &metrics, &eval.samples, &rows, GRID_WIDTH as u32, GRID_HEIGHT as u32)?;
    for p in written {
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

/// Runs `orbpose demo`: the shipped weights on the shipped sample pairs.
pub fn demo(a: &DemoArgs) -> Result<(), String> {
    let data = samples::dataset()?;
    let Evaluation { report, samples: pairs, .. } = evaluate(&data, &a.pipeline.build()?)?;
    println!("pair  truth x y z (mm) / rx ry rz (deg)            estimate                                      error");
    for (k, p) in pairs.iter().enumerate() {
        let f = |pose: &orbpose_core::pose::Pose| {
            let t = pose.translation;
            let r = pose.euler;
            format!(
                "{:7.0} {:7.0} {:6.0} / {:6.1} {:6.1} {:6.1}",
                t[0] * 1000.0,
                t[1] * 1000.0,
                t[2] * 1000.0,
                r.rx.to_degrees(),
                r.ry.to_degrees(),
                r.rz.to_degrees()
            )
        };
        let e = crate::eval::metrics::PoseMetrics::new(std::slice::from_ref(p)).map_err(|e| e.to_string())?;
        println!("{k:4}  {}   {}   {:6.0} mm {:5.1}°", f(&p.truth), f(&p.estimate), e.e_pos_mm, e.e_ori_deg);
    }
    println!("{}", summary(&report));
    Ok(())
}
