//! Writing a split: pairs in parallel, then the labels and the manifest.
//!
//! Layout of `DIR`:
//!
//! ```text
//! DIR/visible/000000.png    8-bit RGB
//! DIR/infrared/000000.png   16-bit grey, 14-bit counts
//! DIR/labels.csv            one row per pair, in index order
//! DIR/manifest.json         generator, version, seed, split, condition, camera, IR calibration
//! ```
//!
//! With ground truth (`OutputOptions::ground_truth`, or a renderer of
//! several objects, whose scenes are multi-object), also (formats in
//! [`super::ground_truth`] and in the manifest's `ground_truth` section):
//!
//! ```text
//! DIR/mask/000000.png       16-bit grey: 0 background, else the object id
//! DIR/xyz/000000.png        16-bit RGB: body-frame XYZ, (code − 32768) × scale_m metres
//! DIR/srm/000000.png        16-bit grey: 0 background, else the surface region 1..=R
//! DIR/objects.csv           one row per object per pair: pose, boxes, visibility
//! DIR/models/obj_000001.ply each object's points and triangles (metres)
//! ```
//!
//! `labels.csv` always gives the target's (object 1's) pose, so a
//! single-object data set reads the same with or without ground truth, and
//! without it every file is what it was before ground truth existed.
//!
//! Pair `i` depends only on `(seed, split, i)`, the condition, the target
//! and the settings, never on the thread that rendered it or on `count`, so
//! the first 16 pairs of a 730-pair test split are the 16-pair sample. The
//! manifest holds nothing that varies between runs (no time, no paths, no
//! thread count).

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use orbpose_core::pose::Pose;

use super::RenderError;
use super::condition::{Condition, perturb};
use super::ground_truth::{OBJECTS_HEADER, XyzEncoding, manifest_section, object_row};
use super::objects::model_file_name;
use super::renderer::{Frame, Renderer};
use super::rng::Purpose;
use super::scene::{AIMED_SHARE, CLEARANCE_M, PairKey, Scene, Split, sample_companions, sample_scene};

/// Version of the renderer's output: bumped whenever the same command
/// would give different bytes.
pub const FORMAT_VERSION: u32 = 1;

/// The header row of `labels.csv`.
pub const LABELS_HEADER: &str =
    "index,visible,infrared,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,sun_x,sun_y,sun_z,split,condition";

/// What to render.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DatasetSpec {
    /// Master seed.
    pub seed: u64,
    /// Split (keys the pairs' random streams).
    pub split: Split,
    /// Condition.
    pub condition: Condition,
    /// Number of pairs (indices `0..count`).
    pub count: u64,
}

/// One rendered pair of a data set.
#[derive(Debug, Clone, PartialEq)]
pub struct Pair {
    /// Its scene (pose, lighting).
    pub scene: Scene,
    /// Its images, the condition applied.
    pub frame: Frame,
    /// The pose of each of the renderer's objects (`None`: not in the
    /// scene); the first is `scene.pose`.
    pub poses: Vec<Option<Pose>>,
}

/// How a data set is stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutputOptions {
    /// Names the target in the manifest (a file name, or "default spacecraft").
    pub model: String,
    /// Store the images box-downscaled by this factor (1: as rendered; 4:
    /// 640×512 renders stored on the 160×128 network grid). Labels are
    /// metric and do not change; the manifest gives the stored camera.
    pub downscale: u32,
    /// Worker threads (`None`: one per core).
    pub threads: Option<usize>,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Also write the ground-truth maps, `objects.csv` and `models/`
    /// (always done for a renderer of several objects).
    pub ground_truth: bool,
}

impl Default for OutputOptions {
    fn default() -> Self {
        Self { model: "default spacecraft".into(), downscale: 1, threads: None, progress: false, ground_truth: false }
    }
}

