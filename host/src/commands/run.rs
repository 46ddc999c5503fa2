//! `orbpose run`: the pose of a user's registered visible + IR pair, by the
//! int8 core (or the float checkpoints), on the host.

use std::path::{Path, PathBuf};

use orbpose_core::ir;
use orbpose_core::model::pipeline::PoseEstimate;
use orbpose_core::model::vipe::{GRID_HEIGHT, GRID_WIDTH};
use serde_json::{Value, json};

use crate::eval::pipeline::PipelineArgs;
use crate::plots;
use crate::render::{Grey16Image, RgbImage};

/// Options of `orbpose run`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Visible image: 8-bit RGB PNG.
    #[arg(long)]
    pub visible: PathBuf,
    /// Registered LWIR image: 16-bit grey PNG of radiometric counts (or
    /// 8-bit grey, already normalised), the visible image's size.
    #[arg(long)]
    pub infrared: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the input with the estimated pose's axes drawn on it (PNG).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// The networks.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// A visible + IR pair at the network grid: RGB888 and 8-bit IR.
pub fn load_pair(visible: &Path, infrared: &Path) -> Result<(Vec<u8>, Vec<u8>), String> {
    let read = |p: &Path| std::fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()));
    let vis = RgbImage::from_png(&read(visible)?).map_err(|e| format!("{}: {e}", visible.display()))?;
    let ir_bytes = read(infrared)?;
    let (ir_w, ir_h, ir8) = match Grey16Image::from_png(&ir_bytes) {
        Ok(img) => {
            let (w, h) = (img.width, img.height);
            (w, h, Err(img))
        }
        Err(_) => {
            let (w, h, grey) = crate::render::image::grey8_from_png(&ir_bytes)
                .map_err(|_| format!("{}: expected a 16-bit or 8-bit grey PNG", infrared.display()))?;
            (w, h, Ok(grey))
        }
    };
    if (vis.width, vis.height) != (ir_w, ir_h) {
        return Err(format!(
            "visible is {}x{} but infrared is {ir_w}x{ir_h}: the pair must be registered to one size",
            vis.width, vis.height
        ));
    }
    let (gw, gh) = (GRID_WIDTH as u32, GRID_HEIGHT as u32);
    let factor = vis.width / gw;
    if factor == 0 || vis.width != factor * gw || vis.height != factor * gh {
        return Err(format!(
            "images are {}x{}: need the {gw}x{gh} grid or an integer multiple of it",
            vis.width, vis.height
        ));
    }
    let vis = vis.downscale(factor);
    let ir = match ir8 {
        Err(img) => {
            let img = img.downscale(factor);
            let mut out = vec![0u8; img.data.len()];
            ir::agc_min_max(&img.data, &mut out).map_err(|e| e.to_string())?;
            out
        }
        Ok(bytes) => {
            // An 8-bit image is taken as normalised; box-downscale it.
            let mut img = Grey16Image::new(ir_w, ir_h);
            img.data = bytes.iter().map(|&b| u16::from(b)).collect();
            img.downscale(factor).data.iter().map(|&v| v as u8).collect()
        }
    };
    Ok((vis.data, ir))
}

/// A pose estimate as JSON (millimetres, degrees).
#[must_use]
pub fn estimate_json(e: &PoseEstimate) -> Value {
    let t = e.pose.translation;
    let r = e.pose.euler;
    json!({
        "x_mm": t[0] * 1000.0, "y_mm": t[1] * 1000.0, "z_mm": t[2] * 1000.0,
        "rx_deg": r.rx.to_degrees(), "ry_deg": r.ry.to_degrees(), "rz_deg": r.rz.to_degrees(),
        "confidence": e.confidence,
    })
}

/// Runs `orbpose run`.
pub fn run(a: &RunArgs) -> Result<(), String> {
    let pair = load_pair(&a.visible, &a.infrared)?;
    let pipeline = a.pipeline.build()?;
    let mut estimate = None;
    pipeline.each([pair], |_, e, _, _| estimate = Some(e))?;
    let e = estimate.ok_or("no estimate")?;
    let j = estimate_json(&e);
    if a.json {
        println!("{j}");
    } else {
        println!(
            "x {:.1} mm, y {:.1} mm, z {:.1} mm; rx {:.2}°, ry {:.2}°, rz {:.2}°; confidence {:.3} ({}, {} input)",
            j["x_mm"].as_f64().unwrap_or(f64::NAN),
            j["y_mm"].as_f64().unwrap_or(f64::NAN),
            j["z_mm"].as_f64().unwrap_or(f64::NAN),
            j["rx_deg"].as_f64().unwrap_or(f64::NAN),
            j["ry_deg"].as_f64().unwrap_or(f64::NAN),
            j["rz_deg"].as_f64().unwrap_or(f64::NAN),
            e.confidence,
            pipeline.precision().name(),
            pipeline.input().name(),
        );
    }
    if let Some(out) = &a.overlay {
        // Drawn on the visible image as given, at its own resolution.
        let bytes = std::fs::read(&a.visible).map_err(|err| format!("cannot read {}: {err}", a.visible.display()))?;
        let vis = RgbImage::from_png(&bytes).map_err(|err| format!("{}: {err}", a.visible.display()))?;
        let drawn = plots::overlay_pose(&vis.data, vis.width, vis.height, &e.pose, None, plots::AXIS_LEN_M)?;
        plots::write_rgb_png(&drawn, vis.width, vis.height, out)?;
    }
    Ok(())
}
