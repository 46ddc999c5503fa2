//! A rendered folder with ground truth in memory, and the zoomed-in training
//! samples of the implicit-pose family (GDR-Net style).
//!
//! ## What [`GtSet::load`] reads
//!
//! A folder written by `orbpose render` with ground truth (`--ground-truth`
//! or `--objects multi`; formats in [`crate::render::ground_truth`] and the
//! manifest's `ground_truth` section):
//!
//! - `manifest.json`: the stored camera (`camera`), the objects (`objects`:
//!   id, name, diameter, symmetry, model file, surface keypoints) and the
//!   model-coordinate encoding (`ground_truth.xyz`: `scale_m`,
//!   `offset_code`);
//! - `labels.csv`, `visible/`, `infrared/`: through
//!   [`crate::train::data::Dataset::load`] at the camera's size (the visible
//!   RGB888 image and the AGC'd 8-bit IR);
//! - `mask/`, `xyz/`, `srm/` per pair, named like the pair's visible image;
//!   every map must have the camera's size, every mask value be 0 or a
//!   manifest object's id, every surface region be 0 on the background and
//!   in `1..=R` (`R` = that object's keypoint count) on the object;
//!   model coordinates decode as `metres = (code − offset_code) · scale_m`
//!   (computed in `f64`, stored as `f32`), `[0, 0, 0]` where the mask is 0;
//! - `objects.csv`: one [`Instance`] per row, in file order (rows of pairs
//!   beyond `limit` are skipped; a row of a pair `labels.csv` does not list,
//!   of an unknown object, or a second row of one object in one pair is an
//!   error);
//! - `models/obj_NNNNNN.ply`: the vertices of each object's ASCII PLY
//!   ([`read_ply_vertices`]).
//!
//! Every error is a one-line `String` naming the file it concerns.
//!
//! ## Samples ([`roi_sample`], [`jittered_roi`])
//!
//! A sample is the `size × size` bilinear crop of a [`Roi`]
//! ([`orbpose_core::roi::crop_bilinear`], the same bytes the firmware gets)
//! and its targets on the `cells × cells` output grid, `cells = size / 2`:
//! each cell takes the labels of the stored pixel containing its centre
//! ([`Roi::cell_centre`], then `⌊x⌋, ⌊y⌋`), the background outside the
//! image. Training ROIs come from [`jittered_roi`], GDR-Net's dynamic
//! zoom-in around the visible box.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use orbpose_core::roi::{Roi, crop_bilinear};
use rand_core::Rng;

use crate::render::objects::model_file_name;
use crate::render::{Grey16Image, Rgb16Image};
use crate::train::data::Dataset;

pub use orbpose_core::roi::ZOOM_SCALE;

/// The stored camera (pinhole, OpenCV frame, pixel centres at integer + ½).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Focal length, x, pixels.
    pub fx: f32,
    /// Focal length, y, pixels.
    pub fy: f32,
    /// Principal point, x, pixels.
    pub cx: f32,
    /// Principal point, y, pixels.
    pub cy: f32,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
}

/// One object of the set: the manifest's description and its model points.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectModel {
    /// Its id (the value in the mask, ≥ 1).
    pub id: u16,
    /// Its name.
    pub name: String,
    /// Largest distance between two of its points, metres.
    pub diameter_m: f32,
    /// Whether it has a symmetry (`symmetry.kind` is not `"none"`): use
    /// ADD-S rather than ADD.
    pub symmetric: bool,
    /// The PLY's vertices, metres, body frame.
    pub points: Vec<[f32; 3]>,
    /// The largest `|coordinate|` per axis over `points`, metres: the
    /// normalisation of the model-coordinate targets.
    pub half_extent: [f32; 3],
    /// The surface keypoints (`srm_keypoints_m`); region `k` (1-based) is
    /// the part of the surface nearest `keypoints[k − 1]`.
    pub keypoints: Vec<[f32; 3]>,
}

/// One object in one pair (one `objects.csv` row).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Instance {
    /// Index into [`GtSet::pairs`].
    pub pair: usize,
    /// Index into [`GtSet::objects`].
    pub object: usize,
    /// `R` of `p_cam = R · p_body + t`, row by row.
    pub rotation: [[f32; 3]; 3],
    /// `t`, metres.
    pub translation: [f32; 3],
    /// Visible over amodal pixels (1: unoccluded, 0: out of view).
    pub visible_fraction: f32,
    /// `[x0, y0, x1, y1]` of its mask pixels (whole pixels, `x1`, `y1`
    /// exclusive); `None` when none is visible.
    pub visible_box: Option<[f32; 4]>,
}

/// The ground-truth maps of one pair, row-major at the camera's size.
#[derive(Debug, Clone, PartialEq)]
pub struct GtPair {
    /// Object id per pixel (0: background).
    pub mask: Vec<u16>,
    /// Body-frame point per pixel, metres (0 where the mask is 0).
    pub xyz: Vec<[f32; 3]>,
    /// Surface region per pixel, 1-based (0 where the mask is 0).
    pub srm: Vec<u16>,
}

/// A rendered folder with ground truth, in memory.
#[derive(Debug, Clone)]
pub struct GtSet {
    /// The stored camera.
    pub camera: Camera,
    /// The objects, in the manifest's order.
    pub objects: Vec<ObjectModel>,
    /// The maps, in `labels.csv` order.
    pub pairs: Vec<GtPair>,
    /// Every object of every loaded pair, in `objects.csv` order.
    pub instances: Vec<Instance>,
    /// The visible and IR images, in the same order as `pairs`.
    pub images: Dataset,
}

fn read_text(path: &Path) -> Result<String, String> {
    std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))
}

fn number(value: &serde_json::Value, name: &str) -> Result<f64, String> {
    value.get(name).and_then(serde_json::Value::as_f64).ok_or_else(|| format!("`{name}` is missing or not a number"))
}

