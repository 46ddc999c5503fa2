//! Evaluation of the implicit-pose network: ADD(-S) at 0.1·d per object
//! (BOP's definitions, [`crate::eval::add`]), for the network's own pose
//! (DP-PnP or the plain head, decoded by
//! [`orbpose_core::model::implicit::decode_pose`]) and for the classical
//! baseline on its correspondences: RANSAC EPnP with Gauss–Newton
//! refinement ([`orbpose_core::pnp::ransac`]) on the cells the mask head
//! marks, each cell's centre against its XYZ estimate, inliers within one
//! cell (at least 2 px).
//!
//! The crops come from the ground-truth visible boxes (GDR-Net's zoom of
//! 1.5, no jitter), or from the detector's boxes: the ground-truth ones
//! score the pose network alone. With `crops > 1` the network's pose is
//! the mean over the box's crop and shifted copies of it
//! ([`implicit::averaging_crop`], [`PoseMean`]), as the boards compute it,
//! and so is EPnP's (each crop's on that crop's maps).

use orbpose_core::model::implicit::{self, MASK_OUTPUT, PoseMean, RT_OUTPUT, SRM_OUTPUT, XYZ_OUTPUT, decode_pose};
use orbpose_core::model::{Arch, ValidatedModel};
use orbpose_core::pnp::{self, Correspondence};
use orbpose_core::pose::{Camera, RigidPose};
use orbpose_core::roi::Roi;
use rayon::prelude::*;
use serde_json::{Value, json};

use super::data::{GtSet, ObjectModel, RoiSample, ZOOM_SCALE, roi_sample};
use super::train::{PoseOutputs, canonical_rotation, float_outputs, prepare, roi_input, trainable};
use crate::eval::add::{self, AddScore};
use crate::float::FloatNet;
use crate::parity::{self, AlignedBlob};

type Result<T> = std::result::Result<T, String>;

/// What runs the pose network on one crop.
pub enum Predictor<'a> {
    /// The float model.
    Float(&'a FloatNet),
    /// The int8 core on a blob.
    Int8 {
        /// The description.
        arch: &'a Arch,
        /// The blob, aligned.
        blob: &'a AlignedBlob,
    },
}

impl Predictor<'_> {
    fn arch(&self) -> &Arch {
        match self {
            Self::Float(net) => net.arch(),
            Self::Int8 { arch, .. } => arch,
        }
    }
}

/// The int8 outputs of the crop `x` (NHWC bytes), dequantised.
fn int8_outputs(model: &ValidatedModel<'_>, arena: &mut [i8], x: &[u8]) -> Result<PoseOutputs> {
    model.run_on(arena, &parity::images_to_int8(x)).map_err(|e| e.to_string())?;
    let out = |o: usize| -> Result<Vec<f32>> {
        let q = model.output(arena, o).map_err(|e| e.to_string())?;
        Ok(parity::dequantize(q, model.output_quant(o)))
    };
    Ok(PoseOutputs {
        mask: out(MASK_OUTPUT)?,
        srm: out(SRM_OUTPUT)?,
        xyz: out(XYZ_OUTPUT)?,
        rt: out(RT_OUTPUT)?.try_into().map_err(|_| "RT head is not 12 wide")?,
    })
}

/// One instance's result.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceResult {
    /// Index in the set's instances.
    pub instance: usize,
    /// The truth (canonical for symmetric objects: ADD-S ignores it).
    pub truth: RigidPose,
    /// The network's pose, the mean over the averaging crops whose pose
    /// decoded ([`evaluate`]'s `crops`); none if none did.
    pub network: Option<RigidPose>,
    /// EPnP + RANSAC + refinement on the predicted correspondences, the
    /// mean over the averaging crops where it found a pose; none if it
    /// found none.
    pub epnp: Option<RigidPose>,
    /// The two combined ([`implicit::fuse_pose`]): for an object without a
    /// symmetry axis EPnP's rotation with the mean of the two translations
    /// where their depths agree, else (and for a symmetric object) the
    /// network's pose.
    pub fused: Option<RigidPose>,
    /// Cells the mask head marks (the EPnP correspondences).
    pub correspondences: usize,
    /// Intersection over union of the marked cells and the instance's.
    pub mask_iou: f64,
    /// Mean distance of the XYZ estimate from the truth on the instance's
    /// cells, metres (for the symmetric object, from the canonical truth
    /// the network is trained to give).
    pub xyz_error_m: f64,
    /// The smaller of [`Self::xyz_error_m`] and the mean distance from the
    /// truth turned half a turn about body `z`: whether a map is right up
    /// to that turn (as `train --half-turn` trains it).
    pub xyz_error_half_turn_m: f64,
    /// The XYZ estimate's spread over the truth's on the instance's cells
    /// (root-mean-square distance from the centroid, each): 1 for a map of
    /// the right size; a network that hedges towards the object's mean
    /// gives less, and EPnP on such a map puts the object too near.
    pub xyz_spread_ratio: f64,
    /// The share of the instance's cells whose surface region, the SRM
    /// head's most likely class, is the truth's (canonical for the
    /// symmetric object, as trained).
    pub srm_accuracy: f64,
    /// [`Self::xyz_spread_ratio`] of the SRM map read as points: each
    /// cell's most likely region's keypoint (the background class as the
    /// object's origin). Cross-entropy picks a region rather than
    /// averaging them, so where the XYZ map hedges between look-alike
    /// parts of the object this stays near 1 if the SRM head commits.
    pub srm_spread_ratio: f64,
    /// Whether it had a box to crop (always, with the ground-truth boxes; a
    /// detector may miss it, and then nothing else here is measured).
    pub detected: bool,
}

/// How the maps of one crop compare with its targets.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MapErrors {
    mask_iou: f64,
    xyz_error_m: f64,
    xyz_error_half_turn_m: f64,
    xyz_spread_ratio: f64,
    srm_accuracy: f64,
    srm_spread_ratio: f64,
}

