//! Training of the implicit-pose network (float, candle) on region-of-interest
//! crops of rendered scenes with ground truth.
//!
//! Each step takes a batch of object instances; for each, a crop around its
//! visible box with GDR-Net's dynamic zoom-in (the box centre shifted and its
//! scale jittered, [`super::data::jittered_roi`]) is cut from the fused
//! image ([`orbpose_core::roi::crop_bilinear`], as on board) and the targets
//! are read on the 32×32 output grid. The loss is the paper's
//!
//! ```text
//! L = λ1·L_b + λ2·L_c + λ3·L_i + λ4·L_k + λ5·L_p,   λ1 = λ2 = 1, λ3 = λ4 = λ5 = 0.05
//! ```
//!
//! where, for the pose network (the box loss `L_b` belongs to the detector):
//!
//! - `L_c`, segmentation: binary cross-entropy of the mask logits against
//!   the instance's visible pixels;
//! - `L_k`, keypoints: cross-entropy of the surface-region map against the
//!   nearest of the object's farthest-point keypoints (class 0: not this
//!   object);
//! - `L_i`, the implicit estimates: L1 of the XYZ map (body coordinates
//!   over the object's half extent) on the instance's pixels;
//! - `L_p`, point matching: `mean_p ‖(R̂·p + t̂) − (R·p + t)‖ / d` over up
//!   to [`MATCH_POINTS`] model points, `d` the diameter, with `t̂` decoded
//!   from the predicted SITE ([`orbpose_core::model::implicit::from_site`],
//!   written in tensor arithmetic so it has gradients) and `R̂` the raw 9D
//!   output made egocentric along the true ray. The projection to SO(3) is
//!   applied at inference only ("SVD-Inference", Levinson et al. 2020,
//!   within a few per cent of training through the SVD): candle has no
//!   differentiable SVD.
//!
//! **Symmetry.** For an object symmetric about an axis (the rocket body)
//! the pose is defined up to a rotation about it, and so are the XYZ and
//! region targets. Each is made canonical (Pitteri et al. 2019): the truth
//! is rotated about the axis so that the direction towards the camera, in
//! the body frame, lies in the body's `x–z` half-plane with `x ≥ 0`; the
//! XYZ target and the regions are rotated with it.

use candle_core::{DType, Device, Tensor};
use orbpose_core::model::Arch;
use orbpose_core::model::implicit::{MASK_OUTPUT, RT_OUTPUT, SRM_OUTPUT, XYZ_OUTPUT};
use orbpose_core::pose::{Mat3, allocentric, ray_rotation};
use orbpose_core::roi::Roi;
use rand_core::SeedableRng;

use super::data::{GtSet, Instance, ObjectModel, RoiSample, jittered_roi, roi_sample};
use crate::float::FloatNet;
use crate::train::{TrainOptions, TrainReport, c, centred, run_epochs, start};

type Result<T> = std::result::Result<T, String>;

/// Model points per object in the point-matching loss.
pub const MATCH_POINTS: usize = 64;

/// The loss weights `λ1..λ5` (box, segmentation, implicit, keypoints,
/// pose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossWeights {
    /// `λ1`, the detector's box loss.
    pub boxes: f64,
    /// `λ2`, segmentation.
    pub segmentation: f64,
    /// `λ3`, the XYZ (implicit) estimates.
    pub implicit: f64,
    /// `λ4`, keypoints (surface regions).
    pub keypoints: f64,
    /// `λ5`, point matching.
    pub pose: f64,
}

impl LossWeights {
    /// The paper's best: `λ1 = λ2 = 1`, `λ3 = λ4 = λ5 = 0.05`.
    pub const PAPER: Self = Self { boxes: 1.0, segmentation: 1.0, implicit: 0.05, keypoints: 0.05, pose: 0.05 };
}

/// Options of the pose network's training beside the common ones.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseTrainConfig {
    /// The loss weights.
    pub weights: LossWeights,
    /// Dynamic zoom-in: the box centre moves by up to this share of the
    /// box's width and height.
    pub shift: f32,
    /// Dynamic zoom-in: the ROI's scale is `1.5·(1 ± scale_jitter)`.
    pub scale_jitter: f32,
    /// Instances less visible than this are left out.
    pub min_visible: f32,
    /// The objects trained on, one bit per index into [`GtSet::objects`]
    /// (bit `k` set: object `k`'s instances are trained on).
    pub objects: u64,
    /// The objects trained modulo a half turn about their body `z` axis,
    /// bits as `objects`: for each, the XYZ, region and point-matching
    /// terms take the truth or the truth turned by π, whichever the
    /// network is nearer (an object that looks nearly the same turned, so
    /// that the map can commit to one of the two instead of averaging
    /// them; which one it is must then be told apart).
    pub half_turn: u64,
}