fn parse_camera(manifest: &serde_json::Value) -> Result<Camera, String> {
    let c = manifest.get("camera").ok_or("no `camera`")?;
    let size = |name: &str| -> Result<usize, String> {
        let v = c.get(name).and_then(serde_json::Value::as_u64).filter(|&v| v > 0 && v <= 1 << 16);
        v.map(|v| v as usize).ok_or_else(|| format!("`camera.{name}` is missing or not in 1..=65536"))
    };
    let focal = |name: &str| -> Result<f32, String> {
        let v = number(c, name).map_err(|e| format!("camera: {e}"))? as f32;
        if v.is_finite() { Ok(v) } else { Err(format!("`camera.{name}` is not finite")) }
    };
    let camera = Camera {
        fx: focal("fx")?,
        fy: focal("fy")?,
        cx: focal("cx")?,
        cy: focal("cy")?,
        width: size("width")?,
        height: size("height")?,
    };
    if camera.fx <= 0.0 || camera.fy <= 0.0 {
        return Err("camera focal lengths must be positive".into());
    }
    Ok(camera)
}

/// `(scale_m, offset_code)` of the `xyz/` maps.
fn parse_xyz_encoding(manifest: &serde_json::Value) -> Result<(f64, f64), String> {
    let gt = manifest
        .get("ground_truth")
        .ok_or("no `ground_truth` section: render with --ground-truth or --objects multi")?;
    let xyz = gt.get("xyz").ok_or("no `ground_truth.xyz`")?;
    let scale = number(xyz, "scale_m").map_err(|e| format!("ground_truth.xyz: {e}"))?;
    let offset = number(xyz, "offset_code").map_err(|e| format!("ground_truth.xyz: {e}"))?;
    if !(scale.is_finite() && scale > 0.0 && (0.0..=65535.0).contains(&offset)) {
        return Err(format!("ground_truth.xyz: bad scale_m {scale} or offset_code {offset}"));
    }
    Ok((scale, offset))
}

/// The vertices of an ASCII PLY (`format ascii 1.0`) as the renderer writes
/// it: the `vertex` element's `x`, `y`, `z` properties (any scalar type, in
/// any position among its properties); other elements (faces) and
/// comments are skipped. Errors: not a PLY, another format, no vertex
/// element or no `x`/`y`/`z`, a list property on the vertices, a short or
/// malformed body, a value that is not a finite number.
pub fn read_ply_vertices(text: &str) -> Result<Vec<[f32; 3]>, String> {
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some("ply") {
        return Err("not a PLY file (no `ply` line)".into());
    }
    // (element name, count, property names) in header order.
    let mut elements: Vec<(String, usize, Vec<String>)> = Vec::new();
    let mut format_ok = false;
    let mut ended = false;
    for line in lines.by_ref() {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["end_header"] => {
                ended = true;
                break;
            }
            ["format", "ascii", "1.0"] => format_ok = true,
            ["format", other @ ..] => return Err(format!("unsupported PLY format `{}`", other.join(" "))),
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => {
                let count = count.parse().map_err(|e| format!("element `{name}` count `{count}`: {e}"))?;
                elements.push(((*name).to_owned(), count, Vec::new()));
            }
            ["property", "list", _, _, name] => {
                let element = elements.last_mut().ok_or("a property before any element")?;
                element.2.push(format!("list:{name}"));
            }
            ["property", _, name] => {
                let element = elements.last_mut().ok_or("a property before any element")?;
                element.2.push((*name).to_owned());
            }
            _ => return Err(format!("unreadable PLY header line `{line}`")),
        }
    }
    if !ended || !format_ok {
        return Err("PLY header has no `format ascii 1.0` or no `end_header`".into());
    }
    let position = elements.iter().position(|e| e.0 == "vertex").ok_or("PLY has no vertex element")?;
    let skip: usize = elements.iter().take(position).map(|e| e.1).sum();
    let (_, count, properties) = elements.get(position).ok_or("PLY has no vertex element")?;
    if properties.iter().any(|p| p.starts_with("list:")) {
        return Err("PLY vertices have a list property".into());
    }
    let axis = |name: &str| properties.iter().position(|p| p == name).ok_or(format!("PLY vertices have no `{name}`"));
    let (ix, iy, iz) = (axis("x")?, axis("y")?, axis("z")?);
    let mut body = lines.filter(|l| !l.trim().is_empty()).skip(skip);
    let mut points = Vec::with_capacity((*count).min(1 << 24));
    for k in 0..*count {
        let line = body.next().ok_or_else(|| format!("PLY ends after {k} of {count} vertices"))?;
        let values: Vec<&str> = line.split_whitespace().collect();
        if values.len() != properties.len() {
            return Err(format!("PLY vertex {k}: {} values for {} properties", values.len(), properties.len()));
        }
        let value = |i: usize| -> Result<f32, String> {
            let text = values.get(i).copied().unwrap_or_default();
            let v: f32 = text.parse().map_err(|e| format!("PLY vertex {k}: `{text}`: {e}"))?;
            if v.is_finite() { Ok(v) } else { Err(format!("PLY vertex {k}: `{text}` is not finite")) }
        };
        points.push([value(ix)?, value(iy)?, value(iz)?]);
    }
    Ok(points)
}