/// Mask IoU, mean XYZ error (metres), XYZ spread ratio and the SRM
/// figures of `out` against `sample`, all but the IoU on the sample's
/// object cells.
fn map_errors(out: &PoseOutputs, sample: &RoiSample, model: &ObjectModel) -> MapErrors {
    let half_extent = model.half_extent;
    let (mut inter, mut union, mut err, mut err_turned) = (0usize, 0usize, 0f64, 0f64);
    let (mut predicted, mut truth) = (Vec::new(), Vec::new());
    let (mut regions_right, mut region_points) = (0usize, Vec::new());
    let classes = model.keypoints.len() + 1;
    for (k, &t) in sample.mask.iter().enumerate() {
        let (p, t) = (out.mask.get(k).is_some_and(|&m| m > 0.0), t > 0.5);
        inter += usize::from(p && t);
        union += usize::from(p || t);
        if t {
            let metres = |v: [f32; 3]| [0, 1, 2].map(|a| f64::from(v[a] * half_extent[a]));
            let q = metres([0, 1, 2].map(|a| out.xyz.get(3 * k + a).copied().unwrap_or(0.0)));
            let g = metres(sample.xyz[k]);
            err += (0..3).map(|a| (q[a] - g[a]).powi(2)).sum::<f64>().sqrt();
            let turned = [-g[0], -g[1], g[2]];
            err_turned += (0..3).map(|a| (q[a] - turned[a]).powi(2)).sum::<f64>().sqrt();
            predicted.push(q);
            truth.push(g);
            let logits = out.srm.get(classes * k..classes * (k + 1)).unwrap_or_default();
            let region = logits.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map_or(0, |(c, _)| c);
            regions_right += usize::from(sample.srm.get(k).is_some_and(|&r| r as usize == region));
            let point = region.checked_sub(1).and_then(|r| model.keypoints.get(r)).copied().unwrap_or_default();
            region_points.push(point.map(f64::from));
        }
    }
    let on = truth.len();
    let truth_spread = spread(&truth);
    let ratio = |points: &[[f64; 3]]| if truth_spread > 0.0 { spread(points) / truth_spread } else { 1.0 };
    MapErrors {
        mask_iou: if union > 0 { inter as f64 / union as f64 } else { 1.0 },
        xyz_error_m: if on > 0 { err / on as f64 } else { 0.0 },
        xyz_error_half_turn_m: if on > 0 { err.min(err_turned) / on as f64 } else { 0.0 },
        xyz_spread_ratio: ratio(&predicted),
        srm_accuracy: if on > 0 { regions_right as f64 / on as f64 } else { 0.0 },
        srm_spread_ratio: ratio(&region_points),
    }
}

/// Root-mean-square distance of `points` from their centroid (0 for none).
fn spread(points: &[[f64; 3]]) -> f64 {
    let n = points.len().max(1) as f64;
    let c = [0, 1, 2].map(|a| points.iter().map(|p| p[a]).sum::<f64>() / n);
    (points.iter().map(|p| (0..3).map(|a| (p[a] - c[a]).powi(2)).sum::<f64>()).sum::<f64>() / n).sqrt()
}

/// The correspondences of one crop ([`implicit::correspondences`], the
/// code the boards run).
fn correspondences(out: &PoseOutputs, roi: &Roi, cells: usize, half_extent: [f32; 3]) -> Result<Vec<Correspondence>> {
    let mut points = vec![Correspondence { object: [0.0; 3], pixel: [0.0; 2] }; out.mask.len()];
    let maps = implicit::Maps { mask: &out.mask, xyz: &out.xyz, cells };
    let n = implicit::correspondences(maps, |v| v, |v| v, roi, half_extent, &mut points).map_err(|e| e.to_string())?;
    points.truncate(n);
    Ok(points)
}

fn core_camera(set: &GtSet) -> Camera {
    let c = set.camera;
    Camera { fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy, width: c.width as u32, height: c.height as u32 }
}

/// Runs `predictor` on every instance at least `min_visible` visible, with
/// `images` the pairs' RGB inputs (fused, or visible), on crops of the
/// ground-truth visible boxes or, given `boxes` (one per instance of the
/// set, `None` for a miss), of those; the network's pose averaged over the
/// first `crops` of [`implicit::averaging_crop`] (1: the box's crop alone).
pub fn evaluate(
    set: &GtSet,
    images: &[Vec<u8>],
    predictor: &Predictor<'_>,
    min_visible: f32,
    boxes: Option<&[Option<[f32; 4]>]>,
    crops: usize,
) -> Result<Vec<InstanceResult>> {
    let arch = predictor.arch();
    let input = arch.shape(arch.input());
    let cells = arch.shape(arch.outputs()[MASK_OUTPUT]).h;
    let objects = input.c - 3;
    match predictor {
        Predictor::Float(net) => {
            let predictor = || {
                |_, sample: &RoiSample, object| {
                    float_outputs(net, &roi_input(&sample.image, object, objects), 1)?
                        .pop()
                        .ok_or_else(|| "no output".into())
                }
            };
            evaluate_with(set, images, (input.h, cells), min_visible, boxes, crops, predictor)
        }
        Predictor::Int8 { arch, blob } => {
            // Validated once (it runs the model on a zero input), then run per
            // crop, in an arena of each worker's own.
            let arena_len = orbpose_core::model::Plan::new(arch).arena_len();
            let model = ValidatedModel::new(arch, blob.bytes(), &mut vec![0i8; arena_len])
                .map_err(|e| format!("blob refused: {e}"))?;
            let predictor = || {
                let (model, mut arena) = (&model, vec![0i8; arena_len]);
                move |_, sample: &RoiSample, object| {
                    int8_outputs(model, &mut arena, &roi_input(&sample.image, object, objects))
                }
            };
            evaluate_with(set, images, (input.h, cells), min_visible, boxes, crops, predictor)
        }
    }
}

/// [`evaluate`] with any `predict(instance, crop, object class)` that gives
/// the outputs of a network of `size`-pixel crops and `cells`-cell maps.
/// The instances run in parallel (rayon), each worker with a `predict` of
/// its own from `predictor` (the int8 one owns an arena); the results are
/// in instance order and do not depend on the thread count (each
/// instance's RANSAC is seeded alone).
///
/// # Errors
/// Also for `crops` outside `1..=`[`implicit::MAX_CROPS`].
pub fn evaluate_with<P: FnMut(usize, &RoiSample, usize) -> Result<PoseOutputs>>(
    set: &GtSet,
    images: &[Vec<u8>],
    (size, cells): (usize, usize),
    min_visible: f32,
    boxes: Option<&[Option<[f32; 4]>]>,
    crops: usize,
    predictor: impl Fn() -> P + Sync + Send,
) -> Result<Vec<InstanceResult>> {
    if boxes.is_some_and(|b| b.len() != set.instances.len()) {
        return Err("one box (or miss) per instance is needed".into());
    }
    if !(1..=implicit::MAX_CROPS).contains(&crops) {
        return Err(format!("crops must be 1 to {}, not {crops}", implicit::MAX_CROPS));
    }
    trainable(set, min_visible)
        .into_par_iter()
        .map_init(predictor, |predict, i| evaluate_one(set, images, (size, cells), boxes, crops, i, predict))
        .collect()
}