impl PoseTrainConfig {
    /// GDR-Net's zoom-in jitter (±25 % shift and scale), the paper's
    /// weights, instances at least 10 % visible.
    pub const DEFAULT: Self = Self {
        weights: LossWeights::PAPER,
        shift: 0.25,
        scale_jitter: 0.25,
        min_visible: 0.1,
        objects: u64::MAX,
        half_turn: 0,
    };
}

/// Rotation by `a` about the body `z` axis.
fn rot_z(a: f32) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0f32; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// The angle about the body `z` axis that makes the truth of a symmetric
/// object canonical (see the module docs): the camera direction in the body
/// frame, `Rᵀ·(−t)`, rotated by `−θ` about `z`, has `y = 0` and `x ≥ 0`.
pub fn canonical_angle(rotation: &Mat3, translation: [f32; 3]) -> f32 {
    let v: Vec<f32> = (0..3).map(|j| -(0..3).map(|i| rotation[i][j] * translation[i]).sum::<f32>()).collect();
    v[1].atan2(v[0])
}

/// The rotation of a symmetric object's truth made canonical about its
/// axis (see the module docs): `R·Rz(θ)` with θ = [`canonical_angle`].
#[must_use]
pub fn canonical_rotation(rotation: &Mat3, translation: [f32; 3]) -> Mat3 {
    mul(rotation, &rot_z(canonical_angle(rotation, translation)))
}

/// One instance's truth as trained: rotation and translation (egocentric,
/// canonical for symmetric objects), and its sample with targets rotated
/// to match.
pub(crate) struct Prepared {
    pub(crate) rotation: Mat3,
    pub(crate) translation: [f32; 3],
    pub(crate) sample: RoiSample,
}

/// The truth and targets of `inst` as trained (and as the evaluation
/// scores the maps): unchanged for an object without a symmetry axis;
/// for a symmetric one the rotation made canonical and the XYZ and region
/// targets rotated with it.
pub(crate) fn prepare(set: &GtSet, inst: &Instance, sample: RoiSample) -> Prepared {
    let model = &set.objects[inst.object];
    if !model.symmetric {
        return Prepared { rotation: inst.rotation, translation: inst.translation, sample };
    }
    let rotation = canonical_rotation(&inst.rotation, inst.translation);
    let mut sample = sample;
    turn_targets(model, &mut sample, -canonical_angle(&inst.rotation, inst.translation));
    Prepared { rotation, translation: inst.translation, sample }
}

/// Turns `sample`'s XYZ and region targets by `angle` about the body `z`
/// axis (the truth turned by `−angle`): each object cell's point turned,
/// its region the turned point's nearest keypoint.
fn turn_targets(model: &ObjectModel, sample: &mut RoiSample, angle: f32) {
    let back = rot_z(angle);
    let h = model.half_extent;
    for (xyz, region) in sample.xyz.iter_mut().zip(sample.srm.iter_mut()) {
        if *region == 0 {
            continue;
        }
        let p = [xyz[0] * h[0], xyz[1] * h[1], xyz[2] * h[2]];
        let q: Vec<f32> = back.iter().map(|r| r[0] * p[0] + r[1] * p[1] + r[2] * p[2]).collect();
        *xyz = [q[0] / h[0], q[1] / h[1], q[2] / h[2]];
        let nearest = model
            .keypoints
            .iter()
            .enumerate()
            .map(|(k, kp)| (k, (0..3).map(|a| (kp[a] - q[a]).powi(2)).sum::<f32>()))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, _)) = nearest {
            *region = k as u32 + 1;
        }
    }
}

