//! The implicit-pose family's detector (`implicit-detect`): its training
//! targets and loss, its float and int8 runs, and its evaluation.
//!
//! **Targets** (CenterNet, Zhou et al. 2019). Per object class, a heat map
//! on the stride-8 grid: for every instance at least
//! [`DetectTrainConfig::min_visible`] visible, a Gaussian around the cell
//! holding the centre of its visible box, exactly 1 at that cell, with
//! `σ = (2r + 1)/6` and `r` a quarter of the box's smaller side in cells;
//! overlapping instances of a class keep the maximum. At each centre cell,
//! the box as [`decode_box`](orbpose_core::model::implicit::decode_box) reads it: the centre's offset from the cell
//! centre and the log width and height in cells.
//!
//! **Loss.** `L = L_heat + λ1·L_b`, `λ1 = 1` (the paper's): `L_heat` is
//! CenterNet's penalty-reduced focal loss (α = 2, β = 4) over all cells,
//! divided by the number of centres; `L_b`, the paper's IoU box loss, is
//! `1 − GIoU` (Rezatofighi et al. 2019: an IoU loss that still has a
//! gradient when the boxes do not overlap) of the decoded box against the
//! truth at each centre cell.
//!
//! **Evaluation.** Detections are [`implicit::detections`] (the code the
//! boards run) above a logit threshold; AP at IoU 0.5 per class, VOC's
//! all-point interpolation. Instances less visible than the training
//! threshold are neither required nor counted against a detection that
//! finds them. For the pose network, each instance gets the box of the
//! best-scoring detection of its class overlapping it by IoU ≥ 0.5, or
//! none (a miss, counted wrong by ADD).

use candle_core::{DType, Device, Tensor};
use orbpose_core::model::implicit::{
    self, BOX_OUTPUT, DETECTION_THRESHOLD, DETECTOR_STRIDE, Detection, DetectorMaps, HEATMAP_OUTPUT, MAX_DETECTIONS,
};
use orbpose_core::model::{Arch, ValidatedModel};
use serde_json::{Value, json};

use super::data::{GtSet, Instance};
use crate::float::FloatNet;
use crate::parity::{self, AlignedBlob};
use crate::train::{TrainOptions, TrainReport, c, centred, run_epochs, start};

type Result<T> = std::result::Result<T, String>;

/// Options of the detector's training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectTrainConfig {
    /// `λ1`, the box loss's weight.
    pub box_weight: f64,
    /// Instances less visible than this are not targets.
    pub min_visible: f32,
}

impl DetectTrainConfig {
    /// The paper's `λ1 = 1`; instances at least 10 % visible.
    pub const DEFAULT: Self = Self { box_weight: 1.0, min_visible: 0.1 };
}

/// The grid of `arch`'s heat map: rows, columns, classes.
fn grid(arch: &Arch) -> (usize, usize, usize) {
    let s = arch.shape(arch.outputs()[HEATMAP_OUTPUT]);
    (s.h, s.w, s.c)
}

/// One pair's training targets: the heat map (NCHW: class, row, column)
/// and, per centre, its flat cell index `(row · cols + col)`, its class and
/// its box.
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    /// Per class and cell, in `[0, 1]`.
    pub heat: Vec<f32>,
    /// The centres: cell, class, `[x0, y0, x1, y1]` pixels.
    pub centres: Vec<(usize, usize, [f32; 4])>,
}

/// The targets of one pair's `instances` on a `rows × cols × objects` grid.
#[must_use]
pub fn targets<'a>(
    instances: impl IntoIterator<Item = &'a Instance>,
    (rows, cols, objects): (usize, usize, usize),
    min_visible: f32,
) -> Targets {
    let s = DETECTOR_STRIDE as f32;
    let mut heat = vec![0f32; objects * rows * cols];
    let mut centres = Vec::new();
    for inst in instances.into_iter().filter(|i| i.object < objects) {
        let Some(b) = inst.visible_box.filter(|_| inst.visible_fraction >= min_visible) else { continue };
        let (u, v) = ((b[0] + b[2]) / (2.0 * s) - 0.5, (b[1] + b[3]) / (2.0 * s) - 0.5);
        let col = (u.round().max(0.0) as usize).min(cols - 1);
        let row = (v.round().max(0.0) as usize).min(rows - 1);
        let r = (0.25 * ((b[2] - b[0]).min(b[3] - b[1]) / s)).round();
        let sigma = (2.0 * r + 1.0) / 6.0;
        let plane = &mut heat[inst.object * rows * cols..(inst.object + 1) * rows * cols];
        for (k, t) in plane.iter_mut().enumerate() {
            let (dr, dc) = ((k / cols) as f32 - row as f32, (k % cols) as f32 - col as f32);
            let g = if dr == 0.0 && dc == 0.0 { 1.0 } else { (-(dr * dr + dc * dc) / (2.0 * sigma * sigma)).exp() };
            *t = t.max(g);
        }
        centres.push((row * cols + col, inst.object, b));
    }
    Targets { heat, centres }
}