/// [`evaluate_with`] on instance `i`.
fn evaluate_one(
    set: &GtSet,
    images: &[Vec<u8>],
    (size, cells): (usize, usize),
    boxes: Option<&[Option<[f32; 4]>]>,
    crops: usize,
    i: usize,
    predict: &mut impl FnMut(usize, &RoiSample, usize) -> Result<PoseOutputs>,
) -> Result<InstanceResult> {
    let camera = core_camera(set);
    let inst = &set.instances[i];
    let model = &set.objects[inst.object];
    let mut truth = RigidPose { rotation: inst.rotation, translation: inst.translation };
    if model.symmetric {
        truth.rotation = canonical_rotation(&inst.rotation, inst.translation);
    }
    let chosen = match boxes {
        None => Some(inst.visible_box.ok_or("instance without a box")?),
        Some(b) => b[i],
    };
    let Some([x0, y0, x1, y1]) = chosen else {
        return Ok(InstanceResult {
            instance: i,
            truth,
            network: None,
            epnp: None,
            fused: None,
            correspondences: 0,
            mask_iou: 0.0,
            xyz_error_m: 0.0,
            xyz_error_half_turn_m: 0.0,
            xyz_spread_ratio: 0.0,
            srm_accuracy: 0.0,
            srm_spread_ratio: 0.0,
            detected: false,
        });
    };
    let roi = Roi::around_box(x0, y0, x1, y1, ZOOM_SCALE).map_err(|e| e.to_string())?;
    let sample = roi_sample(set, i, roi, &images[inst.pair], size)?;
    let out = predict(i, &sample, inst.object)?;
    let points = correspondences(&out, &roi, cells, model.half_extent)?;
    // The network's pose and EPnP's, each the mean over the averaging
    // crops (the first is `roi`, whose maps the map figures score).
    let (mut mean, mut epnp_mean) = (PoseMean::new(), PoseMean::new());
    let mut read = |out: &PoseOutputs, roi: &Roi, points: &[Correspondence]| {
        if let Ok(pose) = decode_pose(&out.rt, roi, &camera, model.diameter_m) {
            mean.add(&pose);
        }
        let config = implicit::crop_ransac_config(roi, cells);
        if let Ok(solution) = pnp::ransac(points, &camera, &config, &mut vec![false; points.len()]) {
            epnp_mean.add(&solution.pose);
        }
    };
    read(&out, &roi, &points);
    for shifted in implicit::other_averaging_crops(&roi, crops) {
        let out = predict(i, &roi_sample(set, i, shifted, &images[inst.pair], size)?, inst.object)?;
        read(&out, &shifted, &correspondences(&out, &shifted, cells, model.half_extent)?);
    }
    let (network, epnp) = (mean.mean(), epnp_mean.mean());
    let fused = network.map(|n| implicit::fuse_pose(&n, epnp.as_ref(), model.symmetric));
    // The XYZ targets as trained: canonical for the symmetric object.
    let maps = map_errors(&out, &prepare(set, inst, sample).sample, model);
    Ok(InstanceResult {
        instance: i,
        truth,
        network,
        epnp,
        fused,
        correspondences: points.len(),
        mask_iou: maps.mask_iou,
        xyz_error_m: maps.xyz_error_m,
        xyz_error_half_turn_m: maps.xyz_error_half_turn_m,
        xyz_spread_ratio: maps.xyz_spread_ratio,
        srm_accuracy: maps.srm_accuracy,
        srm_spread_ratio: maps.srm_spread_ratio,
        detected: true,
    })
}