/// The manifest's objects and their models; errors are prefixed by the
/// file concerned (`manifest_path` or the PLY).
fn parse_objects(manifest: &serde_json::Value, manifest_path: &Path, dir: &Path) -> Result<Vec<ObjectModel>, String> {
    let in_manifest = |e: String| format!("{}: {e}", manifest_path.display());
    let entries = manifest
        .get("objects")
        .and_then(serde_json::Value::as_array)
        .ok_or_else(|| in_manifest("no `objects` list".into()))?;
    let mut objects: Vec<ObjectModel> = Vec::with_capacity(entries.len());
    for (k, o) in entries.iter().enumerate() {
        let id = o
            .get("id")
            .and_then(serde_json::Value::as_u64)
            .and_then(|v| u16::try_from(v).ok())
            .filter(|&v| v > 0)
            .ok_or_else(|| in_manifest(format!("objects[{k}]: `id` is missing or not in 1..=65535")))?;
        if objects.iter().any(|m| m.id == id) {
            return Err(in_manifest(format!("objects[{k}]: id {id} appears twice")));
        }
        let name = o.get("name").and_then(serde_json::Value::as_str).unwrap_or_default().to_owned();
        let diameter_m = number(o, "diameter_m").map_err(|e| in_manifest(format!("objects[{k}]: {e}")))? as f32;
        let kind = o
            .get("symmetry")
            .and_then(|s| s.get("kind"))
            .and_then(serde_json::Value::as_str)
            .ok_or_else(|| in_manifest(format!("objects[{k}]: no `symmetry.kind`")))?;
        let keypoints: Vec<[f32; 3]> = o
            .get("srm_keypoints_m")
            .map(|v| serde_json::from_value(v.clone()))
            .transpose()
            .map_err(|e| in_manifest(format!("objects[{k}]: `srm_keypoints_m`: {e}")))?
            .ok_or_else(|| in_manifest(format!("objects[{k}]: no `srm_keypoints_m`")))?;
        let file =
            o.get("model").and_then(serde_json::Value::as_str).map_or_else(|| model_file_name(id), str::to_owned);
        let ply = dir.join("models").join(&file);
        let points = read_ply_vertices(&read_text(&ply)?).map_err(|e| format!("{}: {e}", ply.display()))?;
        if points.is_empty() {
            return Err(format!("{}: no vertices", ply.display()));
        }
        if let Some(n) = o.get("points").and_then(serde_json::Value::as_u64)
            && n != points.len() as u64
        {
            return Err(format!("{}: {} vertices, the manifest says {n}", ply.display(), points.len()));
        }
        let mut half_extent = [0.0f32; 3];
        for p in &points {
            for (h, v) in half_extent.iter_mut().zip(p) {
                *h = h.max(v.abs());
            }
        }
        objects.push(ObjectModel { id, name, diameter_m, symmetric: kind != "none", points, half_extent, keypoints });
    }
    if objects.is_empty() {
        return Err(in_manifest("the `objects` list is empty".into()));
    }
    Ok(objects)
}

/// The `index` and the visible image's file name of every `labels.csv` row.
fn label_rows(labels: &str) -> Result<Vec<(u64, String)>, String> {
    let mut lines = labels.lines();
    let header: Vec<&str> = lines.next().ok_or("empty")?.split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).ok_or(format!("no `{name}` column"));
    let (index_col, visible_col) = (col("index")?, col("visible")?);
    lines
        .enumerate()
        .map(|(row, line)| {
            let fields: Vec<&str> = line.split(',').collect();
            let index = fields
                .get(index_col)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| format!("row {row}: bad or missing `index`"))?;
            let name = fields
                .get(visible_col)
                .and_then(|v| Path::new(v).file_name())
                .map(|n| n.to_string_lossy().into_owned())
                .ok_or_else(|| format!("row {row}: bad or missing `visible`"))?;
            Ok((index, name))
        })
        .collect()
}

fn read_map<T>(
    dir: &Path,
    sub: &str,
    name: &str,
    decode: impl Fn(&[u8]) -> Result<T, String>,
    size: impl Fn(&T) -> (u32, u32),
    camera: &Camera,
) -> Result<T, String> {
    let path = dir.join(sub).join(name);
    let image = decode(&read_bytes(&path)?).map_err(|e| format!("{}: {e}", path.display()))?;
    let (w, h) = size(&image);
    if (w as usize, h as usize) != (camera.width, camera.height) {
        return Err(format!("{}: {w}x{h}, not the camera's {}x{}", path.display(), camera.width, camera.height));
    }
    Ok(image)
}

fn load_pair(
    dir: &Path,
    name: &str,
    camera: &Camera,
    (scale_m, offset): (f64, f64),
    regions: &HashMap<u16, usize>,
) -> Result<GtPair, String> {
    let mask =
        read_map(dir, "mask", name, |b| Grey16Image::from_png(b).map_err(|e| e.0), |i| (i.width, i.height), camera)?;
    let xyz =
        read_map(dir, "xyz", name, |b| Rgb16Image::from_png(b).map_err(|e| e.0), |i| (i.width, i.height), camera)?;
    let srm =
        read_map(dir, "srm", name, |b| Grey16Image::from_png(b).map_err(|e| e.0), |i| (i.width, i.height), camera)?;
    let (mask_path, srm_path) = (dir.join("mask").join(name), dir.join("srm").join(name));
    for (i, (&id, &region)) in mask.data.iter().zip(&srm.data).enumerate() {
        let (x, y) = (i % camera.width, i / camera.width);
        if id == 0 {
            if region != 0 {
                return Err(format!("{}: region {region} on the background at ({x}, {y})", srm_path.display()));
            }
            continue;
        }
        let r =
            regions.get(&id).ok_or_else(|| format!("{}: unknown object id {id} at ({x}, {y})", mask_path.display()))?;
        if region == 0 || usize::from(region) > *r {
            return Err(format!(
                "{}: region {region} of object {id} at ({x}, {y}) is not in 1..={r}",
                srm_path.display()
            ));
        }
    }
    let metres = |code: u16| ((f64::from(code) - offset) * scale_m) as f32;
    let xyz = xyz
        .data
        .chunks_exact(3)
        .zip(&mask.data)
        .map(|(c, &id)| match (id, c) {
            (0, _) | (_, [] | [_] | [_, _]) => [0.0; 3],
            (_, [a, b, c, ..]) => [metres(*a), metres(*b), metres(*c)],
        })
        .collect();
    Ok(GtPair { mask: mask.data, xyz, srm: srm.data })
}