/// CenterNet's penalty-reduced focal loss of `logits` against `heat`
/// (same shape), summed and divided by `positives` (at least 1).
pub fn focal_loss(logits: &Tensor, heat: &Tensor, positives: usize) -> candle_core::Result<Tensor> {
    let p = candle_nn::ops::sigmoid(logits)?.clamp(1e-4, 1.0 - 1e-4)?;
    let pos = heat.ge(1.0 - 1e-6)?.to_dtype(DType::F32)?;
    let neg = pos.affine(-1.0, 1.0)?;
    let one_minus_p = p.affine(-1.0, 1.0)?;
    let pos_term = (one_minus_p.sqr()? * p.log()?)?.mul(&pos)?;
    let reduce = heat.affine(-1.0, 1.0)?.powf(4.0)?;
    let neg_term = (reduce * p.sqr()?)?.mul(&one_minus_p.log()?)?.mul(&neg)?;
    (pos_term + neg_term)?.sum_all()?.neg()? / positives.max(1) as f64
}

/// `1 − GIoU` of boxes `a` and `b` (`[P, 4]`, `x0, y0, x1, y1`), averaged.
pub fn giou_loss(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let col = |t: &Tensor, k: usize| t.narrow(1, k, 1);
    let (ax0, ay0, ax1, ay1) = (col(a, 0)?, col(a, 1)?, col(a, 2)?, col(a, 3)?);
    let (bx0, by0, bx1, by1) = (col(b, 0)?, col(b, 1)?, col(b, 2)?, col(b, 3)?);
    let area_a = ((&ax1 - &ax0)? * (&ay1 - &ay0)?)?;
    let area_b = ((&bx1 - &bx0)? * (&by1 - &by0)?)?;
    let iw = (ax1.minimum(&bx1)? - ax0.maximum(&bx0)?)?.relu()?;
    let ih = (ay1.minimum(&by1)? - ay0.maximum(&by0)?)?.relu()?;
    let inter = (iw * ih)?;
    let union = ((area_a + area_b)? - &inter)?;
    let cw = (ax1.maximum(&bx1)? - ax0.minimum(&bx0)?)?;
    let ch = (ay1.maximum(&by1)? - ay0.minimum(&by0)?)?;
    let hull = (cw * ch)?;
    let iou = (&inter / (&union + 1e-6)?)?;
    let giou = (iou - ((&hull - &union)? / (&hull + 1e-6)?)?)?;
    giou.affine(-1.0, 1.0)?.mean_all()
}