/// The region cross-entropy of `logits` (`n·cells × classes`) against the
/// targets `srm` (`n·cells`), averaged over every cell; with `turned`
/// targets, each of the `n` instances' mean against whichever of its two
/// is nearer.
fn region_loss(logits: &Tensor, srm: &Tensor, turned: Option<&Tensor>, n: usize) -> candle_core::Result<Tensor> {
    let Some(turned) = turned else {
        return candle_nn::loss::cross_entropy(logits, srm);
    };
    let log_p = candle_nn::ops::log_softmax(logits, 1)?;
    let per_instance = |t: &Tensor| log_p.gather(&t.unsqueeze(1)?, 1)?.neg()?.reshape((n, ()))?.mean(1);
    per_instance(srm)?.minimum(&per_instance(turned)?)?.mean_all()
}

/// The L1 distance of the XYZ map `pred` from `target` (both `n × 3 × h ×
/// w`) over the cells where `on` is 1, summed; with `turned` targets, each
/// instance's sum against whichever of its two is nearer.
fn xyz_l1(pred: &Tensor, target: &Tensor, turned: Option<&Tensor>, on: &Tensor) -> candle_core::Result<Tensor> {
    let l1 = |t: &Tensor| (pred - t)?.abs()? * on;
    let Some(turned) = turned else {
        return l1(target)?.sum_all();
    };
    let per_instance = |t: &Tensor| l1(t)?.flatten_from(1)?.sum(1);
    per_instance(target)?.minimum(&per_instance(turned)?)?.sum_all()
}

/// Mean binary cross-entropy of `logits` against `targets` in [0, 1], in
/// the stable form `max(x, 0) − x·t + ln(1 + e^−|x|)` (candle's own takes
/// the log of the sigmoid, which is −∞ once the sigmoid rounds to 0 or 1).
pub fn bce_with_logits(logits: &Tensor, targets: &Tensor) -> candle_core::Result<Tensor> {
    let softplus = (logits.abs()?.neg()?.exp()? + 1.0)?.log()?;
    (logits.relu()? - (logits * targets)?)?.add(&softplus)?.mean_all()
}

/// The network input of a crop: its RGB and one constant plane per object
/// class (255 for the crop's class, 0 for the others), NHWC bytes.
pub fn roi_input(rgb: &[u8], object: usize, objects: usize) -> Vec<u8> {
    rgb.chunks_exact(3)
        .flat_map(|p| {
            let planes = (0..objects).map(move |k| if k == object { 255 } else { 0 });
            p.iter().copied().chain(planes)
        })
        .collect()
}

/// Evenly spaced model points (at most [`MATCH_POINTS`]), over the
/// diameter.
fn match_points(points: &[[f32; 3]], diameter: f32) -> Vec<[f32; 3]> {
    let step = points.len().div_ceil(MATCH_POINTS).max(1);
    points.iter().step_by(step).map(|p| [p[0] / diameter, p[1] / diameter, p[2] / diameter]).collect()
}

/// The instances trained on: in view, visible enough.
#[must_use]
pub fn trainable(set: &GtSet, min_visible: f32) -> Vec<usize> {
    (0..set.instances.len())
        .filter(|&i| {
            let inst = &set.instances[i];
            inst.visible_box.is_some() && inst.visible_fraction >= min_visible
        })
        .collect()
}

/// The instances `cfg` trains on: [`trainable`] ones of its objects.
#[must_use]
pub fn trained_on(set: &GtSet, cfg: &PoseTrainConfig) -> Vec<usize> {
    let mut instances = trainable(set, cfg.min_visible);
    instances.retain(|&i| set.instances[i].object < 64 && cfg.objects >> set.instances[i].object & 1 == 1);
    instances
}