/// ADD(-S) per object and overall for one estimate (`pick`), as JSON;
/// a failed estimate counts as wrong. Per object also the recall with each
/// half of the estimate alone (its rotation with the true translation, the
/// true rotation with its translation: which half fails the threshold), its
/// mean and median translation and depth errors, the mean signed depth
/// error over the true depth (a bias), and (for an object without
/// a symmetry axis) the recall up to a half turn about body `z`, the
/// rotation errors' median, 90th percentile and the fractions over 5°,
/// 15°, 45° and 135° (flips), and their median up to that half turn.
fn scores(set: &GtSet, results: &[InstanceResult], pick: impl Fn(&InstanceResult) -> Option<RigidPose>) -> Value {
    let mut per_object = Vec::new();
    let (mut correct, mut total) = (0.0, 0usize);
    for (k, model) in set.objects.iter().enumerate() {
        let mine = of_object(set, results, k);
        if mine.is_empty() {
            continue;
        }
        let poses: Vec<(RigidPose, RigidPose)> = mine.iter().filter_map(|r| pick(r).map(|e| (e, r.truth))).collect();
        let failed = mine.len() - poses.len();
        let s: Option<AddScore> = add::score(&model.points, model.symmetric, &poses);
        let recall_of = |s: Option<AddScore>| s.map_or(0.0, |s| s.recall * s.poses as f64 / mine.len() as f64);
        let recall = recall_of(s);
        // Which half fails: the estimate's rotation with the true translation,
        // and the true rotation with the estimate's translation.
        let swapped = |rotation_from_estimate: bool| {
            let mixed: Vec<(RigidPose, RigidPose)> = poses
                .iter()
                .map(|&(e, t)| {
                    let pose = if rotation_from_estimate {
                        RigidPose { rotation: e.rotation, translation: t.translation }
                    } else {
                        RigidPose { rotation: t.rotation, translation: e.translation }
                    };
                    (pose, t)
                })
                .collect();
            recall_of(add::score(&model.points, model.symmetric, &mixed))
        };
        // Right up to a half turn about the body `z` axis: the better of
        // the estimate and the estimate turned by π (what a map trained
        // modulo that turn, `train --half-turn`, reaches once the turn is
        // told apart). ADD-S already ignores it about a symmetry axis.
        let half_turn_recall = (!model.symmetric).then(|| {
            let nearer: Vec<(RigidPose, RigidPose)> = poses
                .iter()
                .map(|&(e, t)| {
                    let turned = half_turned(&e);
                    match (add::add(&model.points, &e, &t), add::add(&model.points, &turned, &t)) {
                        (Some(a), Some(b)) if b < a => (turned, t),
                        _ => (e, t),
                    }
                })
                .collect();
            recall_of(add::score(&model.points, false, &nearer))
        });
        // The rotation errors' distribution: whether the misses are a
        // spread or gross flips (meaningless about a symmetry axis).
        let rotation_deg = (!model.symmetric && !poses.is_empty()).then(|| {
            let mut deg: Vec<f64> = poses.iter().map(|(e, t)| rotation_error_deg(e, t)).collect();
            deg.sort_by(f64::total_cmp);
            let over = |limit: f64| deg.iter().filter(|&&d| d > limit).count() as f64 / deg.len() as f64;
            // Each the nearer of the estimate and the estimate turned by π.
            let mut mod_half: Vec<f64> = poses
                .iter()
                .map(|(e, t)| rotation_error_deg(e, t).min(rotation_error_deg(&half_turned(e), t)))
                .collect();
            mod_half.sort_by(f64::total_cmp);
            json!({
                "median": quantile(&deg, 0.5), "p90": quantile(&deg, 0.9),
                "over_5": over(5.0), "over_15": over(15.0), "over_45": over(45.0), "over_135": over(135.0),
                "median_up_to_half_turn": quantile(&mod_half, 0.5),
            })
        });
        // A translation error per pose (mm), sorted; its mean and median.
        let errors_mm = |f: fn([f64; 3], [f64; 3]) -> f64| {
            let mut v: Vec<f64> = poses
                .iter()
                .map(|(e, t)| 1000.0 * f(e.translation.map(f64::from), t.translation.map(f64::from)))
                .collect();
            v.sort_by(f64::total_cmp);
            v
        };
        let (translation, depth) = (errors_mm(add::distance), errors_mm(|e, t| (e[2] - t[2]).abs()));
        // The signed depth error over the true depth, per cent: a bias (a
        // shrunk map puts PnP's object too near) against a spread.
        let relative_depth: Vec<f64> = poses
            .iter()
            .map(|(e, t)| 100.0 * f64::from(e.translation[2] - t.translation[2]) / f64::from(t.translation[2]))
            .collect();
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        let median = |v: &[f64]| (!v.is_empty()).then(|| quantile(v, 0.5));
        correct += recall * mine.len() as f64;
        total += mine.len();
        per_object.push(json!({
            "object": model.name,
            "symmetric": model.symmetric,
            "metric": if model.symmetric { "ADD-S" } else { "ADD" },
            "instances": mine.len(),
            "failed": failed,
            "recall": recall,
            "mean_error_mm": s.map(|s| 1000.0 * s.mean_error),
            "rotation_only_recall": swapped(true),
            "translation_only_recall": swapped(false),
            "half_turn_recall": half_turn_recall,
            "mean_translation_error_mm": mean(&translation),
            "mean_depth_error_mm": mean(&depth),
            "median_translation_error_mm": median(&translation),
            "median_depth_error_mm": median(&depth),
            "mean_relative_depth_error_percent": mean(&relative_depth),
            "rotation_error_deg": rotation_deg,
            "diameter_mm": 1000.0 * f64::from(model.diameter_m),
        }));
    }
    json!({ "recall": if total > 0 { correct / total as f64 } else { 0.0 }, "instances": total, "per_object": per_object })
}

/// `pose` turned half a turn about its body `z` axis (`R·Rz(π)`: the
/// rotation's first two columns negated).
fn half_turned(pose: &RigidPose) -> RigidPose {
    let mut turned = *pose;
    for row in &mut turned.rotation {
        row[0] = -row[0];
        row[1] = -row[1];
    }
    turned
}

/// The angle between an estimate's rotation and the truth's, degrees.
fn rotation_error_deg(estimate: &RigidPose, truth: &RigidPose) -> f64 {
    f64::from(orbpose_core::rotation::angle_between(&estimate.rotation, &truth.rotation)).to_degrees()
}

/// The `q` quantile of sorted values, by linear interpolation between the
/// nearest ranks; 0 for none.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let Some(last) = sorted.len().checked_sub(1) else { return 0.0 };
    let at = q.clamp(0.0, 1.0) * last as f64;
    let (lo, frac) = (at.floor() as usize, at - at.floor());
    let (a, b) = (sorted[lo], sorted[(lo + 1).min(last)]);
    a + (b - a) * frac
}

/// The report of [`evaluate`]'s results: the network's pose, EPnP's and the two fused,
/// all instances and the occluded ones (under 80 % visible).
#[must_use]
pub fn report(set: &GtSet, results: &[InstanceResult], precision: &str) -> Value {
    let detected: Vec<&InstanceResult> = results.iter().filter(|r| r.detected).collect();
    let mean = |f: fn(&InstanceResult) -> f64| mean_of(&detected, f);
    let occluded: Vec<InstanceResult> =
        results.iter().filter(|r| set.instances[r.instance].visible_fraction < 0.8).cloned().collect();
    let mut r = json!({
        "instances": results.len(),
        "precision": precision,
        "rois": "ground-truth visible boxes, zoom 1.5",
        "threshold": "0.1 diameter",
        "occluded": { "instances": occluded.len() },
        "detected": detected.len(),
        "mean_correspondences": mean(|r| r.correspondences as f64),
        "mean_mask_iou": mean(|r| r.mask_iou),
        "mean_xyz_error_mm": mean(|r| 1000.0 * r.xyz_error_m),
        "maps_per_object": maps_per_object(set, &detected),
    });
    for (key, pick) in ESTIMATES {
        r[key] = scores(set, results, pick);
        r["occluded"][key] = scores(set, &occluded, pick);
    }
    r
}

/// Which estimate of an [`InstanceResult`] to score.
type Pick = fn(&InstanceResult) -> Option<RigidPose>;