fn parse_instances(
    text: &str,
    pair_of: &HashMap<u64, usize>,
    known: &HashSet<u64>,
    objects: &[ObjectModel],
) -> Result<Vec<Instance>, String> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or("empty")?.split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).ok_or(format!("no `{name}` column"));
    let names = [
        "index",
        "object_id",
        "x_mm",
        "y_mm",
        "z_mm",
        "r11",
        "r12",
        "r13",
        "r21",
        "r22",
        "r23",
        "r31",
        "r32",
        "r33",
        "visible_fraction",
        "vis_x0",
        "vis_y0",
        "vis_x1",
        "vis_y1",
    ];
    let cols: Vec<usize> = names.iter().map(|n| col(n)).collect::<Result<_, _>>()?;
    let mut seen = HashSet::new();
    let mut instances = Vec::new();
    for (row, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split(',').collect();
        let field = |k: usize| -> &str {
            let c = cols.get(k).copied().unwrap_or(usize::MAX);
            fields.get(c).copied().unwrap_or_default()
        };
        let num = |k: usize| -> Result<f64, String> {
            let name = names.get(k).copied().unwrap_or_default();
            let v: f64 = field(k).parse().map_err(|e| format!("row {row}: `{name}` = `{}`: {e}", field(k)))?;
            if v.is_finite() { Ok(v) } else { Err(format!("row {row}: `{name}` is not finite")) }
        };
        let index: u64 = field(0).parse().map_err(|e| format!("row {row}: `index` = `{}`: {e}", field(0)))?;
        if !known.contains(&index) {
            return Err(format!("row {row}: pair {index} is not in labels.csv"));
        }
        let Some(&pair) = pair_of.get(&index) else {
            continue; // beyond `limit`
        };
        let id: u16 = field(1).parse().map_err(|e| format!("row {row}: `object_id` = `{}`: {e}", field(1)))?;
        let object = objects.iter().position(|o| o.id == id).ok_or(format!("row {row}: unknown object id {id}"))?;
        if !seen.insert((pair, object)) {
            return Err(format!("row {row}: object {id} appears twice in pair {index}"));
        }
        let translation = [num(2)? / 1000.0, num(3)? / 1000.0, num(4)? / 1000.0].map(|v| v as f32);
        let mut rotation = [[0.0f32; 3]; 3];
        for (i, r) in rotation.iter_mut().enumerate() {
            for (j, v) in r.iter_mut().enumerate() {
                *v = num(5 + 3 * i + j)? as f32;
            }
        }
        let visible_fraction = num(14)? as f32;
        let box_fields = [15, 16, 17, 18].map(|k| field(k).trim().is_empty());
        let visible_box = if box_fields.iter().all(|&empty| empty) {
            None
        } else {
            let b = [num(15)?, num(16)?, num(17)?, num(18)?].map(|v| v as f32);
            if b[2] <= b[0] || b[3] <= b[1] {
                return Err(format!("row {row}: empty visible box {b:?}"));
            }
            Some(b)
        };
        instances.push(Instance { pair, object, rotation, translation, visible_fraction, visible_box });
    }
    Ok(instances)
}

impl GtSet {
    /// Loads the rendered folder `dir` with its ground truth (see the module
    /// docs for what is read and checked); at most `limit` pairs (the first
    /// ones of `labels.csv`) when given. Errors name the file concerned.
    pub fn load(dir: &Path, limit: Option<usize>) -> Result<Self, String> {
        let manifest_path = dir.join("manifest.json");
        let manifest: serde_json::Value = serde_json::from_str(&read_text(&manifest_path)?)
            .map_err(|e| format!("{}: {e}", manifest_path.display()))?;
        let in_manifest = |e: String| format!("{}: {e}", manifest_path.display());
        let camera = parse_camera(&manifest).map_err(in_manifest)?;
        let encoding = parse_xyz_encoding(&manifest).map_err(in_manifest)?;
        let objects = parse_objects(&manifest, &manifest_path, dir)?;
        let labels_path = dir.join("labels.csv");
        let rows = label_rows(&read_text(&labels_path)?).map_err(|e| format!("{}: {e}", labels_path.display()))?;
        let images = Dataset::load(dir, camera.width, camera.height, limit)?;
        let loaded: Vec<&(u64, String)> = rows.iter().take(limit.unwrap_or(usize::MAX)).collect();
        if loaded.len() != images.samples.len() {
            return Err(format!(
                "{}: {} rows but {} image pairs loaded",
                labels_path.display(),
                loaded.len(),
                images.samples.len()
            ));
        }
        let regions: HashMap<u16, usize> = objects.iter().map(|o| (o.id, o.keypoints.len())).collect();
        let pairs = loaded
            .iter()
            .map(|(_, name)| load_pair(dir, name, &camera, encoding, &regions))
            .collect::<Result<Vec<_>, _>>()?;
        let mut pair_of = HashMap::new();
        for (k, (index, _)) in loaded.iter().enumerate() {
            if pair_of.insert(*index, k).is_some() {
                return Err(format!("{}: pair {index} listed twice", labels_path.display()));
            }
        }
        let known: HashSet<u64> = rows.iter().map(|(i, _)| *i).collect();
        let objects_path = dir.join("objects.csv");
        let instances = parse_instances(&read_text(&objects_path)?, &pair_of, &known, &objects)
            .map_err(|e| format!("{}: {e}", objects_path.display()))?;
        Ok(Self { camera, objects, pairs, instances, images })
    }
}