/// Trains the detector `arch` on the pairs of `set`, whose RGB inputs
/// (fused, or one sensor's) are `images`.
pub fn train_detector(
    arch: &Arch,
    set: &GtSet,
    images: &[Vec<u8>],
    opts: &TrainOptions,
    cfg: &DetectTrainConfig,
) -> Result<(FloatNet, TrainReport)> {
    let device = Device::Cpu;
    let (net, varmap, history) = start(arch, opts, &device)?;
    let input = arch.shape(arch.input());
    let (rows, cols, objects) = grid(arch);
    if set.objects.len() > objects {
        return Err(format!("the detector has {objects} classes; the set has {} objects", set.objects.len()));
    }
    if (set.camera.height, set.camera.width) != (input.h, input.w) {
        return Err(format!(
            "the images are {}x{}; the detector reads {}x{}",
            set.camera.width, set.camera.height, input.w, input.h
        ));
    }
    let all: Vec<Targets> = (0..set.pairs.len())
        .map(|p| targets(set.instances.iter().filter(|i| i.pair == p), (rows, cols, objects), cfg.min_visible))
        .collect();
    let stride = DETECTOR_STRIDE as f64;
    let cells = rows * cols;
    let net_ref = &net;
    let report = run_epochs("implicit-detect", set.pairs.len(), opts, &net, &varmap, history, |batch| {
        let n = batch.len();
        let pixels: Vec<u8> = batch.iter().flat_map(|&p| images[p].iter().copied()).collect();
        let x = centred(&pixels, n, input.h, input.w, 3, &device)?;
        let acts = c(net_ref.forward(&x, true))?;
        let out = |o: usize| acts.tensors[usize::from(arch.outputs()[o])].clone();
        let heat_t: Vec<f32> = batch.iter().flat_map(|&p| all[p].heat.iter().copied()).collect();
        let heat_t = c(Tensor::from_vec(heat_t, (n, objects, rows, cols), &device))?;
        let positives: usize = batch.iter().map(|&p| all[p].centres.len()).sum();
        let heat = c(focal_loss(&out(HEATMAP_OUTPUT), &heat_t, positives))?;
        if positives == 0 {
            return Ok(heat);
        }
        // The box map at the centre cells, decoded as decode_box does.
        let mut index = Vec::with_capacity(positives);
        let (mut grid_xy, mut truth) = (Vec::with_capacity(2 * positives), Vec::with_capacity(4 * positives));
        for (b, &p) in batch.iter().enumerate() {
            for &(cell, _, bbox) in &all[p].centres {
                index.push(u32::try_from(b * cells + cell).map_err(|e| e.to_string())?);
                grid_xy.extend([(cell % cols) as f32 + 0.5, (cell / cols) as f32 + 0.5]);
                truth.extend(bbox);
            }
        }
        let index = c(Tensor::from_vec(index, positives, &device))?;
        let grid_xy = c(Tensor::from_vec(grid_xy, (positives, 2), &device))?;
        let truth = c(Tensor::from_vec(truth, (positives, 4), &device))?;
        let boxes = c(out(BOX_OUTPUT).permute((0, 2, 3, 1)).and_then(|t| t.reshape((n * cells, 4))))?;
        let picked = c(boxes.index_select(&index, 0))?;
        let centre = c((picked.narrow(1, 0, 2).and_then(|o| o + &grid_xy)).and_then(|c| c * stride))?;
        let size =
            c(picked.narrow(1, 2, 2).and_then(|l| l.clamp(-8.0, 8.0)).and_then(|l| l.exp()).and_then(|e| e * stride))?;
        let half = c(size * 0.5)?;
        let (low, high) = (c(&centre - &half)?, c(&centre + &half)?);
        let decoded = c(Tensor::cat(&[low, high], 1).and_then(|t| t.contiguous()))?;
        let giou = c(giou_loss(&decoded, &truth))?;
        c(c(giou * cfg.box_weight)? + heat)
    })?;
    Ok((net, report))
}

/// What runs the detector on one image.
pub enum Detector<'a> {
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

/// The detections of every image, through [`implicit::detections`].
pub fn detect_all(detector: &Detector<'_>, images: &[Vec<u8>]) -> Result<Vec<Vec<Detection>>> {
    let empty = Detection { object: 0, score: 0.0, bbox: [0.0; 4] };
    let decode = |heat: &[f32], boxes: &[f32], arch: &Arch| -> Result<Vec<Detection>> {
        let (rows, cols, objects) = grid(arch);
        let mut out = vec![empty; MAX_DETECTIONS];
        let maps = DetectorMaps { heat, boxes, rows, cols, objects };
        let n = implicit::detections(maps, |v| v, |v| v, DETECTION_THRESHOLD, &mut out).map_err(|e| e.to_string())?;
        out.truncate(n);
        Ok(out)
    };
    match detector {
        Detector::Float(net) => {
            let arch = net.arch();
            let s = arch.shape(arch.input());
            images
                .chunks(16)
                .map(|chunk| {
                    let x = centred(&chunk.concat(), chunk.len(), s.h, s.w, 3, &Device::Cpu)?;
                    let acts = c(net.forward(&x, false))?;
                    let item =
                        |o: usize, k: usize| c(parity::nhwc_item(&acts.tensors[usize::from(arch.outputs()[o])], k));
                    (0..chunk.len())
                        .map(|k| decode(&item(HEATMAP_OUTPUT, k)?, &item(BOX_OUTPUT, k)?, arch))
                        .collect::<Result<Vec<_>>>()
                })
                .collect::<Result<Vec<Vec<_>>>>()
                .map(|v| v.concat())
        }
        Detector::Int8 { arch, blob } => {
            let mut arena = vec![0i8; orbpose_core::model::Plan::new(arch).arena_len()];
            let model =
                ValidatedModel::new(arch, blob.bytes(), &mut arena).map_err(|e| format!("blob refused: {e}"))?;
            images
                .iter()
                .map(|image| {
                    model.run_on(&mut arena, &parity::images_to_int8(image)).map_err(|e| e.to_string())?;
                    let out = |o: usize| -> Result<Vec<f32>> {
                        let q = model.output(&arena, o).map_err(|e| e.to_string())?;
                        Ok(parity::dequantize(q, model.output_quant(o)))
                    };
                    decode(&out(HEATMAP_OUTPUT)?, &out(BOX_OUTPUT)?, arch)
                })
                .collect()
        }
    }
}