/// The estimates [`report`] and [`instances_csv`] score, by their keys.
const ESTIMATES: [(&str, Pick); 3] = [("network", |r| r.network), ("epnp", |r| r.epnp), ("fused", |r| r.fused)];

/// One CSV row per instance of `results` (a header first): what it was
/// (pair, object, visible fraction, visible box size in pixels, true
/// translation), its maps (correspondences, mask IoU, XYZ error and
/// spread, SRM accuracy and spread), and for each estimate (network, EPnP, fused) its ADD(-S)
/// error, whether that is under 0.1 diameter (as [`report`] counts it),
/// its rotation error (empty for a symmetric object: ADD-S ignores it)
/// and its translation error per axis, signed (estimate minus truth);
/// the estimate's columns are empty where it failed or the instance was
/// not cropped. Millimetres and degrees. For finding which instances
/// fail, and why.
#[must_use]
pub fn instances_csv(set: &GtSet, results: &[InstanceResult]) -> String {
    use std::fmt::Write as _;
    let mut out = String::from(
        "instance,pair,object,visible_fraction,box_w_px,box_h_px,x_mm,y_mm,z_mm,detected,correspondences,\
         mask_iou,xyz_error_mm,xyz_spread_ratio,srm_accuracy,srm_spread_ratio",
    );
    for (name, _) in &ESTIMATES {
        for column in ["error_mm", "correct", "rotation_deg", "dx_mm", "dy_mm", "dz_mm"] {
            let _ = write!(out, ",{name}_{column}");
        }
    }
    out.push('\n');
    let diameters: Vec<f64> = set.objects.iter().map(|o| add::diameter(&o.points)).collect();
    for r in results {
        let inst = &set.instances[r.instance];
        let model = &set.objects[inst.object];
        let [w, h] = inst.visible_box.map_or([0.0; 2], |[x0, y0, x1, y1]| [x1 - x0, y1 - y0]);
        let t = inst.translation.map(|v| 1000.0 * v);
        let _ = write!(
            out,
            "{},{},{},{:.4},{w},{h},{:.1},{:.1},{:.1},{},{},{:.4},{:.1},{:.4},{:.4},{:.4}",
            r.instance,
            inst.pair,
            model.name,
            inst.visible_fraction,
            t[0],
            t[1],
            t[2],
            u8::from(r.detected),
            r.correspondences,
            r.mask_iou,
            1000.0 * r.xyz_error_m,
            r.xyz_spread_ratio,
            r.srm_accuracy,
            r.srm_spread_ratio
        );
        for (_, pick) in &ESTIMATES {
            let error = pick(r).and_then(|e| Some((e, add::error(&model.points, model.symmetric, &e, &r.truth)?)));
            let Some((e, error)) = error else {
                out.push_str(",,,,,,");
                continue;
            };
            let correct = error < add::ADD_THRESHOLD * diameters[inst.object];
            let rotation =
                if model.symmetric { String::new() } else { format!("{:.2}", rotation_error_deg(&e, &r.truth)) };
            let d = [0, 1, 2].map(|k| 1000.0 * (e.translation[k] - r.truth.translation[k]));
            let _ = write!(
                out,
                ",{:.1},{},{rotation},{:.1},{:.1},{:.1}",
                1000.0 * error,
                u8::from(correct),
                d[0],
                d[1],
                d[2]
            );
        }
        out.push('\n');
    }
    out
}

/// The results of object `k`'s instances.
fn of_object<'a>(
    set: &GtSet,
    results: impl IntoIterator<Item = &'a InstanceResult>,
    k: usize,
) -> Vec<&'a InstanceResult> {
    results.into_iter().filter(|r| set.instances[r.instance].object == k).collect()
}

/// The mean of `f` over `results` (0 for none).
fn mean_of(results: &[&InstanceResult], f: fn(&InstanceResult) -> f64) -> f64 {
    results.iter().map(|r| f(r)).sum::<f64>() / results.len().max(1) as f64
}

/// Per object, the mean mask IoU, XYZ error (as is and up to a half
/// turn), XYZ spread ratio and SRM figures of the instances cropped.
fn maps_per_object(set: &GtSet, detected: &[&InstanceResult]) -> Value {
    let objects = set.objects.iter().enumerate().filter_map(|(k, model)| {
        let mine = of_object(set, detected.iter().copied(), k);
        let n = mine.len();
        let mean = |f: fn(&InstanceResult) -> f64| mean_of(&mine, f);
        (n > 0).then(|| {
            json!({
                "object": model.name,
                "instances": n,
                "mean_mask_iou": mean(|r| r.mask_iou),
                "mean_xyz_error_mm": mean(|r| 1000.0 * r.xyz_error_m),
                "mean_xyz_error_half_turn_mm": mean(|r| 1000.0 * r.xyz_error_half_turn_m),
                "mean_xyz_spread_ratio": mean(|r| r.xyz_spread_ratio),
                "mean_srm_accuracy": mean(|r| r.srm_accuracy),
                "mean_srm_spread_ratio": mean(|r| r.srm_spread_ratio),
            })
        })
    });
    Value::Array(objects.collect())
}

#[cfg(test)]
mod tests {
    use orbpose_core::model::implicit::{ROI, site};
    use orbpose_core::pose::allocentric;

    use super::*;
    use crate::render::{
        Condition, DatasetSpec, OutputOptions, RenderSettings, Renderer, Split, catalogue, write_dataset,
    };