impl OutputOptions {
    /// Whether ground truth is written for `renderer`.
    #[must_use]
    pub fn writes_ground_truth(&self, renderer: &Renderer) -> bool {
        self.ground_truth || renderer.objects().len() > 1
    }
}

/// What [`write_dataset`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DatasetSummary {
    /// Pairs written.
    pub count: u64,
    /// Wall-clock time of rendering and writing.
    pub elapsed: Duration,
    /// Threads used.
    pub threads: usize,
}

impl DatasetSummary {
    /// Pairs per second.
    #[must_use]
    pub fn pairs_per_second(&self) -> f64 {
        self.count as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

/// The pose of each of `renderer`'s objects in `scene`: the target at
/// `scene.pose`, the others (for a renderer of several) placed by
/// [`sample_companions`].
#[must_use]
pub fn scene_poses(renderer: &Renderer, scene: &Scene) -> Vec<Option<Pose>> {
    let radii = renderer.radii();
    let mut poses = vec![Some(scene.pose)];
    if let Some(others) = radii.get(1..).filter(|r| !r.is_empty()) {
        let camera = renderer.settings().camera();
        poses.extend(sample_companions(scene.key, &camera, &scene.pose, renderer.radius(), others));
    }
    poses
}

/// Renders pair `index` of `spec` (the condition applied).
#[must_use]
pub fn render_pair(renderer: &Renderer, spec: &DatasetSpec, index: u64) -> Pair {
    let key = PairKey { seed: spec.seed, split: spec.split, index };
    let settings = renderer.settings();
    let mut scene = sample_scene(key, &settings.camera(), renderer.radius(), settings.earth);
    scene.visible_light = spec.condition.visible_light();
    let poses = scene_poses(renderer, &scene);
    let mut frame = renderer.render_objects(&scene, &poses);
    perturb(spec.condition, &mut frame.visible, &mut key.rng(Purpose::Perturbation));
    Pair { scene, frame, poses }
}

/// File name of pair `index` inside `visible/` and `infrared/`.
#[must_use]
pub fn pair_file_name(index: u64) -> String {
    format!("{index:06}.png")
}

/// The `labels.csv` row of a pair (no newline). Translation in millimetres
/// and Euler angles in degrees of exactly the `f32` pose rendered; the sun
/// direction is the unit vector toward the sun in the camera frame.
#[must_use]
pub fn label_row(spec: &DatasetSpec, scene: &Scene) -> String {
    let name = pair_file_name(scene.key.index);
    let [x, y, z] = scene.pose.translation.map(|v| f64::from(v) * 1000.0);
    let e = scene.pose.euler;
    let [rx, ry, rz] = [e.rx, e.ry, e.rz].map(|a| f64::from(a).to_degrees());
    let [sx, sy, sz] = scene.sun;
    format!(
        "{},visible/{name},infrared/{name},{x:.3},{y:.3},{z:.3},{rx:.5},{ry:.5},{rz:.5},{sx:.6},{sy:.6},{sz:.6},{},{}",
        scene.key.index,
        spec.split.name(),
        spec.condition.name()
    )
}

/// The manifest (`manifest.json`) of a data set: everything needed to
/// regenerate it and to read it, nothing that varies between runs.
#[must_use]
pub fn manifest(renderer: &Renderer, spec: &DatasetSpec, output: &OutputOptions) -> serde_json::Value {
    let s = renderer.settings();
    let factor = output.downscale.max(1);
    let camera = s.camera().resampled(s.width / factor, s.height / factor);
    let ir = s.infrared;
    let mut manifest = serde_json::json!({
        "generator": "orbpose render (BVPE-synth)",
        "generator_version": env!("CARGO_PKG_VERSION"),
        "format_version": FORMAT_VERSION,
        "seed": spec.seed,
        "split": spec.split.name(),
        "condition": spec.condition.name(),
        "count": spec.count,
        "model": output.model,
        "downscale": factor,
        "settings": {
            "width": s.width,
            "height": s.height,
            "supersample": s.supersample,
            "exposure": s.exposure,
            "stars": s.stars,
            "earth": s.earth,
            "visible_noise": s.visible_noise,
            "infrared_noise": s.infrared_noise,
            "shadow_map_size": s.shadow_map_size,
        },
        "camera": {
            "fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy,
            "width": camera.width, "height": camera.height,
            "frame": "OpenCV: +x right, +y down, +z along the optical axis; pixel centres at integer + 0.5",
        },
        "pose_convention": "p_cam = R p_body + t; R = Rz(rz) Ry(ry) Rx(rx) (extrinsic x, then y, then z); labels: t in mm, angles in degrees",
        "infrared": {
            "band_um": [8.0, 14.0],
            "counts_per_radiance": ir.gain,
            "radiance_unit": "W m^-2 sr^-1",
            "offset_counts": ir.offset,
            "max_count": ir.max_count,
            "bits": 14,
            "netd_k": ir.netd_k,
            "blur_sigma_px": ir.blur_sigma_px,
            "radiance_from_counts": "(counts - offset_counts) / counts_per_radiance",
        },
        "visible": { "encoding": "sRGB, 8 bits per channel" },
        "files": {
            "visible": "visible/NNNNNN.png",
            "infrared": "infrared/NNNNNN.png",
            "labels": "labels.csv",
        },
    });
    if output.writes_ground_truth(renderer) {
        let objects = renderer.objects();
        let regions = objects.iter().map(|o| o.keypoints().len()).max().unwrap_or(0);
        let multi = objects.len() > 1;
        manifest["objects_mode"] = serde_json::json!(if multi { "multi" } else { "single" });
        manifest["objects"] = objects.iter().map(super::objects::ObjectModel::to_json).collect();
        manifest["ground_truth"] = manifest_section(XyzEncoding::for_objects(objects), regions);
        if multi {
            manifest["scene_objects"] = serde_json::json!({
                "target": "object 1, posed as in a single-object data set (labels.csv)",
                "others": "uniform orientation over SO(3), depth uniform on the target's range, image position aimed within 0.9 x the sum of the projected bounding radii of the target's with probability aimed_share, else uniform; at least half the bounding disc in view; bounding spheres at least clearance_m apart; an object that finds no place in 200 draws is left out (no objects.csv row)",
                "aimed_share": AIMED_SHARE,
                "clearance_m": CLEARANCE_M,
            });
        }
        if let Some(files) = manifest["files"].as_object_mut() {
            for (key, value) in [
                ("mask", "mask/NNNNNN.png"),
                ("xyz", "xyz/NNNNNN.png"),
                ("srm", "srm/NNNNNN.png"),
                ("objects", "objects.csv"),
                ("models", "models/obj_NNNNNN.ply"),
            ] {
                files.insert(key.into(), value.into());
            }
        }
    }
    manifest
}

fn io_error(path: &Path, e: &std::io::Error) -> RenderError {
    RenderError::Io { path: path.to_owned(), message: e.to_string() }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), RenderError> {
    fs::write(path, bytes).map_err(|e| io_error(path, &e))
}

/// Renders `spec` into `out`, stored as `output` says.
pub fn write_dataset(
    renderer: &Renderer,
    spec: &DatasetSpec,
    out: &Path,
    output: &OutputOptions,
) -> Result<DatasetSummary, RenderError> {
    if spec.count == 0 {
        return Err(RenderError::Settings("count must be at least 1".into()));
    }
    let s = renderer.settings();
    let factor = output.downscale;
    if factor == 0 || !s.width.is_multiple_of(factor) || !s.height.is_multiple_of(factor) {
        return Err(RenderError::Settings(format!(
            "downscale {factor} does not divide the image size {}x{}",
            s.width, s.height
        )));
    }
    let started = Instant::now();
    let (visible_dir, infrared_dir) = (out.join("visible"), out.join("infrared"));
    for dir in [&visible_dir, &infrared_dir] {
        fs::create_dir_all(dir).map_err(|e| io_error(dir, &e))?;
    }
    let truth = output.writes_ground_truth(renderer);
    let (mask_dir, xyz_dir, srm_dir, models_dir) =
        (out.join("mask"), out.join("xyz"), out.join("srm"), out.join("models"));
    let encoding = XyzEncoding::for_objects(renderer.objects());
    if truth {
        for dir in [&mask_dir, &xyz_dir, &srm_dir, &models_dir] {
            fs::create_dir_all(dir).map_err(|e| io_error(dir, &e))?;
        }
        for object in renderer.objects() {
            write_file(&models_dir.join(model_file_name(object.id())), object.to_ply().as_bytes())?;
        }
    }
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = output.threads {
        builder = builder.num_threads(n.max(1));
    }
    let pool = builder.build().map_err(|e| RenderError::Settings(format!("cannot start threads: {e}")))?;
    let bar = if output.progress { ProgressBar::new(spec.count) } else { ProgressBar::hidden() };
    if let Ok(style) =
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} pairs ({per_sec}, eta {eta})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    let rows: Vec<Result<(String, String), RenderError>> = pool.install(|| {
        (0..spec.count)
            .into_par_iter()
            .map(|index| {
                let mut pair = render_pair(renderer, spec, index);
                if factor > 1 {
                    pair.frame.visible = pair.frame.visible.downscale(factor);
                    pair.frame.infrared = pair.frame.infrared.downscale(factor);
                }
                let name = pair_file_name(index);
                let png_error = |path: PathBuf, e: super::image::PngError| RenderError::Png { path, message: e.0 };
                let vis_path = visible_dir.join(&name);
                let vis = pair.frame.visible.to_png().map_err(|e| png_error(vis_path.clone(), e))?;
                write_file(&vis_path, &vis)?;
                let ir_path = infrared_dir.join(&name);
                let ir = pair.frame.infrared.to_png().map_err(|e| png_error(ir_path.clone(), e))?;
                write_file(&ir_path, &ir)?;
                let mut object_rows = String::new();
                if truth {
                    let gt = renderer.ground_truth(&pair.poses, factor);
                    for (dir, png) in [
                        (&mask_dir, gt.mask_image().to_png()),
                        (&srm_dir, gt.regions_image().to_png()),
                        (&xyz_dir, gt.xyz_image(encoding).to_png()),
                    ] {
                        let path = dir.join(&name);
                        write_file(&path, &png.map_err(|e| png_error(path.clone(), e))?)?;
                    }
                    for o in &gt.objects {
                        let name = renderer.objects().iter().find(|m| m.id() == o.id).map_or("", |m| m.name());
                        let _ = writeln!(object_rows, "{}", object_row(index, name, o));
                    }
                }
                bar.inc(1);
                Ok((label_row(spec, &pair.scene), object_rows))
            })
            .collect()
    });
    bar.finish_and_clear();
    let mut labels = String::with_capacity(rows.len() * 128);
    labels.push_str(LABELS_HEADER);
    labels.push('\n');
    let mut objects = String::from(OBJECTS_HEADER);
    objects.push('\n');
    for row in rows {
        let (label, object_rows) = row?;
        let _ = writeln!(labels, "{label}");
        objects.push_str(&object_rows);
    }
    write_file(&out.join("labels.csv"), labels.as_bytes())?;
    if truth {
        write_file(&out.join("objects.csv"), objects.as_bytes())?;
    }
    let mut manifest_text = serde_json::to_string_pretty(&manifest(renderer, spec, output))
        .map_err(|e| RenderError::Settings(format!("cannot write the manifest: {e}")))?;
    manifest_text.push('\n');
    write_file(&out.join("manifest.json"), manifest_text.as_bytes())?;
    Ok(DatasetSummary { count: spec.count, elapsed: started.elapsed(), threads: pool.current_num_threads() })
}
