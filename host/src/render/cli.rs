//! `orbpose render`: the command-line front of the renderer.
//!
//! ```text
//! orbpose render --out DIR [--split train|test] [--condition C] [--count N] [--seed S]
//!                [--model FILE [--model-scale M]] [--size WxH] [--supersample K] [--downscale F]
//!                [--objects single|multi] [--ground-truth] [--regions R] …
//! ```
//!
//! `--objects multi` renders the target (object 1) with a rocket body (2)
//! and a panel fragment (3) placed to hide each other often, and implies
//! `--ground-truth`: mask/, xyz/, srm/, objects.csv and models/ beside the
//! images (formats in [`super::ground_truth`]).

use std::path::PathBuf;
use std::process::ExitCode;

use super::RenderError;
use super::condition::Condition;
use super::dataset::{DatasetSpec, OutputOptions, write_dataset};
use super::import::load_model;
use super::objects::{
    DEFAULT_REGIONS, MAX_REGIONS, ObjectModel, PANEL_FRAGMENT_ID, ROCKET_BODY_ID, SPACECRAFT_ID, Symmetry,
    panel_fragment, rocket_body, rocket_symmetry,
};
use super::renderer::{RenderSettings, Renderer};
use super::scene::Split;
use super::spacecraft::default_spacecraft;

/// Arguments of `orbpose render`.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// Folder to write into (created if missing): visible/, infrared/,
    /// labels.csv, manifest.json.
    #[arg(long)]
    pub out: PathBuf,
    /// train or test [default: train for normal, test for every other
    /// condition]. Each split has its own random streams, so for one seed
    /// no test pair is a training pair.
    #[arg(long)]
    pub split: Option<String>,
    /// normal, dark-scene, overexposure, dark, gaussian or poisson.
    #[arg(long, default_value = "normal")]
    pub condition: String,
    /// Number of pairs [default: 2900 train / 730 test; 600 for dark-scene].
    #[arg(long)]
    pub count: Option<u64>,
    /// Master seed: the same seed, split and condition give the same bytes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Render this OBJ, glTF or GLB model instead of the default spacecraft.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Metres per model unit (e.g. 0.001 for a model in millimetres).
    #[arg(long, default_value_t = 1.0)]
    pub model_scale: f64,
    /// Output size WIDTHxHEIGHT; the paper's camera is resampled to it.
    #[arg(long, default_value = "640x512")]
    pub size: String,
    /// Samples per pixel along each axis (1–4).
    #[arg(long, default_value_t = 2)]
    pub supersample: u32,
    /// Visible exposure: a linear gain (1 puts a white facet facing the sun
    /// at full scale). The IR image does not depend on it.
    #[arg(long, default_value_t = 1.0)]
    pub exposure: f64,
    /// Leave out the star background.
    #[arg(long)]
    pub no_stars: bool,
    /// Leave out the Earth's albedo fill and IR.
    #[arg(long)]
    pub no_earth: bool,
    /// Store the images box-downscaled by this factor (4: the 160×128
    /// network grid from 640×512 renders).
    #[arg(long, default_value_t = 1)]
    pub downscale: u32,
    /// Worker threads [default: one per core].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// single: the target alone (as always); multi: the target with a
    /// rocket body and a panel fragment, placed so that they often hide
    /// one another (implies --ground-truth).
    #[arg(long, default_value = "single")]
    pub objects: String,
    /// Also write per-pixel ground truth beside the images: mask/, xyz/,
    /// srm/ (16-bit PNGs), objects.csv and models/ (PLY).
    #[arg(long)]
    pub ground_truth: bool,
    /// Surface regions (keypoints of the surface-region map) per object,
    /// 1–4096 [default: 64].
    #[arg(long)]
    pub regions: Option<u32>,
}

/// Which objects a scene holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ObjectsMode {
    Single,
    Multi,
}