/// Trains the pose network `arch` on `set`, whose pairs' RGB inputs (fused,
/// or visible for the no-fusion case) are `images`.
pub fn train_pose(
    arch: &Arch,
    set: &GtSet,
    images: &[Vec<u8>],
    opts: &TrainOptions,
    cfg: &PoseTrainConfig,
) -> Result<(FloatNet, TrainReport)> {
    let device = Device::Cpu;
    let (net, varmap, history) = start(arch, opts, &device)?;
    let input = arch.shape(arch.input());
    let size = input.h;
    let objects = input.c - 3;
    let grid = arch.shape(arch.outputs()[MASK_OUTPUT]);
    let cells = grid.h * grid.w;
    let regions = arch.shape(arch.outputs()[SRM_OUTPUT]).c;
    let instances = trained_on(set, cfg);
    if instances.is_empty() {
        return Err("no instance is visible enough to train on".into());
    }
    let points: Vec<Vec<[f32; 3]>> = set.objects.iter().map(|o| match_points(&o.points, o.diameter_m)).collect();
    let camera = set.camera;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(opts.seed ^ ((history.losses.len() as u64) << 32) ^ 0x1f9d);
    let w = cfg.weights;
    let net_ref = &net;
    let report = run_epochs("implicit-pose", instances.len(), opts, &net, &varmap, history, |batch| {
        let n = batch.len();
        let mut prepared = Vec::with_capacity(n);
        let mut rois: Vec<Roi> = Vec::with_capacity(n);
        for &k in batch {
            let inst = &set.instances[instances[k]];
            let roi = jittered_roi(inst, &mut rng, cfg.shift, cfg.scale_jitter).ok_or("instance without a box")?;
            let sample = roi_sample(set, instances[k], roi, &images[inst.pair], size)?;
            prepared.push((inst, prepare(set, inst, sample)));
            rois.push(roi);
        }
        if prepared.iter().any(|(inst, _)| inst.object >= objects) {
            return Err(format!("the network has {objects} object planes; the set has more objects"));
        }
        let pixels: Vec<u8> =
            prepared.iter().flat_map(|(inst, p)| roi_input(&p.sample.image, inst.object, objects)).collect();
        let x = centred(&pixels, n, size, size, 3 + objects, &device)?;
        let acts = c(net_ref.forward(&x, true))?;
        let out = |o: usize| acts.tensors[usize::from(arch.outputs()[o])].clone();

        // The targets turned half a turn, for the objects trained modulo
        // it (`None` for the others and when none is).
        let turned: Vec<Option<RoiSample>> = prepared
            .iter()
            .map(|(inst, p)| {
                (inst.object < 64 && cfg.half_turn >> inst.object & 1 == 1).then(|| {
                    let mut t = p.sample.clone();
                    turn_targets(&set.objects[inst.object], &mut t, std::f32::consts::PI);
                    t
                })
            })
            .collect();
        let any_turned = turned.iter().any(Option::is_some);
        // Each instance's own targets, or its turned ones.
        let targets = |turn: bool| {
            prepared.iter().zip(&turned).map(move |((_, p), t)| match t {
                Some(t) if turn => t,
                _ => &p.sample,
            })
        };

        // Segmentation and keypoints, on every cell.
        let mask_t: Vec<f32> = prepared.iter().flat_map(|(_, p)| p.sample.mask.iter().copied()).collect();
        let mask_t = c(Tensor::from_vec(mask_t, (n, 1, grid.h, grid.w), &device))?;
        let seg = c(bce_with_logits(&out(MASK_OUTPUT), &mask_t))?;
        let logits = c(out(SRM_OUTPUT).permute((0, 2, 3, 1)).and_then(|t| t.reshape((n * cells, regions))))?;
        let srm_of = |turn: bool| {
            let srm: Vec<u32> = targets(turn).flat_map(|t| t.srm.iter().copied()).collect();
            c(Tensor::from_vec(srm, n * cells, &device))
        };
        let srm_turned = any_turned.then(|| srm_of(true)).transpose()?;
        let keypoints = c(region_loss(&logits, &srm_of(false)?, srm_turned.as_ref(), n))?;

        // XYZ on the instance's pixels.
        let on = c(mask_t.broadcast_as((n, 3, grid.h, grid.w)))?;
        let xyz_of = |turn: bool| {
            let xyz_t: Vec<f32> =
                targets(turn).flat_map(|t| (0..3).flat_map(move |a| t.xyz.iter().map(move |v| v[a]))).collect();
            c(Tensor::from_vec(xyz_t, (n, 3, grid.h, grid.w), &device))
        };
        let xyz_turned = any_turned.then(|| xyz_of(true)).transpose()?;
        let l1 = c(xyz_l1(&out(XYZ_OUTPUT), &xyz_of(false)?, xyz_turned.as_ref(), &on))?;
        let pixels_on = c(on.sum_all().and_then(|s| s + 1.0))?;
        let implicit = c(l1 / pixels_on)?;

        // Point matching through the SITE decode.
        let rt = c(out(RT_OUTPUT).flatten_from(1))?;
        let m = c(rt.narrow(1, 0, 9).and_then(|m| m.reshape((n, 3, 3))))?;
        let s = c(rt.narrow(1, 9, 3))?;
        let mut pose_terms = Vec::with_capacity(n);
        for (b, (((inst, p), roi), turn)) in prepared.iter().zip(&rois).zip(&turned).enumerate() {
            let model = &set.objects[inst.object];
            let d = model.diameter_m;
            let q = ray_rotation(p.translation);
            let pts = &points[inst.object];
            let np = pts.len();
            let p_t = c(Tensor::from_vec(
                pts.iter().flat_map(|v| v.iter().copied()).collect::<Vec<f32>>(),
                (np, 3),
                &device,
            ))?;
            let q_t = c(Tensor::from_vec(q.iter().flatten().copied().collect::<Vec<f32>>(), (3, 3), &device))?;
            // t̂ from the SITE, as from_site does.
            let sb = c(s.get(b))?;
            let (s0, s1, s2) = (c(sb.get(0))?, c(sb.get(1))?, c(sb.get(2))?);
            let z = c(s2 * f64::from(camera.fx * d / roi.side))?;
            let u = c((s0 * f64::from(roi.side)).and_then(|u| u + f64::from(roi.cx - camera.cx)))?;
            let v = c((s1 * f64::from(roi.side)).and_then(|v| v + f64::from(roi.cy - camera.cy)))?;
            let tx = c((u * &z).and_then(|t| t / f64::from(camera.fx)))?;
            let ty = c((v * &z).and_then(|t| t / f64::from(camera.fy)))?;
            let t_hat = c(Tensor::stack(&[tx, ty, z], 0))?;
            let t_true = c(Tensor::from_vec(p.translation.to_vec(), 3, &device))?;
            // In the allocentric frame: (M − R_allo)·p + Qᵀ(t̂ − t), over d.
            let dt = c((t_hat - t_true)
                .and_then(|dt| q_t.t()?.matmul(&dt.reshape((3, 1))?))
                .and_then(|dt| dt / f64::from(d)))?;
            let error_to = |rotation: &Mat3| {
                let allo = allocentric(rotation, p.translation);
                let allo_t =
                    c(Tensor::from_vec(allo.iter().flatten().copied().collect::<Vec<f32>>(), (3, 3), &device))?;
                let diff = c(c(m.get(b))?.broadcast_sub(&allo_t).and_then(|dm| dm.matmul(&p_t.t()?)))?;
                // The epsilon keeps the square root's gradient finite at zero.
                c(diff.broadcast_add(&dt).and_then(|e| (e.sqr()?.sum(0)? + 1e-12)?.sqrt()?.mean_all()))
            };
            let err = error_to(&p.rotation)?;
            let err = if turn.is_some() {
                c(err.minimum(&error_to(&mul(&p.rotation, &rot_z(std::f32::consts::PI)))?))?
            } else {
                err
            };
            pose_terms.push(err);
        }
        let pose = c(Tensor::stack(&pose_terms, 0).and_then(|t| t.mean_all()))?;

        let total = c((seg * w.segmentation)
            .and_then(|l| l + (keypoints * w.keypoints)?)
            .and_then(|l| l + (implicit * w.implicit)?)
            .and_then(|l| l + (pose * w.pose)?))?;
        c(total.to_dtype(DType::F32))
    })?;
    Ok((net, report))
}