/// Intersection over union of two `[x0, y0, x1, y1]` boxes.
#[must_use]
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// VOC's all-point average precision of detections `(score, is_true)`
/// against `positives` instances.
#[must_use]
pub fn average_precision(mut scored: Vec<(f32, bool)>, positives: usize) -> f64 {
    if positives == 0 {
        return 0.0;
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut tp, mut points) = (0usize, Vec::with_capacity(scored.len()));
    for (k, &(_, t)) in scored.iter().enumerate() {
        tp += usize::from(t);
        points.push((tp as f64 / positives as f64, tp as f64 / (k + 1) as f64));
    }
    // Precision made monotone from the right, integrated over recall.
    let mut ap = 0.0;
    let mut best = 0.0f64;
    let mut prev_recall = points.last().map_or(0.0, |p| p.0);
    for &(recall, precision) in points.iter().rev() {
        ap += (prev_recall - recall) * best;
        best = best.max(precision);
        prev_recall = recall;
    }
    ap + prev_recall * best
}

/// The instances a detection is required for.
fn required(set: &GtSet, min_visible: f32) -> impl Fn(usize) -> bool + '_ {
    move |i| set.instances[i].visible_box.is_some() && set.instances[i].visible_fraction >= min_visible
}

/// AP at IoU 0.5 per class and their mean, as JSON, of `detections` (one
/// list per pair) on `set`.
#[must_use]
pub fn report(set: &GtSet, detections: &[Vec<Detection>], min_visible: f32) -> Value {
    let needed = required(set, min_visible);
    let mut per_class = Vec::new();
    let mut aps = Vec::new();
    for (k, model) in set.objects.iter().enumerate() {
        let mut scored = Vec::new();
        let mut positives = 0;
        for (pair, dets) in detections.iter().enumerate() {
            let truth: Vec<usize> = (0..set.instances.len())
                .filter(|&i| set.instances[i].pair == pair && set.instances[i].object == k)
                .collect();
            positives += truth.iter().filter(|&&i| needed(i)).count();
            let mut taken = vec![false; truth.len()];
            for d in dets.iter().filter(|d| d.object == k) {
                let best = truth
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| !taken[*j])
                    .filter_map(|(j, &i)| set.instances[i].visible_box.map(|b| (j, i, iou(&d.bbox, &b))))
                    .filter(|m| m.2 >= 0.5)
                    .max_by(|a, b| a.2.total_cmp(&b.2));
                match best {
                    Some((j, i, _)) => {
                        taken[j] = true;
                        if needed(i) {
                            scored.push((d.score, true));
                        }
                    }
                    None => scored.push((d.score, false)),
                }
            }
        }
        let ap = average_precision(scored, positives);
        aps.push(ap);
        per_class.push(json!({ "object": model.name, "instances": positives, "ap50": ap }));
    }
    let mean = aps.iter().sum::<f64>() / aps.len().max(1) as f64;
    json!({ "map50": mean, "per_object": per_class, "score_threshold_logit": DETECTION_THRESHOLD })
}