    /// Three multi-object scenes rendered at 640×512 and stored at 160×128
    /// (the network grid), loaded, with their visible images as inputs.
    /// (Rendered once per test process: the tests share it.)
    fn rendered_set() -> &'static (GtSet, Vec<Vec<u8>>) {
        static SET: std::sync::OnceLock<(GtSet, Vec<Vec<u8>>)> = std::sync::OnceLock::new();
        SET.get_or_init(render_set)
    }

    fn render_set() -> (GtSet, Vec<Vec<u8>>) {
        let dir = std::env::temp_dir().join(format!("orbpose-implicit-eval-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let settings = RenderSettings { supersample: 1, ..Default::default() };
        let renderer = Renderer::with_objects(catalogue(16).unwrap(), settings).unwrap();
        let spec = DatasetSpec { seed: 5, split: Split::Test, condition: Condition::Normal, count: 3 };
        write_dataset(&renderer, &spec, &dir, &OutputOptions { downscale: 4, ..OutputOptions::default() }).unwrap();
        let set = GtSet::load(&dir, None).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let images = set.images.samples.iter().map(|s| s.visible.clone()).collect();
        (set, images)
    }

    /// What a perfect network would output: the targets as trained
    /// (canonical for the symmetric object), and the allocentric rotation
    /// and SITE of that truth.
    fn oracle(set: &GtSet, i: usize, sample: &RoiSample) -> PoseOutputs {
        let inst = &set.instances[i];
        let camera = core_camera(set);
        let trained = prepare(set, inst, sample.clone());
        let allo = allocentric(&trained.rotation, inst.translation);
        let s = site(inst.translation, &sample.roi, &camera, set.objects[inst.object].diameter_m).expect("in front");
        let mut rt = [0f32; 12];
        for (slot, v) in rt.iter_mut().zip(allo.iter().flatten().chain(&s)) {
            *slot = *v;
        }
        let classes = set.objects[inst.object].keypoints.len() + 1;
        let srm = trained
            .sample
            .srm
            .iter()
            .flat_map(|&r| (0..classes).map(move |c| if c == r as usize { 10.0 } else { -10.0 }));
        PoseOutputs {
            mask: sample.mask.iter().map(|&m| if m > 0.5 { 10.0 } else { -10.0 }).collect(),
            srm: srm.collect(),
            xyz: trained.sample.xyz.iter().flat_map(|v| v.iter().copied()).collect(),
            rt,
        }
    }

    /// [`evaluate_with`] on the rendered set's oracle outputs, each changed
    /// by `tweak` first, over `crops` crops of `boxes` (or the true ones).
    fn on_oracle(
        boxes: Option<&[Option<[f32; 4]>]>,
        crops: usize,
        tweak: impl Fn(&mut PoseOutputs) + Sync + Send,
    ) -> Result<Vec<InstanceResult>> {
        let (set, images) = rendered_set();
        let tweak = &tweak;
        evaluate_with(set, images, (ROI, ROI / 2), 0.3, boxes, crops, || {
            move |i, s: &RoiSample, _| {
                let mut o = oracle(set, i, s);
                tweak(&mut o);
                Ok(o)
            }
        })
    }

    /// The instances run in parallel; one thread gives the same results,
    /// in the same order (noisy maps, so RANSAC's sampling counts, and
    /// nine crops).
    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let noisy = |o: &mut PoseOutputs| {
            for (k, v) in o.xyz.iter_mut().enumerate() {
                *v += 0.05 * ((k * 7919 % 13) as f32 - 6.0);
            }
        };
        let run = || on_oracle(None, implicit::MAX_CROPS, noisy).unwrap();
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(run);
        let many = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap().install(run);
        assert!(one.len() >= 2 && one.iter().any(|r| r.epnp.is_some()), "{one:?}");
        assert_eq!(one, many);
    }

    /// A map at half the object's size: the spread ratio says so, per
    /// object, and the XYZ error is no longer zero.
    #[test]
    fn a_shrunk_map_has_half_the_spread() {
        let (set, _) = rendered_set();
        let results = on_oracle(None, 1, |o| o.xyz.iter_mut().for_each(|v| *v *= 0.5)).unwrap();
        let r = report(set, &results, "shrunk");
        let objects = r["maps_per_object"].as_array().unwrap();
        assert!(objects.len() >= 2, "{r:#}");
        for o in objects {
            let ratio = o["mean_xyz_spread_ratio"].as_f64().unwrap();
            assert!((ratio - 0.5).abs() < 1e-6, "{o}");
            assert!(o["mean_xyz_error_mm"].as_f64().unwrap() > 10.0, "{o}");
        }
    }

    /// An SRM head that answers one region everywhere: few regions right
    /// and, as points, no spread at all; the XYZ figures do not move.
    #[test]
    fn a_collapsed_srm_has_no_spread() {
        let (set, _) = rendered_set();
        let results = on_oracle(None, 1, |o| {
            let classes = o.srm.len() / o.mask.len();
            for (k, v) in o.srm.iter_mut().enumerate() {
                *v = if k % classes == 1 { 10.0 } else { -10.0 };
            }
        })
        .unwrap();
        let r = report(set, &results, "collapsed");
        for o in r["maps_per_object"].as_array().unwrap() {
            assert!(o["mean_srm_accuracy"].as_f64().unwrap() < 0.5, "{o}");
            assert!(o["mean_srm_spread_ratio"].as_f64().unwrap() < 1e-9, "{o}");
            assert!((o["mean_xyz_spread_ratio"].as_f64().unwrap() - 1.0).abs() < 1e-6, "{o}");
        }
    }

    #[test]
    fn quantiles_interpolate_between_ranks() {
        assert_eq!(quantile(&[], 0.5), 0.0);
        assert_eq!(quantile(&[7.0], 0.9), 7.0);
        assert!((quantile(&[1.0, 2.0, 3.0, 4.0], 0.5) - 2.5).abs() < 1e-12);
        assert!((quantile(&[1.0, 2.0, 3.0, 4.0], 0.9) - 3.7).abs() < 1e-12);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 1.0), 4.0);
    }

    /// The decode, the correspondences, EPnP and the scoring agree with the
    /// renderer: perfect outputs score ADD(-S) 100 % both ways.
    #[test]
    fn perfect_outputs_score_every_instance_correct() {
        let (set, _) = rendered_set();
        // Every averaging crop's pose is exact too, so their mean is.
        let crops = implicit::MAX_CROPS;
        let results = on_oracle(None, crops, |_| {}).unwrap();
        assert!(results.len() >= 4, "{} instances", results.len());
        instances_agree_with_the_report(set, &results);
        for bad in [0, crops + 1] {
            assert!(on_oracle(None, bad, |_| {}).is_err(), "{bad} crops");
        }
        let r = report(set, &results, "oracle");
        assert_eq!(r["network"]["recall"].as_f64(), Some(1.0), "{r:#}");
        assert_eq!(r["mean_mask_iou"].as_f64(), Some(1.0));
        assert!(r["mean_xyz_error_mm"].as_f64().unwrap() < 1e-3, "{r:#}");
        for o in r["maps_per_object"].as_array().unwrap() {
            let ratio = o["mean_xyz_spread_ratio"].as_f64().unwrap();
            assert!((ratio - 1.0).abs() < 1e-6, "{o}");
            // Every region right; as points, the regions' keypoints spread
            // about as the surface does (16 of them, not every point).
            assert_eq!(o["mean_srm_accuracy"].as_f64(), Some(1.0), "{o}");
            let srm = o["mean_srm_spread_ratio"].as_f64().unwrap();
            assert!((0.6..1.2).contains(&srm), "{o}");
        }
        // The targets are the pixels containing the cell centres, up to half
        // a pixel off the cell centre EPnP pairs them with: on the thin panel
        // (20 mm) seen small, that is enough to miss one of three by its
        // depth. Broken geometry scores near 0.
        let epnp = r["epnp"]["recall"].as_f64().unwrap();
        assert!(epnp >= 8.0 / 9.0 - 1e-9, "EPnP recall {epnp}: {r:#}");
        // Fused: EPnP's rotation where its depth agrees, the (exact) network
        // pose where it does not.
        assert_eq!(r["fused"]["recall"].as_f64(), Some(1.0), "{r:#}");
        // And a wrong rotation is caught.
        let flipped = on_oracle(None, 1, |o| o.rt.iter_mut().take(6).for_each(|v| *v = -*v)).unwrap();
        instances_agree_with_the_report(set, &flipped);
        let r = report(set, &flipped, "flipped");
        assert!(r["network"]["recall"].as_f64().unwrap() < 0.5, "{r:#}");
        // Fusing replaces the flipped rotation by EPnP's (the maps are
        // exact) wherever the depths agree, on the objects without a
        // symmetry axis (EPnP may miss one by its depth, as above); the
        // symmetric one keeps the network's flipped pose.
        let per_object = |key: &str| r[key]["per_object"].as_array().unwrap().clone();
        let (mut right, mut asymmetric) = (0.0, 0.0);
        for (fused, network) in per_object("fused").iter().zip(&per_object("network")) {
            if fused["symmetric"] == true {
                assert_eq!(fused["recall"], network["recall"], "{r:#}");
            } else {
                let n = fused["instances"].as_f64().unwrap();
                (right, asymmetric) = (right + fused["recall"].as_f64().unwrap() * n, asymmetric + n);
            }
        }
        assert!(asymmetric >= 4.0 && right >= asymmetric - 1.0 - 1e-9, "{right} of {asymmetric}: {r:#}");
        // The split into halves names the wrong one: with the true rotation
        // every flipped estimate is right, with its own rotation few are.
        let halves = |r: &Value, key: &str| {
            let objects = r["network"]["per_object"].as_array().unwrap().clone();
            let n: f64 = objects.iter().map(|o| o["instances"].as_f64().unwrap()).sum();
            objects.iter().map(|o| o[key].as_f64().unwrap() * o["instances"].as_f64().unwrap()).sum::<f64>() / n
        };
        assert_eq!(halves(&r, "translation_only_recall"), 1.0, "{r:#}");
        assert!(halves(&r, "rotation_only_recall") < 0.5, "{r:#}");
        // And a depth 30 % too far the other way round.
        let far = on_oracle(None, 1, |o| o.rt[11] *= 1.3).unwrap();
        instances_agree_with_the_report(set, &far);
        let csv = instances_csv(set, &far);
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let at = |name: &str| header.iter().position(|h| *h == name).unwrap();
        for row in csv.lines().skip(1).map(|l| l.split(',').collect::<Vec<_>>()) {
            let value = |name: &str| row[at(name)].parse::<f64>().unwrap();
            assert!((value("network_dz_mm") - 0.3 * value("z_mm")).abs() < 1.0, "{row:?}");
        }
        let r = report(set, &far, "far");
        assert_eq!(halves(&r, "rotation_only_recall"), 1.0, "{r:#}");
        assert!(halves(&r, "translation_only_recall") < 0.5, "{r:#}");
        assert!(halves(&r, "mean_depth_error_mm") > 100.0, "{r:#}");
        assert!(halves(&r, "median_depth_error_mm") > 100.0, "{r:#}");
        // Every depth 30 % too far: a bias of +30 %, and none when exact.
        assert!((halves(&r, "mean_relative_depth_error_percent") - 30.0).abs() < 0.01, "{r:#}");
        let perfect = report(set, &results, "oracle");
        assert!(halves(&perfect, "mean_translation_error_mm") < 1.0, "{perfect:#}");
        assert!(halves(&perfect, "median_translation_error_mm") < 1.0, "{perfect:#}");
        assert!(halves(&perfect, "mean_relative_depth_error_percent").abs() < 0.01, "{perfect:#}");
        // The rotation errors' distribution: none for the perfect outputs,
        // every one a flip for the flipped (negated first two rows: a half
        // turn), only where there is no symmetry axis.
        let rotation = |r: &Value, key: &str| -> Vec<Option<f64>> {
            r["network"]["per_object"]
                .as_array()
                .unwrap()
                .iter()
                .map(|o| o["rotation_error_deg"][key].as_f64())
                .collect()
        };
        let symmetric: Vec<bool> =
            perfect["network"]["per_object"].as_array().unwrap().iter().map(|o| o["symmetric"] == true).collect();
        assert!(symmetric.iter().any(|&s| !s), "{perfect:#}");
        for (k, &sym) in symmetric.iter().enumerate() {
            if sym {
                assert_eq!(rotation(&perfect, "median")[k], None);
                continue;
            }
            assert!(rotation(&perfect, "median")[k].unwrap() < 0.1, "{perfect:#}");
            assert_eq!(rotation(&perfect, "over_5")[k], Some(0.0), "{perfect:#}");
            let flipped = report(set, &flipped, "flipped");
            assert_eq!(rotation(&flipped, "over_135")[k], Some(1.0), "{flipped:#}");
            assert!(rotation(&flipped, "median")[k].unwrap() > 179.0, "{flipped:#}");
        }
    }

    /// The network's rotation and XYZ map turned half a turn about the body
    /// `z` axis (the allocentric matrix's first two columns negated, and
    /// each cell's `x` and `y`): wrong by ADD on every object without a
    /// symmetry axis, right up to the half turn, and so is the map; the
    /// perfect pose is right both ways.
    #[test]
    fn a_half_turn_about_body_z_is_right_up_to_the_half_turn() {
        let (set, _) = rendered_set();
        let per_object = |r: &Value| r["network"]["per_object"].as_array().unwrap().clone();
        let turned = on_oracle(None, 1, |o| {
            for row in 0..3 {
                o.rt[3 * row] = -o.rt[3 * row];
                o.rt[3 * row + 1] = -o.rt[3 * row + 1];
            }
            for (k, v) in o.xyz.iter_mut().enumerate() {
                if k % 3 < 2 {
                    *v = -*v;
                }
            }
        })
        .unwrap();
        let turned = report(set, &turned, "turned");
        let perfect = report(set, &on_oracle(None, 1, |_| {}).unwrap(), "oracle");
        let mut asymmetric = 0;
        for (t, p) in per_object(&turned).iter().zip(&per_object(&perfect)) {
            if t["symmetric"] == true {
                assert!(t["half_turn_recall"].is_null(), "{t}");
                continue;
            }
            asymmetric += 1;
            assert_eq!(t["recall"].as_f64(), Some(0.0), "{t}");
            assert_eq!(t["half_turn_recall"].as_f64(), Some(1.0), "{t}");
            assert_eq!(p["half_turn_recall"].as_f64(), Some(1.0), "{p}");
            let rotation = &t["rotation_error_deg"];
            assert!((rotation["median"].as_f64().unwrap() - 180.0).abs() < 0.1, "{t}");
            assert!(rotation["median_up_to_half_turn"].as_f64().unwrap() < 0.1, "{t}");
        }
        assert!(asymmetric >= 1, "{turned:#}");
        for o in turned["maps_per_object"].as_array().unwrap() {
            assert!(o["mean_xyz_error_mm"].as_f64().unwrap() > 10.0, "{o}");
            assert!(o["mean_xyz_error_half_turn_mm"].as_f64().unwrap() < 1e-3, "{o}");
        }
    }

    /// [`instances_csv`] on `results`: a row per result under its header,
    /// whose correct flags and errors add up to the report's recalls and
    /// mean errors, and whose rotation columns are empty exactly for the
    /// symmetric object.
    fn instances_agree_with_the_report(set: &GtSet, results: &[InstanceResult]) {
        let csv = instances_csv(set, results);
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), results.len());
        let column = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no {name}"));
        let r = report(set, results, "csv");
        for (key, _) in ESTIMATES {
            let (correct, error, rotation) = (
                column(&format!("{key}_correct")),
                column(&format!("{key}_error_mm")),
                column(&format!("{key}_rotation_deg")),
            );
            for o in r[key]["per_object"].as_array().unwrap() {
                let mine: Vec<&Vec<&str>> = rows.iter().filter(|row| row[2] == o["object"].as_str().unwrap()).collect();
                assert_eq!(mine.len() as u64, o["instances"].as_u64().unwrap());
                let right = mine.iter().filter(|row| row[correct] == "1").count();
                let recall = right as f64 / mine.len() as f64;
                assert!((recall - o["recall"].as_f64().unwrap()).abs() < 1e-9, "{key} {o}");
                let mean = mine.iter().map(|row| row[error].parse::<f64>().unwrap()).sum::<f64>() / mine.len() as f64;
                assert!((mean - o["mean_error_mm"].as_f64().unwrap()).abs() < 0.1, "{key} {mean} {o}");
                let symmetric = o["symmetric"] == true;
                assert!(mine.iter().all(|row| row[rotation].is_empty() == symmetric), "{key} {o}");
            }
        }
        for (row, result) in rows.iter().zip(results) {
            assert_eq!(row[0], result.instance.to_string());
            let z: f64 = row[column("z_mm")].parse().unwrap();
            assert!((z - 1000.0 * f64::from(set.instances[result.instance].translation[2])).abs() < 0.1);
        }
    }

    /// The detection report and the box matching agree with the truth:
    /// detections at the true boxes give AP 1 and crop every instance as
    /// the ground truth does; shifted ones count as misses.
    #[test]
    fn perfect_detections_score_ap_one_and_match_every_instance() {
        use super::super::detect::{matched_boxes, report as detection_report};
        use orbpose_core::model::implicit::Detection;
        let (set, _) = rendered_set();
        let detections: Vec<Vec<Detection>> = (0..set.pairs.len())
            .map(|p| {
                let mine = set.instances.iter().filter(|i| i.pair == p);
                mine.filter_map(|i| Some(Detection { object: i.object, score: 1.0, bbox: i.visible_box? })).collect()
            })
            .collect();
        let r = detection_report(set, &detections, 0.1);
        for o in r["per_object"].as_array().unwrap() {
            if o["instances"].as_u64().unwrap() > 0 {
                assert_eq!(o["ap50"].as_f64(), Some(1.0), "{r:#}");
            }
        }
        let boxes = matched_boxes(set, &detections);
        let truth: Vec<Option<[f32; 4]>> = set.instances.iter().map(|i| i.visible_box).collect();
        assert_eq!(boxes, truth);
        let oracle_run =
            |boxes: Option<&[Option<[f32; 4]>]>| report(set, &on_oracle(boxes, 1, |_| {}).unwrap(), "oracle");
        assert_eq!(oracle_run(Some(&boxes))["network"], oracle_run(None)["network"]);
        // Boxes moved by their own width overlap nothing: every instance is missed.
        let moved: Vec<Vec<Detection>> = detections
            .iter()
            .map(|d| {
                d.iter()
                    .map(|d| {
                        let w = d.bbox[2] - d.bbox[0];
                        Detection { bbox: [d.bbox[0] + w, d.bbox[1], d.bbox[2] + w, d.bbox[3]], ..*d }
                    })
                    .collect()
            })
            .collect();
        let missed = matched_boxes(set, &moved);
        assert!(missed.iter().all(Option::is_none));
        let r = oracle_run(Some(&missed));
        assert_eq!((r["network"]["recall"].as_f64(), r["detected"].as_u64()), (Some(0.0), Some(0)), "{r:#}");
        let ap = detection_report(set, &moved, 0.1)["map50"].as_f64().unwrap();
        assert_eq!(ap, 0.0);
    }
}