/// The float network's raw outputs on one crop (eval mode): mask logits,
/// SRM logits and XYZ map, each NHWC-flattened, and the 12 RT values.
pub struct PoseOutputs {
    /// Mask logits, `cells` values.
    pub mask: Vec<f32>,
    /// SRM logits, `cells × (R + 1)`.
    pub srm: Vec<f32>,
    /// XYZ over the half extent, `cells × 3`.
    pub xyz: Vec<f32>,
    /// Rotation (9, allocentric) and SITE (3).
    pub rt: [f32; 12],
}

/// Runs the float pose network on crops (`n` inputs of NHWC bytes).
pub fn float_outputs(net: &FloatNet, inputs: &[u8], n: usize) -> Result<Vec<PoseOutputs>> {
    let arch = net.arch();
    let s = arch.shape(arch.input());
    let x = centred(inputs, n, s.h, s.w, s.c, &Device::Cpu)?;
    let acts = c(net.forward(&x, false))?;
    let item = |o: usize, k: usize| c(crate::parity::nhwc_item(&acts.tensors[usize::from(arch.outputs()[o])], k));
    (0..n)
        .map(|k| {
            let rt = item(RT_OUTPUT, k)?;
            Ok(PoseOutputs {
                mask: item(MASK_OUTPUT, k)?,
                srm: item(SRM_OUTPUT, k)?,
                xyz: item(XYZ_OUTPUT, k)?,
                rt: rt.try_into().map_err(|_| "RT head is not 12 wide")?,
            })
        })
        .collect()
}