/// One training sample: the crop and its targets on the `cells × cells`
/// output grid (`cells = size / 2`), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RoiSample {
    /// Index into [`GtSet::instances`].
    pub instance: usize,
    /// The ROI cropped.
    pub roi: Roi,
    /// The crop, `size × size × 3` bytes (RGB).
    pub image: Vec<u8>,
    /// 1 where the cell centre's pixel belongs to this instance's object,
    /// else 0.
    pub mask: Vec<f32>,
    /// The surface region (`1..=R`) of this object's pixels, 0 elsewhere
    /// (other objects included).
    pub srm: Vec<u32>,
    /// The body-frame point divided by the object's half extent per axis,
    /// clamped to `[-1, 1]`, 0 where `mask` is 0. (The clamp only ever
    /// removes the `xyz/` code's quantisation, at most half a `scale_m`
    /// step, by which a surface point can lie beyond the vertices' extent.)
    pub xyz: Vec<[f32; 3]>,
}

/// The row-major index of the stored pixel containing `(x, y)`, `None`
/// outside the image (or for a non-finite point).
fn pixel_at(x: f32, y: f32, width: usize, height: usize) -> Option<usize> {
    let (fx, fy) = (x.floor(), y.floor());
    let inside = fx >= 0.0 && fy >= 0.0 && fx < width as f32 && fy < height as f32;
    inside.then(|| fy as usize * width + fx as usize)
}

/// The sample of `instance` in `roi`: `rgb` (the pair's RGB image,
/// `camera.width × camera.height × 3`, the fused image or the visible one)
/// cropped to `size × size` by [`crop_bilinear`], and the targets on the
/// `size / 2` grid, each read from the stored pixel containing the cell's
/// centre (nearest sampling; background outside the image). Errors: an
/// unknown instance, `size` zero or odd, `rgb` of the wrong length, a ROI
/// the crop refuses.
pub fn roi_sample(set: &GtSet, instance: usize, roi: Roi, rgb: &[u8], size: usize) -> Result<RoiSample, String> {
    let inst = set.instances.get(instance).ok_or_else(|| format!("no instance {instance}"))?;
    let pair = set.pairs.get(inst.pair).ok_or_else(|| format!("instance {instance}: no pair {}", inst.pair))?;
    let object =
        set.objects.get(inst.object).ok_or_else(|| format!("instance {instance}: no object {}", inst.object))?;
    if size == 0 || !size.is_multiple_of(2) {
        return Err(format!("crop size {size} is not a positive even number"));
    }
    let (width, height) = (set.camera.width, set.camera.height);
    if rgb.len() != width * height * 3 {
        return Err(format!("RGB image of {} bytes, not {width}x{height}x3", rgb.len()));
    }
    let len = size.checked_mul(size).and_then(|n| n.checked_mul(3)).ok_or(format!("crop size {size} too large"))?;
    let mut image = vec![0u8; len];
    crop_bilinear(rgb, width, height, 3, &roi, size, &mut image)
        .map_err(|e| format!("instance {instance}: cannot crop {roi:?}: {e}"))?;
    let cells = size / 2;
    let n = cells * cells;
    let (mut mask, mut srm, mut xyz) = (vec![0.0f32; n], vec![0u32; n], vec![[0.0f32; 3]; n]);
    let normalise = |p: &[f32; 3]| {
        let mut q = [0.0f32; 3];
        for ((q, v), h) in q.iter_mut().zip(p).zip(&object.half_extent) {
            *q = if *h > 0.0 { (v / h).clamp(-1.0, 1.0) } else { 0.0 };
        }
        q
    };
    for (k, ((m, s), p)) in mask.iter_mut().zip(&mut srm).zip(&mut xyz).enumerate() {
        let (x, y) = roi.cell_centre(k / cells, k % cells, cells);
        let Some(i) = pixel_at(x, y, width, height) else { continue };
        if pair.mask.get(i) != Some(&object.id) {
            continue;
        }
        *m = 1.0;
        *s = pair.srm.get(i).copied().map_or(0, u32::from);
        *p = pair.xyz.get(i).map_or([0.0; 3], normalise);
    }
    Ok(RoiSample { instance, roi, image, mask, srm, xyz })
}

/// A uniform draw in `[-1, 1)` (24 bits).
fn symmetric_uniform(rng: &mut rand_pcg::Pcg64) -> f32 {
    (rng.next_u32() >> 8) as f32 / 8_388_608.0 - 1.0
}