/// For every instance of `set`, the box of the best-scoring detection of
/// its class overlapping its visible box by IoU ≥ 0.5, if any.
#[must_use]
pub fn matched_boxes(set: &GtSet, detections: &[Vec<Detection>]) -> Vec<Option<[f32; 4]>> {
    set.instances
        .iter()
        .map(|inst| {
            let truth = inst.visible_box?;
            detections
                .get(inst.pair)?
                .iter()
                .filter(|d| d.object == inst.object && iou(&d.bbox, &truth) >= 0.5)
                .max_by(|a, b| a.score.total_cmp(&b.score))
                .map(|d| d.bbox)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use orbpose_core::model::implicit::decode_box;

    #[test]
    fn average_precision_by_hand() {
        // Two instances; detections true, false, true by score.
        let ap = average_precision(vec![(0.9, true), (0.8, false), (0.7, true)], 2);
        // Recall 0.5 at precision 1, recall 1 at precision 2/3.
        assert!((ap - (0.5 * 1.0 + 0.5 * 2.0 / 3.0)).abs() < 1e-9, "{ap}");
        assert_eq!(average_precision(vec![(0.5, true)], 1), 1.0);
        assert_eq!(average_precision(vec![(0.5, false)], 1), 0.0);
        assert_eq!(average_precision(Vec::new(), 0), 0.0);
        // Order matters, not the scores' values.
        let low_first = average_precision(vec![(0.1, true), (0.9, false)], 1);
        assert!((low_first - 0.5).abs() < 1e-9, "{low_first}");
    }

    #[test]
    fn iou_by_hand() {
        assert_eq!(iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 1.0, 3.0, 3.0]), 1.0 / 7.0);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 3.0, 3.0]), 0.0);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[0.0, 0.0, 1.0, 1.0]), 1.0);
    }

    #[test]
    fn giou_loss_is_zero_for_equal_boxes_and_grows_apart() {
        let d = Device::Cpu;
        let a = Tensor::new(&[[0f32, 0.0, 2.0, 2.0]], &d).unwrap();
        let same = giou_loss(&a, &a).unwrap().to_scalar::<f32>().unwrap();
        assert!(same.abs() < 1e-5, "{same}");
        // IoU 1/7, hull 9, union 7: GIoU = 1/7 − 2/9.
        let b = Tensor::new(&[[1f32, 1.0, 3.0, 3.0]], &d).unwrap();
        let got = giou_loss(&a, &b).unwrap().to_scalar::<f32>().unwrap();
        assert!((got - (1.0 - (1.0 / 7.0 - 2.0 / 9.0))).abs() < 1e-5, "{got}");
        // Disjoint boxes still have a loss above 1 that shrinks as they approach.
        let far = Tensor::new(&[[10f32, 10.0, 12.0, 12.0]], &d).unwrap();
        let near = Tensor::new(&[[3f32, 3.0, 5.0, 5.0]], &d).unwrap();
        let (lf, ln) = (giou_loss(&a, &far).unwrap(), giou_loss(&a, &near).unwrap());
        let (lf, ln) = (lf.to_scalar::<f32>().unwrap(), ln.to_scalar::<f32>().unwrap());
        assert!(lf > ln && ln > 1.0, "{lf} {ln}");
    }

    #[test]
    fn focal_loss_by_hand() {
        let d = Device::Cpu;
        // One centre (t = 1, logit 0: p = 0.5) and one negative at t = 0.5, logit 0.
        let x = Tensor::new(&[0f32, 0.0], &d).unwrap();
        let t = Tensor::new(&[1f32, 0.5], &d).unwrap();
        let got = focal_loss(&x, &t, 1).unwrap().to_scalar::<f32>().unwrap();
        let l2 = 0.5f64.ln();
        let expected = -(0.25 * l2) - (0.5f64.powi(4) * 0.25 * l2);
        assert!((f64::from(got) - expected).abs() < 1e-5, "{got} vs {expected}");
    }

    #[test]
    fn targets_peak_at_the_box_centre_cell_and_decode_back() {
        let inst = |pair, object, b: [f32; 4]| Instance {
            pair,
            object,
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation: [0.0, 0.0, 3.0],
            visible_fraction: 1.0,
            visible_box: Some(b),
        };
        let mut hidden = inst(0, 0, [0.0, 0.0, 8.0, 8.0]);
        hidden.visible_fraction = 0.05;
        let t = targets(&[inst(0, 1, [40.0, 24.0, 72.0, 56.0]), hidden], (16, 20, 2), 0.1);
        // Centre (56, 40) in cell coordinates: u = 56/8 − 0.5 = 6.5 rounds
        // to column 7, v = 40/8 − 0.5 = 4.5 to row 5. The hidden instance
        // (5 % visible) is no target.
        assert_eq!(t.centres, vec![(5 * 20 + 7, 1, [40.0, 24.0, 72.0, 56.0])]);
        assert_eq!(t.heat[16 * 20 + 5 * 20 + 7], 1.0);
        assert!(t.heat[..16 * 20].iter().all(|&v| v == 0.0), "class 0 has no target");
        let near = t.heat[16 * 20 + 5 * 20 + 8];
        assert!(near > 0.0 && near < 1.0, "{near}");
        // The box target decodes back to the truth.
        let (row, col) = (5usize, 7usize);
        let b = [6.5 - col as f32, 4.5 - row as f32, (32.0f32 / 8.0).ln(), (32.0f32 / 8.0).ln()];
        let back = decode_box(b, row, col, DETECTOR_STRIDE);
        for (a, e) in back.iter().zip([40.0, 24.0, 72.0, 56.0]) {
            assert!((a - e).abs() < 1e-4, "{back:?}");
        }
    }
}