/// `logits` of one cell's classes: the index of the largest.
#[must_use]
pub fn argmax(logits: &[f32]) -> usize {
    logits.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map_or(0, |m| m.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_angle_puts_the_view_in_the_xz_half_plane() {
        use orbpose_core::pose::Euler;
        for (e, t) in [
            (Euler { rx: 0.3, ry: -0.2, rz: 1.0 }, [0.2f32, -0.1, 3.0]),
            (Euler { rx: 2.0, ry: 0.5, rz: -2.5 }, [-0.5, 0.4, 2.0]),
        ] {
            let r = e.to_matrix();
            let theta = canonical_angle(&r, t);
            let rc = mul(&r, &rot_z(theta));
            let v: Vec<f32> = (0..3).map(|j| -(0..3).map(|i| rc[i][j] * t[i]).sum::<f32>()).collect();
            assert!(v[1].abs() < 1e-5 && v[0] >= 0.0, "{v:?}");
            // The canonical truth moves a point on the axis nowhere new.
            let p = [0.0, 0.0, 0.4];
            let a: Vec<f32> = r.iter().map(|row| row[2] * p[2]).collect();
            let b: Vec<f32> = rc.iter().map(|row| row[2] * p[2]).collect();
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn bce_is_finite_for_saturated_logits_and_matches_the_definition() {
        let d = Device::Cpu;
        let x = Tensor::new(&[-200f32, -2.0, 0.0, 3.0, 200.0], &d).unwrap();
        let t = Tensor::new(&[0f32, 1.0, 0.5, 0.0, 1.0], &d).unwrap();
        let got = bce_with_logits(&x, &t).unwrap().to_scalar::<f32>().unwrap();
        let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
        // The three unsaturated terms by the definition; the saturated ones
        // are right (loss 0 in the limit).
        let terms: f64 = [(-2.0f64, 1.0f64), (0.0, 0.5), (3.0, 0.0)]
            .iter()
            .map(|&(v, t)| -(t * sig(v).ln() + (1.0 - t) * (1.0 - sig(v)).ln()))
            .sum();
        assert!((f64::from(got) - terms / 5.0).abs() < 1e-6, "{got} vs {}", terms / 5.0);
    }

    #[test]
    fn roi_input_appends_one_hot_planes() {
        let rgb = [10u8, 20, 30, 40, 50, 60];
        assert_eq!(roi_input(&rgb, 1, 3), vec![10, 20, 30, 0, 255, 0, 40, 50, 60, 0, 255, 0]);
    }

    /// `objects` keeps the trainable instances of the objects it names and
    /// no others; every object's by default.
    #[test]
    fn trained_on_keeps_the_named_objects_only() {
        use crate::render::{
            Condition, DatasetSpec, OutputOptions, RenderSettings, Renderer, Split, catalogue, write_dataset,
        };
        let dir = tempfile::Builder::new().prefix("orbpose-implicit-train-").tempdir().unwrap();
        let settings =
            RenderSettings { width: 320, height: 256, supersample: 1, shadow_map_size: 256, ..Default::default() };
        let renderer = Renderer::with_objects(catalogue(8).unwrap(), settings).unwrap();
        let spec = DatasetSpec { seed: 11, split: Split::Train, condition: Condition::Normal, count: 3 };
        write_dataset(&renderer, &spec, dir.path(), &OutputOptions { downscale: 2, ..OutputOptions::default() })
            .unwrap();
        let set = GtSet::load(dir.path(), None).unwrap();
        let all = trainable(&set, PoseTrainConfig::DEFAULT.min_visible);
        assert_eq!(trained_on(&set, &PoseTrainConfig::DEFAULT), all);
        let mut seen = 0;
        for k in 0..set.objects.len() {
            let cfg = PoseTrainConfig { objects: 1 << k, ..PoseTrainConfig::DEFAULT };
            let only = trained_on(&set, &cfg);
            let expected: Vec<usize> = all.iter().copied().filter(|&i| set.instances[i].object == k).collect();
            assert!(!only.is_empty(), "object {k} has no instance to train on");
            assert_eq!(only, expected);
            seen += only.len();
        }
        assert_eq!(seen, all.len());
        assert!(trained_on(&set, &PoseTrainConfig { objects: 0, ..PoseTrainConfig::DEFAULT }).is_empty());
    }

    /// A half turn about body `z` negates a point's `x` and `y`, relabels
    /// its region by the turned point, and twice is no turn.
    #[test]
    fn a_half_turn_negates_x_and_y_and_relabels_the_regions() {
        let keypoints = vec![[0.2, 0.1, 0.0], [-0.2, -0.1, 0.0], [0.0, 0.0, 0.05]];
        let model = ObjectModel {
            id: 3,
            name: "plate".into(),
            diameter_m: 0.5,
            symmetric: false,
            points: Vec::new(),
            half_extent: [0.25, 0.2, 0.05],
            keypoints,
        };
        let sample = RoiSample {
            instance: 0,
            roi: Roi::new(10.0, 10.0, 20.0).unwrap(),
            image: Vec::new(),
            mask: vec![1.0, 1.0, 0.0],
            srm: vec![1, 3, 0],
            xyz: vec![[0.8, 0.5, 0.0], [0.0, 0.0, 1.0], [0.0; 3]],
        };
        let mut turned = sample.clone();
        turn_targets(&model, &mut turned, std::f32::consts::PI);
        assert_eq!(turned.srm, [2, 3, 0]);
        for (t, s) in turned.xyz.iter().zip(&sample.xyz) {
            assert!((t[0] + s[0]).abs() < 1e-6 && (t[1] + s[1]).abs() < 1e-6 && (t[2] - s[2]).abs() < 1e-6, "{t:?}");
        }
        let mut back = turned.clone();
        turn_targets(&model, &mut back, std::f32::consts::PI);
        assert_eq!(back.srm, sample.srm);
        for (b, s) in back.xyz.iter().zip(&sample.xyz) {
            assert!(b.iter().zip(s).all(|(b, s)| (b - s).abs() < 1e-6), "{b:?}");
        }
    }

    /// With turned targets each instance is scored against the nearer of
    /// its two: a map (or region map) that matches the turned truth of one
    /// instance and the truth of the other costs nothing, and without the
    /// turned targets it does; where both are the same the losses are the
    /// plain ones.
    #[test]
    fn turned_targets_score_the_nearer_truth() {
        let d = Device::Cpu;
        // Two instances, one cell of three channels each.
        let target = Tensor::new(&[[[[0.5f32]], [[-0.25]], [[0.1]]], [[[0.3]], [[0.2]], [[-0.4]]]], &d).unwrap();
        let turned = Tensor::new(&[[[[-0.5f32]], [[0.25]], [[0.1]]], [[[0.3]], [[0.2]], [[-0.4]]]], &d).unwrap();
        let on = Tensor::ones((2, 3, 1, 1), DType::F32, &d).unwrap();
        let l1 = |pred: &Tensor, turned: Option<&Tensor>| {
            xyz_l1(pred, &target, turned, &on).unwrap().to_scalar::<f32>().unwrap()
        };
        assert!(l1(&turned, Some(&turned)) < 1e-7);
        assert!((l1(&turned, None) - 1.5).abs() < 1e-6);
        assert!((l1(&target, Some(&turned)) - l1(&target, None)).abs() < 1e-7);
        let pred = Tensor::zeros((2, 3, 1, 1), DType::F32, &d).unwrap();
        assert!((l1(&pred, Some(&target)) - l1(&pred, None)).abs() < 1e-6);

        // Regions: two instances of two cells, three classes; the logits
        // pick the turned regions of the first and the plain ones of the second.
        let srm = Tensor::new(&[1u32, 2, 0, 1], &d).unwrap();
        let srm_turned = Tensor::new(&[2u32, 1, 0, 1], &d).unwrap();
        let pick = |class: usize| -> [f32; 3] { std::array::from_fn(|k| if k == class { 20.0 } else { -20.0 }) };
        let logits = Tensor::new(&[pick(2), pick(1), pick(0), pick(1)], &d).unwrap();
        let ce = |turned: Option<&Tensor>| region_loss(&logits, &srm, turned, 2).unwrap().to_scalar::<f32>().unwrap();
        assert!(ce(Some(&srm_turned)) < 1e-6);
        assert!(ce(None) > 10.0);
        assert!((ce(Some(&srm)) - ce(None)).abs() < 1e-5);
    }
}