impl std::str::FromStr for ObjectsMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "single" => Ok(Self::Single),
            "multi" => Ok(Self::Multi),
            _ => Err(format!("unknown --objects '{s}' (expected single or multi)")),
        }
    }
}

fn parse_size(text: &str) -> Result<(u32, u32), RenderError> {
    let bad = || RenderError::Settings(format!("size '{text}' is not WIDTHxHEIGHT (e.g. 640x512)"));
    let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((w.trim().parse().map_err(|_| bad())?, h.trim().parse().map_err(|_| bad())?))
}

/// Runs `orbpose render`; prints one summary line, or one error line and
/// returns failure.
#[must_use]
pub fn run(args: &RenderArgs) -> ExitCode {
    match render(args) {
        Ok(line) => {
            println!("{line}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("orbpose render: {e}");
            ExitCode::FAILURE
        }
    }
}

fn render(args: &RenderArgs) -> Result<String, RenderError> {
    let condition: Condition = args.condition.parse().map_err(RenderError::Settings)?;
    let split = match &args.split {
        Some(s) => s.parse::<Split>().map_err(RenderError::Settings)?,
        None => condition.default_split(),
    };
    let count = args.count.unwrap_or_else(|| condition.default_count(split));
    let (width, height) = parse_size(&args.size)?;
    let settings = RenderSettings {
        width,
        height,
        supersample: args.supersample,
        exposure: args.exposure,
        stars: !args.no_stars,
        earth: !args.no_earth,
        ..RenderSettings::default()
    };
    settings.validate().map_err(RenderError::Settings)?;
    if args.jobs == Some(0) {
        return Err(RenderError::Settings("--jobs must be at least 1".into()));
    }
    let mode: ObjectsMode = args.objects.parse().map_err(RenderError::Settings)?;
    let truth = args.ground_truth || mode == ObjectsMode::Multi;
    if args.regions.is_some() && !truth {
        return Err(RenderError::Settings("--regions needs --ground-truth or --objects multi".into()));
    }
    let regions = args.regions.unwrap_or(DEFAULT_REGIONS);
    if !(1..=MAX_REGIONS).contains(&regions) {
        return Err(RenderError::Settings(format!("--regions {regions} is outside 1..={MAX_REGIONS}")));
    }
    let (mesh, model) = match &args.model {
        Some(path) => {
            let name =
                path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
            (load_model(path, args.model_scale)?, name)
        }
        None => (default_spacecraft(), "default spacecraft".to_owned()),
    };
    let renderer = if truth {
        let name = if args.model.is_some() { model.as_str() } else { "spacecraft" };
        let mut objects = vec![ObjectModel::new(SPACECRAFT_ID, name, mesh, Symmetry::None, regions)?];
        if mode == ObjectsMode::Multi {
            objects.push(ObjectModel::new(ROCKET_BODY_ID, "rocket-body", rocket_body(), rocket_symmetry(), regions)?);
            objects.push(ObjectModel::new(
                PANEL_FRAGMENT_ID,
                "panel-fragment",
                panel_fragment(),
                Symmetry::None,
                regions,
            )?);
        }
        Renderer::with_objects(objects, settings)?
    } else {
        Renderer::new(mesh, settings).map_err(RenderError::Mesh)?
    };
    let spec = DatasetSpec { seed: args.seed, split, condition, count };
    let output = OutputOptions {
        model,
        downscale: args.downscale,
        threads: args.jobs,
        progress: !args.quiet,
        ground_truth: truth,
    };
    let summary = write_dataset(&renderer, &spec, &args.out, &output)?;
    Ok(format!(
        "rendered {count} {} pairs ({}, seed {}) to {} in {:.1} s: {:.2} pairs/s rendered at {width}x{height} on {} threads",
        split.name(),
        condition.name(),
        args.seed,
        args.out.display(),
        summary.elapsed.as_secs_f64(),
        summary.pairs_per_second(),
        summary.threads
    ))
}