/// GDR-Net's dynamic zoom-in for training: the visible box's centre shifted
/// by up to `±shift ×` (box width, box height) and the zoom scale
/// [`ZOOM_SCALE`]` × (1 ± scale_jitter)`, each uniform, drawn from `rng` in
/// the order x shift, y shift, scale; the side is the scale times the box's
/// longer side. `None` (and nothing drawn) when the instance has no visible
/// box; `None` also when the result is not a valid [`Roi`] (a non-finite or
/// too large jitter, a scale ≤ 0).
pub fn jittered_roi(inst: &Instance, rng: &mut rand_pcg::Pcg64, shift: f32, scale_jitter: f32) -> Option<Roi> {
    let [x0, y0, x1, y1] = inst.visible_box?;
    let (w, h) = (x1 - x0, y1 - y0);
    let (dx, dy, ds) = (symmetric_uniform(rng), symmetric_uniform(rng), symmetric_uniform(rng));
    let cx = 0.5 * (x0 + x1) + shift * w * dx;
    let cy = 0.5 * (y0 + y1) + shift * h * dy;
    let scale = ZOOM_SCALE * (1.0 + scale_jitter * ds);
    Roi::new(cx, cy, scale * w.max(h)).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error;

    use rand_core::SeedableRng;

    use crate::render::{
        Condition, DatasetSpec, OutputOptions, RenderSettings, Renderer, Split, catalogue, write_dataset,
    };

    type TestResult = Result<(), Box<dyn Error>>;

    const PAIRS: u64 = 4;
    const REGIONS: u32 = 8;

    /// A small multi-object folder (320×256 rendered, stored at 160×128)
    /// in a temporary folder of its own, removed when it drops.
    fn folder() -> Result<tempfile::TempDir, Box<dyn Error>> {
        let dir = tempfile::Builder::new().prefix("orbpose-implicit-data-").tempdir()?;
        let settings =
            RenderSettings { width: 320, height: 256, supersample: 1, shadow_map_size: 256, ..Default::default() };
        let renderer = Renderer::with_objects(catalogue(REGIONS)?, settings)?;
        let spec = DatasetSpec { seed: 11, split: Split::Train, condition: Condition::Normal, count: PAIRS };
        write_dataset(&renderer, &spec, dir.path(), &OutputOptions { downscale: 2, ..OutputOptions::default() })?;
        Ok(dir)
    }

    fn objects_rows(dir: &Path) -> Result<Vec<Vec<String>>, Box<dyn Error>> {
        let text = std::fs::read_to_string(dir.join("objects.csv"))?;
        Ok(text.lines().skip(1).map(|l| l.split(',').map(str::to_owned).collect()).collect())
    }

    fn copy_tree(from: &Path, to: &Path) -> TestResult {
        let _ = std::fs::remove_dir_all(to);
        std::fs::create_dir_all(to)?;
        for entry in std::fs::read_dir(from)? {
            let path = entry?.path();
            let target = to.join(path.file_name().ok_or("no name")?);
            if path.is_dir() { copy_tree(&path, &target)? } else { std::fs::copy(&path, &target).map(|_| ())? }
        }
        Ok(())
    }

    #[test]
    fn loads_the_rendered_folder_with_its_counts_camera_and_models() -> TestResult {
        let tmp = folder()?;
        let dir = tmp.path();
        let set = GtSet::load(dir, None)?;
        let rows = objects_rows(dir)?;
        assert_eq!((set.pairs.len(), set.images.samples.len()), (PAIRS as usize, PAIRS as usize));
        assert_eq!(set.instances.len(), rows.len(), "one instance per objects.csv row");
        let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("manifest.json"))?)?;
        let c = &manifest["camera"];
        assert_eq!((set.camera.width, set.camera.height), (160, 128));
        assert_eq!(f64::from(set.camera.fx), c["fx"].as_f64().ok_or("fx")? as f32 as f64);
        assert_eq!(f64::from(set.camera.cy), c["cy"].as_f64().ok_or("cy")? as f32 as f64);
        assert_eq!(set.objects.iter().map(|o| o.id).collect::<Vec<_>>(), vec![1, 2, 3]);
        assert_eq!(set.objects.iter().map(|o| o.symmetric).collect::<Vec<_>>(), vec![false, true, false]);
        for (o, m) in set.objects.iter().zip(manifest["objects"].as_array().ok_or("objects")?) {
            assert_eq!(o.points.len() as u64, m["points"].as_u64().ok_or("points")?);
            assert_eq!(o.keypoints.len(), REGIONS as usize);
            assert!((f64::from(o.diameter_m) - m["diameter_m"].as_f64().ok_or("d")?).abs() < 1e-6);
            for axis in 0..3 {
                let max = o.points.iter().map(|p| p[axis].abs()).fold(0.0f32, f32::max);
                assert!(max > 0.0 && o.half_extent[axis] == max);
            }
        }
        for (inst, row) in set.instances.iter().zip(&rows) {
            assert_eq!(inst.pair.to_string(), row[0]);
            assert_eq!(set.objects[inst.object].id.to_string(), row[1]);
            assert!((inst.translation[2] * 1000.0 - row[5].parse::<f32>()?).abs() < 1e-2);
            assert_eq!(inst.visible_box.is_some(), !row[21].is_empty());
            // R is a rotation.
            let r = inst.rotation;
            let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
                - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
                + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
            assert!((det - 1.0).abs() < 1e-4, "det {det}");
        }
        assert!(set.instances.iter().filter(|i| i.visible_box.is_some()).count() >= 4);
        // A limit loads the first pairs and their rows only.
        let two = GtSet::load(dir, Some(2))?;
        assert_eq!((two.pairs.len(), two.images.samples.len()), (2, 2));
        assert_eq!(two.instances.len(), rows.iter().filter(|r| r[0] == "0" || r[0] == "1").count());
        assert_eq!(two.pairs[1], set.pairs[1]);
        Ok(())
    }

    #[test]
    fn xyz_decodes_by_the_manifest_formula() -> TestResult {
        let tmp = folder()?;
        let dir = tmp.path();
        let set = GtSet::load(dir, None)?;
        let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("manifest.json"))?)?;
        let scale = manifest["ground_truth"]["xyz"]["scale_m"].as_f64().ok_or("scale_m")?;
        let mut on_object = 0;
        for (k, pair) in set.pairs.iter().enumerate() {
            let name = format!("{k:06}.png");
            let mask = Grey16Image::from_png(&std::fs::read(dir.join("mask").join(&name))?)?;
            let xyz = Rgb16Image::from_png(&std::fs::read(dir.join("xyz").join(&name))?)?;
            assert_eq!(pair.mask, mask.data);
            for (i, &id) in mask.data.iter().enumerate() {
                let expected: [f32; 3] = if id == 0 {
                    [0.0; 3]
                } else {
                    on_object += 1;
                    [0, 1, 2].map(|c| ((f64::from(xyz.data[3 * i + c]) - 32768.0) * scale) as f32)
                };
                assert_eq!(pair.xyz[i], expected, "pair {k} pixel {i}");
            }
        }
        assert!(on_object > 500, "{on_object}");
        Ok(())
    }

    #[test]
    fn a_one_pixel_per_cell_roi_holds_exactly_the_instance_pixels() -> TestResult {
        let tmp = folder()?;
        let set = GtSet::load(tmp.path(), None)?;
        let (w, h) = (set.camera.width, set.camera.height);
        let mut checked = 0;
        for (k, inst) in set.instances.iter().enumerate() {
            let Some([x0, y0, x1, y1]) = inst.visible_box else { continue };
            // Whole pixels around the box with a margin of 3, one cell each.
            let cells = ((x1 - x0).max(y1 - y0) as usize) + 6;
            let (left, top) = (x0 - 3.0, y0 - 3.0);
            let side = cells as f32;
            let roi = Roi::new(left + side / 2.0, top + side / 2.0, side)?;
            let rgb = &set.images.samples[inst.pair].visible;
            let sample = roi_sample(&set, k, roi, rgb, 2 * cells)?;
            assert_eq!(sample.image.len(), 4 * cells * cells * 3);
            let pair = &set.pairs[inst.pair];
            let object = &set.objects[inst.object];
            let mut inside = 0;
            for row in 0..cells {
                for col in 0..cells {
                    let (px, py) = (left as i64 + col as i64, top as i64 + row as i64);
                    let cell = row * cells + col;
                    let pixel = (px >= 0 && py >= 0 && (px as usize) < w && (py as usize) < h)
                        .then(|| py as usize * w + px as usize);
                    let own = pixel.is_some_and(|i| pair.mask[i] == object.id);
                    assert_eq!(sample.mask[cell], if own { 1.0 } else { 0.0 }, "instance {k} cell ({row}, {col})");
                    if let (true, Some(i)) = (own, pixel) {
                        inside += 1;
                        assert_eq!(sample.srm[cell], u32::from(pair.srm[i]));
                        for a in 0..3 {
                            let expected = (pair.xyz[i][a] / object.half_extent[a]).clamp(-1.0, 1.0);
                            assert_eq!(sample.xyz[cell][a], expected);
                        }
                    }
                }
            }
            let total = pair.mask.iter().filter(|&&m| m == object.id).count();
            assert_eq!(inside, total, "instance {k}: every pixel of it is in the ROI");
            assert_eq!(sample.mask.iter().sum::<f32>() as usize, total);
            checked += 1;
        }
        assert!(checked >= 4);
        Ok(())
    }

    #[test]
    fn targets_are_in_range_for_zoomed_and_jittered_rois() -> TestResult {
        let tmp = folder()?;
        let set = GtSet::load(tmp.path(), None)?;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let mut foreground = 0;
        for (k, inst) in set.instances.iter().enumerate() {
            let Some([x0, y0, x1, y1]) = inst.visible_box else { continue };
            let regions = set.objects[inst.object].keypoints.len() as u32;
            let mut rois = vec![Roi::around_box(x0, y0, x1, y1, ZOOM_SCALE)?];
            rois.extend((0..3).filter_map(|_| jittered_roi(inst, &mut rng, 0.25, 0.25)));
            assert_eq!(rois.len(), 4);
            for roi in rois {
                let sample = roi_sample(&set, k, roi, &set.images.samples[inst.pair].visible, 64)?;
                assert_eq!((sample.mask.len(), sample.srm.len(), sample.xyz.len()), (1024, 1024, 1024));
                assert_eq!(sample.image.len(), 64 * 64 * 3);
                for ((&m, &s), p) in sample.mask.iter().zip(&sample.srm).zip(&sample.xyz) {
                    if m == 1.0 {
                        foreground += 1;
                        assert!((1..=regions).contains(&s), "region {s}");
                        assert!(p.iter().all(|v| v.abs() <= 1.0), "{p:?}");
                    } else {
                        assert_eq!((m, s, *p), (0.0, 0, [0.0; 3]));
                    }
                }
            }
        }
        assert!(foreground > 1000, "{foreground}");
        Ok(())
    }

    #[test]
    fn a_roi_outside_the_image_is_all_background() -> TestResult {
        let tmp = folder()?;
        let set = GtSet::load(tmp.path(), None)?;
        let rgb = &set.images.samples[0].visible;
        for roi in [Roi::new(-100.0, 50.0, 40.0)?, Roi::new(80.0, 300.0, 60.0)?, Roi::new(400.0, -90.0, 10.0)?] {
            let sample = roi_sample(&set, 0, roi, rgb, 16)?;
            assert!(sample.image.iter().all(|&v| v == 0));
            assert!(sample.mask.iter().all(|&v| v == 0.0) && sample.srm.iter().all(|&v| v == 0));
            assert!(sample.xyz.iter().all(|p| *p == [0.0; 3]));
            assert_eq!((sample.mask.len(), sample.instance, sample.roi), (64, 0, roi));
        }
        Ok(())
    }

    #[test]
    fn roi_sample_refuses_bad_arguments() -> TestResult {
        let tmp = folder()?;
        let set = GtSet::load(tmp.path(), Some(1))?;
        let rgb = &set.images.samples[0].visible;
        let roi = Roi::new(80.0, 64.0, 32.0)?;
        assert!(roi_sample(&set, 0, roi, rgb, 16).is_ok());
        for (instance, roi, len, size, needle) in [
            (set.instances.len(), roi, rgb.len(), 16, "no instance"),
            (0, roi, rgb.len(), 15, "even"),
            (0, roi, rgb.len(), 0, "even"),
            (0, roi, rgb.len() - 3, 16, "bytes"),
            (0, Roi { side: f32::NAN, ..roi }, rgb.len(), 16, "cannot crop"),
            (0, Roi { side: -1.0, ..roi }, rgb.len(), 16, "cannot crop"),
        ] {
            let err = roi_sample(&set, instance, roi, &rgb[..len], size).err().ok_or("accepted")?;
            assert!(err.contains(needle), "{err}");
        }
        Ok(())
    }

    #[test]
    fn jittered_rois_are_seeded_and_stay_within_their_bounds() -> TestResult {
        let inst = Instance {
            pair: 0,
            object: 0,
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation: [0.0, 0.0, 3.0],
            visible_fraction: 1.0,
            visible_box: Some([40.0, 30.0, 60.0, 40.0]),
        };
        let draw = |seed: u64| -> Vec<Option<Roi>> {
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            (0..200).map(|_| jittered_roi(&inst, &mut rng, 0.25, 0.25)).collect()
        };
        let (a, b, c) = (draw(1), draw(1), draw(2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let (mut dx_min, mut dx_max) = (f32::MAX, f32::MIN);
        for roi in a.into_iter().map(|r| r.ok_or("no roi")).collect::<Result<Vec<_>, _>>()? {
            let (dx, dy) = (roi.cx - 50.0, roi.cy - 35.0);
            assert!(dx.abs() <= 0.25 * 20.0 && dy.abs() <= 0.25 * 10.0, "{roi:?}");
            assert!(roi.side >= 1.5 * 0.75 * 20.0 - 1e-4 && roi.side <= 1.5 * 1.25 * 20.0 + 1e-4, "{roi:?}");
            (dx_min, dx_max) = (dx_min.min(dx), dx_max.max(dx));
        }
        assert!(dx_min < -4.0 && dx_max > 4.0, "the shift spans its range: {dx_min} {dx_max}");
        // No jitter: GDR-Net's zoom-in around the box.
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        assert_eq!(jittered_roi(&inst, &mut rng, 0.0, 0.0), Some(Roi::around_box(40.0, 30.0, 60.0, 40.0, 1.5)?));
        // No box, no ROI; bad jitter, no ROI.
        assert_eq!(jittered_roi(&Instance { visible_box: None, ..inst }, &mut rng, 0.25, 0.25), None);
        assert_eq!(jittered_roi(&inst, &mut rng, f32::NAN, 0.25), None);
        assert_eq!(jittered_roi(&inst, &mut rng, 0.0, f32::INFINITY), None);
        Ok(())
    }

    #[test]
    fn bad_folders_are_errors_naming_the_file() -> TestResult {
        let tmp = folder()?;
        let dir = tmp.path();
        let missing = dir.join("no-such-folder");
        let err = GtSet::load(&missing, None).err().ok_or("accepted")?;
        assert!(err.contains("manifest.json") && err.contains("no-such-folder"), "{err}");

        let scratch = tempfile::Builder::new().prefix("orbpose-implicit-data-bad-").tempdir()?;
        let bad = scratch.path().join("set");
        type Mutation = fn(&Path) -> std::io::Result<()>;
        let cases: [(&str, Mutation, &str); 9] = [
            ("objects.csv missing", |d| std::fs::remove_file(d.join("objects.csv")), "objects.csv"),
            ("no ground truth", |d| strip_manifest(d, "ground_truth"), "ground_truth"),
            ("no camera", |d| strip_manifest(d, "camera"), "camera"),
            (
                "broken PLY",
                |d| std::fs::write(d.join("models/obj_000002.ply"), "ply\nformat binary\n"),
                "obj_000002.ply",
            ),
            ("short PLY", |d| truncate(&d.join("models/obj_000003.ply"), 400), "obj_000003.ply"),
            ("mask missing", |d| std::fs::remove_file(d.join("mask/000001.png")), "mask/000001.png"),
            ("srm not a PNG", |d| std::fs::write(d.join("srm/000002.png"), "x"), "srm/000002.png"),
            ("unknown object", |d| edit(&d.join("objects.csv"), ",2,rocket-body,", ",9,rocket-body,"), "objects.csv"),
            ("mask of another size", |d| resize_mask(&d.join("mask/000000.png")), "mask/000000.png"),
        ];
        for (what, mutate, needle) in cases {
            copy_tree(dir, &bad)?;
            mutate(&bad)?;
            let err = GtSet::load(&bad, None).err().ok_or(format!("{what}: accepted"))?;
            assert!(err.contains(needle) && !err.contains('\n'), "{what}: {err}");
        }
        Ok(())
    }

    fn strip_manifest(dir: &Path, key: &str) -> std::io::Result<()> {
        let path = dir.join("manifest.json");
        let mut manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(&path)?)?;
        if let Some(m) = manifest.as_object_mut() {
            m.remove(key);
        }
        std::fs::write(&path, manifest.to_string())
    }

    fn truncate(path: &Path, len: usize) -> std::io::Result<()> {
        let text = std::fs::read(path)?;
        std::fs::write(path, &text[..len.min(text.len())])
    }

    fn edit(path: &Path, from: &str, to: &str) -> std::io::Result<()> {
        let text = std::fs::read_to_string(path)?;
        std::fs::write(path, text.replacen(from, to, 1))
    }

    fn resize_mask(path: &Path) -> std::io::Result<()> {
        let png = Grey16Image::new(80, 64).to_png().map_err(|e| std::io::Error::other(e.0))?;
        std::fs::write(path, png)
    }

    #[test]
    fn the_ply_reader_reads_vertices_and_refuses_bad_files() {
        let good = "ply\nformat ascii 1.0\ncomment x\nelement vertex 2\nproperty float x\nproperty float y\n\
                    property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n\
                    0.5 -1 2\n3 4 5.25\n3 0 1 1\n";
        assert_eq!(read_ply_vertices(good), Ok(vec![[0.5, -1.0, 2.0], [3.0, 4.0, 5.25]]));
        // Another property order, an element before the vertices, extra properties.
        let shuffled = "ply\nformat ascii 1.0\nelement camera 1\nproperty float k\nelement vertex 1\n\
                        property float z\nproperty uchar red\nproperty float x\nproperty float y\nend_header\n\
                        9\n1 255 2 3\n";
        assert_eq!(read_ply_vertices(shuffled), Ok(vec![[2.0, 3.0, 1.0]]));
        for bad in [
            "",
            "obj\n",
            "ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nend_header\n",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n",
            "ply\nformat ascii 1.0\nelement face 0\nend_header\n",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
            "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2\n",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 nan 2\n",
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 a 2\n",
            "ply\nformat ascii 1.0\nelement vertex x\nend_header\n",
            "ply\nformat ascii 1.0\nproperty float x\nend_header\n",
        ] {
            assert!(read_ply_vertices(bad).is_err(), "{bad:?}");
        }
    }
}
