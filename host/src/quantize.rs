//! Post-training quantisation: calibrate activation ranges of a
//! [`FloatNet`] on sample inputs, fold batch norms, quantise weights
//! per channel (symmetric int8) and biases (int32), derive every
//! requantisation with the core's [`quantize_multiplier`], and write the
//! weights blob the core validates.
//!
//! Conventions (TFLite's): activations asymmetric int8 with a range that
//! always contains 0; sigmoid outputs at scale 1/256, zero point −128; add
//! brings both inputs to twice the larger input scale with a left shift of
//! 20.

use candle_core::Tensor;
use orbpose_core::kernels::reference::Lut;
use orbpose_core::kernels::reference::activation::LutQuant;
use orbpose_core::kernels::reference::implicit::{encoding_len, query_axis};
use orbpose_core::model::blob::{self, EntrySpec, ModelError};
use orbpose_core::model::{Arch, Op, TensorId, TensorQuant, implicit_frequency};
use orbpose_core::quant::{Requant, quantize_multiplier};
use rayon::prelude::*;

use crate::float::{Activations, FloatLayer, FloatNet};

/// How an activation range is taken from calibration samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RangeMethod {
    /// Smallest and largest value seen.
    MinMax,
    /// The given lower and upper percentiles (e.g. 0.01 and 99.99): clips
    /// rare outliers for a finer scale.
    Percentile(f32),
}

/// Quantisation of the graph input for 8-bit images: `q = pixel - 128`,
/// real value `(pixel - 128) / 255`, centred on zero. Centring matters: a
/// large common offset in the input becomes a large mean that batch norm
/// subtracts, and folding that into int8 weights costs precision.
pub const IMAGE_INPUT: TensorQuant = TensorQuant { scale: 1.0 / 255.0, zero_point: 0 };

/// Quantisation TFLite uses for sigmoid outputs.
pub const SIGMOID_OUTPUT: TensorQuant = TensorQuant { scale: 1.0 / 256.0, zero_point: -128 };

/// Left shift of the add operator (TFLite's).
pub const ADD_LEFT_SHIFT: i32 = 20;

/// Calibrated ranges: per tensor, and per layer for the values inside it
/// that the int8 kernel quantises on their own
/// ([`Activations::internals`]); and the channels that never carried a
/// value.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// `(lo, hi)` per tensor id.
    pub tensors: Vec<(f32, f32)>,
    /// `(lo, hi)` of each internal value, by layer index.
    pub internals: Vec<Vec<(f32, f32)>>,
    /// Per tensor id, per channel: exactly 0 at every position of every
    /// calibration input (a dead ReLU unit). The exporter zeroes the
    /// weights that read such a channel: they add nothing to any output on
    /// these inputs, but one large weight on a dead input sets the whole
    /// output channel's weight scale, and rounds every live weight beside
    /// it more coarsely (on the shipped VIPE pose network the Y head's
    /// scale was 5× what its live weights needed). Never the graph input's
    /// channels: those are data (an image plane, or a class plane that the
    /// calibration inputs happen not to use), not learned units. Empty:
    /// nothing is zeroed.
    pub silent: Vec<Vec<bool>>,
}

/// Errors of quantisation.
#[derive(Debug)]
pub enum QuantizeError {
    /// candle failed.
    Candle(candle_core::Error),
    /// The core refused a value (a scale, a blob).
    Model(ModelError),
    /// Inputs or parameters are inconsistent.
    Invalid(String),
}

impl std::fmt::Display for QuantizeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Candle(e) => write!(f, "candle: {e}"),
            Self::Model(e) => write!(f, "core: {e}"),
            Self::Invalid(s) => f.write_str(s),
        }
    }
}

impl std::error::Error for QuantizeError {}

impl From<candle_core::Error> for QuantizeError {
    fn from(e: candle_core::Error) -> Self {
        Self::Candle(e)
    }
}

impl From<ModelError> for QuantizeError {
    fn from(e: ModelError) -> Self {
        Self::Model(e)
    }
}

impl From<orbpose_core::KernelError> for QuantizeError {
    fn from(e: orbpose_core::KernelError) -> Self {
        Self::Model(ModelError::Kernel(e))
    }
}

type Result<T> = std::result::Result<T, QuantizeError>;

fn range_of(samples: &mut [f32], method: RangeMethod) -> (f32, f32) {
    if samples.is_empty() {
        return (0.0, 0.0);
    }
    match method {
        RangeMethod::MinMax => samples.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v))),
        RangeMethod::Percentile(p) => {
            samples.sort_by(f32::total_cmp);
            let at = |q: f32| samples[((q / 100.0) * (samples.len() - 1) as f32).round() as usize];
            (at(100.0 - p), at(p))
        }
    }
}

impl Calibration {
    /// Ranges over forward passes (eval mode) on every batch of `inputs`.
    pub fn measure(net: &FloatNet, inputs: &[Tensor], method: RangeMethod) -> Result<Self> {
        let arch = net.arch();
        let mut samples: Vec<Vec<f32>> = vec![Vec::new(); arch.tensor_count()];
        let mut internals: Vec<Vec<Vec<f32>>> = vec![Vec::new(); arch.layer_count()];
        let mut silent: Vec<Vec<bool>> = (0..arch.tensor_count())
            .map(|t| vec![t != usize::from(arch.input()); arch.shape(t as TensorId).c])
            .collect();
        for input in inputs {
            let acts: Activations = net.forward(input, false)?;
            for (s, t) in samples.iter_mut().zip(&acts.tensors) {
                s.extend(t.flatten_all()?.to_vec1::<f32>()?);
            }
            for (quiet, t) in silent.iter_mut().zip(&acts.tensors) {
                // NCHW: the largest magnitude of each channel.
                let peak = t.abs()?.transpose(0, 1)?.flatten_from(1)?.max(1)?.to_vec1::<f32>()?;
                for (q, p) in quiet.iter_mut().zip(peak) {
                    *q &= p == 0.0;
                }
            }
            for (slots, values) in internals.iter_mut().zip(&acts.internals) {
                slots.resize_with(values.len(), Vec::new);
                for (slot, v) in slots.iter_mut().zip(values) {
                    slot.extend(v.flatten_all()?.to_vec1::<f32>()?);
                }
            }
        }
        Ok(Self {
            tensors: samples.iter_mut().map(|s| range_of(s, method)).collect(),
            internals: internals.iter_mut().map(|l| l.iter_mut().map(|s| range_of(s, method)).collect()).collect(),
            silent,
        })
    }

    /// Input channels of dense layers (convolutions, fully connected) of
    /// `arch` whose weights the exporter zeroes, over all such layers.
    #[must_use]
    pub fn silent_dense_inputs(&self, arch: &Arch) -> usize {
        arch.layers()
            .iter()
            .filter(|l| matches!(l.op, Op::Conv2d { .. } | Op::TransposeConv2d { .. } | Op::FullyConnected { .. }))
            .map(|l| self.silent_channels(usize::from(l.inputs()[0])).iter().filter(|&&q| q).count())
            .sum()
    }

    /// Channels of `tensor` that were silent on every calibration input
    /// (none when [`Self::silent`] has no entry for it).
    #[must_use]
    pub fn silent_channels(&self, tensor: usize) -> &[bool] {
        self.silent.get(tensor).map_or(&[], Vec::as_slice)
    }
}

/// Asymmetric int8 quantisation of `[lo, hi]` widened to contain 0.
#[must_use]
pub fn asymmetric(lo: f32, hi: f32) -> TensorQuant {
    let (lo, hi) = (lo.min(0.0), hi.max(0.0));
    let scale = ((hi - lo) / 255.0).max(1e-8);
    let zero_point = (-128.0 - lo / scale).round().clamp(-128.0, 127.0) as i32;
    TensorQuant { scale, zero_point }
}

/// The quantisation of every tensor: the input's as given, sigmoid outputs
/// TFLite's, pools' and resizes' their input's, the rest from the
/// calibrated ranges.
#[must_use]
pub fn tensor_quant(arch: &Arch, calib: &Calibration, input: TensorQuant) -> Vec<TensorQuant> {
    let mut q: Vec<TensorQuant> = calib.tensors.iter().map(|&(lo, hi)| asymmetric(lo, hi)).collect();
    if let Some(first) = q.first_mut() {
        *first = input;
    }
    for l in arch.layers() {
        match l.op {
            Op::Sigmoid => q[usize::from(l.output)] = SIGMOID_OUTPUT,
            Op::MaxPool { .. } | Op::ResizeBilinear { .. } => q[usize::from(l.output)] = q[usize::from(l.inputs()[0])],
            _ => {}
        }
    }
    q
}

fn multiplier(real: f64) -> Result<Requant> {
    Ok(quantize_multiplier(real)?)
}

/// Folds a batch norm into per-channel scale and shift: `y = a * x + b`.
fn bn_fold(bn: Option<&candle_nn::BatchNorm>, channels: usize) -> Result<(Vec<f32>, Vec<f32>)> {
    let Some(bn) = bn else { return Ok((vec![1.0; channels], vec![0.0; channels])) };
    let mean = bn.running_mean().to_vec1::<f32>()?;
    let var = bn.running_var().to_vec1::<f32>()?;
    let (gamma, beta) = match bn.weight_and_bias() {
        Some((g, b)) => (g.to_vec1::<f32>()?, b.to_vec1::<f32>()?),
        None => (vec![1.0; channels], vec![0.0; channels]),
    };
    let eps = bn.eps() as f32;
    let a: Vec<f32> = gamma.iter().zip(&var).map(|(g, v)| g / (v + eps).sqrt()).collect();
    let b = beta.iter().zip(&mean).zip(&a).map(|((beta, m), a)| beta - m * a).collect();
    Ok((a, b))
}

/// Quantised dense parameters: OHWI int8 weights and per-channel int32
/// bias, multiplier, shift.
struct Dense {
    weights: Vec<i8>,
    bias: Vec<i32>,
    multipliers: Vec<i32>,
    shifts: Vec<i32>,
}

/// `weights` is `[out][rest]` (rest in OHWI order already), `bias` per out.
fn quantize_dense(weights: &[Vec<f32>], bias: &[f32], in_q: TensorQuant, out_q: TensorQuant) -> Result<Dense> {
    let mut d = Dense { weights: Vec::new(), bias: Vec::new(), multipliers: Vec::new(), shifts: Vec::new() };
    for (row, &b) in weights.iter().zip(bias) {
        let max = row.iter().fold(0f32, |m, v| m.max(v.abs()));
        let ws = if max > 0.0 { max / 127.0 } else { 1.0 };
        d.weights.extend(row.iter().map(|v| (v / ws).round().clamp(-127.0, 127.0) as i8));
        let acc_scale = f64::from(in_q.scale) * f64::from(ws);
        d.bias.push((f64::from(b) / acc_scale).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32);
        let r = multiplier(acc_scale / f64::from(out_q.scale))?;
        d.multipliers.push(r.multiplier());
        d.shifts.push(r.shift());
    }
    Ok(d)
}

/// Rows `[out][k][k][in]` of an OIHW (conv) or IOHW (transposed conv)
/// weight, BN-folded.
fn ohwi_rows(weight: &Tensor, transposed: bool, fold: &[f32]) -> Result<Vec<Vec<f32>>> {
    let w = if transposed { weight.permute((1, 2, 3, 0))? } else { weight.permute((0, 2, 3, 1))? };
    let rows = w.contiguous()?.flatten_from(1)?.to_vec2::<f32>()?;
    Ok(rows.into_iter().zip(fold).map(|(r, &a)| r.into_iter().map(|v| v * a).collect()).collect())
}

/// `rows` (`[out][rest]`, the input channel innermost in `rest`, as in
/// OHWI and NHWC-flattened rows) with every weight on a `silent` input
/// channel set to 0 ([`Calibration::silent`]). No silent channels, or a
/// mask of another length: `rows` unchanged.
fn without_silent_inputs(mut rows: Vec<Vec<f32>>, silent: &[bool]) -> Vec<Vec<f32>> {
    if !silent.contains(&true) || rows.iter().any(|r| r.len() % silent.len() != 0) {
        return rows;
    }
    for row in &mut rows {
        for (w, &quiet) in row.iter_mut().zip(silent.iter().cycle()) {
            if quiet {
                *w = 0.0;
            }
        }
    }
    rows
}

/// The int8 blob of `net` under `calib`, with `input` the graph input's
/// quantisation.
pub fn export(net: &FloatNet, calib: &Calibration, input: TensorQuant) -> Result<Vec<u8>> {
    export_shifted(net, calib, input, &[])
}

/// [`export`] with `shifts[i][c]` (real units) subtracted from output
/// channel `c`'s bias of dense layer `i`; a missing or empty entry shifts
/// nothing.
fn export_shifted(net: &FloatNet, calib: &Calibration, input: TensorQuant, shifts: &[Vec<f32>]) -> Result<Vec<u8>> {
    let arch = net.arch();
    if calib.tensors.len() != arch.tensor_count() {
        return Err(QuantizeError::Invalid("calibration is for another description".into()));
    }
    let q = tensor_quant(arch, calib, input);
    // Per layer, the entries in blob order, as bytes.
    let mut entries: Vec<Vec<u8>> = Vec::new();
    let push_i32 =
        |entries: &mut Vec<Vec<u8>>, v: &[i32]| entries.push(v.iter().flat_map(|x| x.to_le_bytes()).collect());
    entries.push(q.iter().flat_map(|t| t.scale.to_le_bytes()).collect());
    push_i32(&mut entries, &q.iter().map(|t| t.zero_point).collect::<Vec<_>>());
    for (i, l) in arch.layers().iter().enumerate() {
        let x_id = usize::from(l.inputs()[0]);
        let y_id = usize::from(l.output);
        let (in_q, out_q) = (q[x_id], q[y_id]);
        let layer = net.layer(i).ok_or_else(|| QuantizeError::Invalid(format!("layer {i} missing")))?;
        let shift = shifts.get(i).map_or(&[][..], Vec::as_slice);
        let shifted = |bias: Vec<f32>| -> Vec<f32> {
            bias.iter().enumerate().map(|(c, b)| b - shift.get(c).copied().unwrap_or(0.0)).collect()
        };
        let dense = match (l.op, layer) {
            (Op::Conv2d { .. }, FloatLayer::Conv { weight, bias, bn })
            | (Op::TransposeConv2d { .. }, FloatLayer::TransposeConv { weight, bias, bn }) => {
                let channels = bias.dim(0)?;
                let (a, b) = bn_fold(bn.as_ref(), channels)?;
                let rows = ohwi_rows(weight, matches!(l.op, Op::TransposeConv2d { .. }), &a)?;
                let folded_bias: Vec<f32> =
                    bias.to_vec1::<f32>()?.iter().zip(&a).zip(&b).map(|((c, a), b)| c * a + b).collect();
                let rows = without_silent_inputs(rows, calib.silent_channels(x_id));
                Some(quantize_dense(&rows, &shifted(folded_bias), in_q, out_q)?)
            }
            (Op::FullyConnected { .. }, FloatLayer::FullyConnected { weight, bias }) => {
                let rows = without_silent_inputs(weight.to_vec2::<f32>()?, calib.silent_channels(x_id));
                Some(quantize_dense(&rows, &shifted(bias.to_vec1::<f32>()?), in_q, out_q)?)
            }
            _ => None,
        };
        if let Some(d) = dense {
            entries.push(d.weights.iter().map(|&w| w as u8).collect());
            push_i32(&mut entries, &d.bias);
            push_i32(&mut entries, &d.multipliers);
            push_i32(&mut entries, &d.shifts);
            continue;
        }
        match (l.op, layer) {
            (Op::Eca { .. }, FloatLayer::Eca { weight, bias }) => {
                let w = weight.flatten_all()?.to_vec1::<f32>()?;
                let b = bias.to_vec1::<f32>()?.first().copied().unwrap_or(0.0);
                let max = w.iter().fold(0f32, |m, v| m.max(v.abs()));
                let ws = if max > 0.0 { max / 127.0 } else { 1.0 };
                let conv_q = internal(calib, i, 0)?;
                let acc_scale = f64::from(in_q.scale) * f64::from(ws);
                let conv = multiplier(acc_scale / f64::from(conv_q.scale))?;
                let scale =
                    multiplier(f64::from(in_q.scale) * f64::from(SIGMOID_OUTPUT.scale) / f64::from(out_q.scale))?;
                let table = sigmoid_table(conv_q)?;
                entries.push(w.iter().map(|v| (v / ws).round().clamp(-127.0, 127.0) as i8 as u8).collect());
                let bias_q = (f64::from(b) / acc_scale).round() as i32;
                push_i32(
                    &mut entries,
                    &[
                        bias_q,
                        conv.multiplier(),
                        conv.shift(),
                        conv_q.zero_point,
                        scale.multiplier(),
                        scale.shift(),
                        SIGMOID_OUTPUT.zero_point,
                        0,
                    ],
                );
                entries.push(table);
            }
            (Op::Add { .. }, _) => {
                let b_q = q[usize::from(l.inputs()[1])];
                let twice_max = 2.0 * f64::from(in_q.scale.max(b_q.scale));
                let r1 = multiplier(f64::from(in_q.scale) / twice_max)?;
                let r2 = multiplier(f64::from(b_q.scale) / twice_max)?;
                let ro = multiplier(twice_max / (f64::from(1u32 << ADD_LEFT_SHIFT) * f64::from(out_q.scale)))?;
                push_i32(
                    &mut entries,
                    &[
                        r1.multiplier(),
                        r1.shift(),
                        r2.multiplier(),
                        r2.shift(),
                        ADD_LEFT_SHIFT,
                        ro.multiplier(),
                        ro.shift(),
                        0,
                    ],
                );
            }
            (Op::Concat, _) => {
                let mut p = Vec::new();
                for &t in l.inputs() {
                    let r = multiplier(f64::from(q[usize::from(t)].scale) / f64::from(out_q.scale))?;
                    p.extend([r.multiplier(), r.shift()]);
                }
                push_i32(&mut entries, &p);
            }
            (Op::MaxPool { .. } | Op::ResizeBilinear { .. }, _) => {}
            (
                Op::Scse { .. },
                FloatLayer::Scse { squeeze, squeeze_bias, excite, excite_bias, spatial, spatial_bias },
            ) => {
                entries.extend(scse_entries(
                    [squeeze, squeeze_bias, excite, excite_bias, spatial, spatial_bias],
                    |k| internal(calib, i, k),
                    in_q,
                    out_q,
                )?);
            }
            (Op::ImplicitQuery { factor, frequencies }, _) => {
                let (x, y) = (arch.shape(l.inputs()[0]), arch.shape(l.output));
                let f = usize::from(factor);
                let freqs: Vec<f32> = (0..frequencies).map(implicit_frequency).collect();
                let e = encoding_len(freqs.len());
                let r = multiplier(f64::from(in_q.scale) / f64::from(out_q.scale))?;
                let mut params = vec![r.multiplier(), r.shift()];
                let mut tables = Vec::new();
                for len in [x.h, x.w] {
                    let (mut index, mut codes) = (vec![0i32; 2 * len * f], vec![0i8; 2 * len * f * e]);
                    query_axis(len, f, &freqs, out_q.scale, out_q.zero_point, &mut index, &mut codes)?;
                    params.extend(index);
                    tables.push(codes.iter().map(|&v| v as u8).collect::<Vec<u8>>());
                }
                debug_assert_eq!(params.len(), 2 + 2 * y.h + 2 * y.w);
                push_i32(&mut entries, &params);
                entries.extend(tables);
            }
            (Op::Sigmoid, _) => {
                // The output is always SIGMOID_OUTPUT (tensor_quant).
                entries.push(sigmoid_table(in_q)?);
            }
            _ => return Err(QuantizeError::Invalid(format!("layer {i}: parameters do not match the operator"))),
        }
    }
    let mut out = vec![0u8; blob::blob_len(arch)];
    let mut next = entries.into_iter();
    blob::write_blob(
        arch,
        |_: &EntrySpec, bytes: &mut [u8]| {
            let data = next.next().ok_or(ModelError::Table)?;
            if data.len() != bytes.len() {
                return Err(ModelError::Table);
            }
            bytes.copy_from_slice(&data);
            Ok(())
        },
        &mut out,
    )?;
    Ok(out)
}

/// Empirical bias correction (Nagel et al., "Data-Free Quantization
/// Through Weight Equalization and Bias Correction", ICCV 2019, §4.2, its
/// empirical form): rounding weights and activations shifts the mean of
/// a layer's output, and the shifts add up along the network (the pose
/// heads' position drifts by centimetres). Layer by layer in graph order,
/// each dense layer's per-channel mean of `int8 − float` on the inputs is
/// measured with the layers before it already corrected, and subtracted
/// from its bias. Behind a fused ReLU only elements where both outputs are
/// active count, where the output's shift is the pre-activation's.
///
/// `pixels`: `n` 8-bit NHWC inputs (the graph input quantised as
/// [`IMAGE_INPUT`]). Returns the blob and the shifts, by layer index.
pub fn export_bias_corrected(
    net: &FloatNet,
    calib: &Calibration,
    pixels: &[u8],
    n: usize,
) -> Result<(Vec<u8>, Vec<Vec<f32>>)> {
    use orbpose_core::model::{Fused, Plan, ValidatedModel};
    let arch = net.arch();
    let s = arch.shape(arch.input());
    let item = s.h * s.w * s.c;
    if n == 0 || pixels.len() != n * item {
        return Err(QuantizeError::Invalid(format!("{} pixels for {n} inputs of {item}", pixels.len())));
    }
    let x = crate::parity::images_to_nchw(pixels, n, s.h, s.w, s.c, &candle_core::Device::Cpu)?;
    let reference = net.forward(&x, false)?;
    let inputs: Vec<Vec<i8>> = pixels.chunks_exact(item).map(crate::parity::images_to_int8).collect();
    let mut shifts: Vec<Vec<f32>> = vec![Vec::new(); arch.layer_count()];
    let arena_len = Plan::new(arch).arena_len();
    let mut arena = vec![0i8; arena_len];
    for (i, l) in arch.layers().iter().enumerate() {
        let relu = match l.op {
            Op::Conv2d { fused, .. } | Op::TransposeConv2d { fused, .. } | Op::FullyConnected { fused } => {
                fused == Fused::Relu
            }
            _ => continue,
        };
        let blob = export_shifted(net, calib, IMAGE_INPUT, &shifts)?;
        let model = ValidatedModel::new(arch, &blob, &mut arena)?;
        let quant = model.quant(l.output);
        let channels = arch.shape(l.output).c;
        let (mut sum, mut count) = (vec![0f64; channels], vec![0u64; channels]);
        let float = &reference.tensors[usize::from(l.output)];
        // The int8 outputs on every input, one arena per worker; summed
        // below in the inputs' order, so the shifts do not depend on the
        // number of cores.
        let outputs: Vec<Vec<i8>> = inputs
            .par_iter()
            .map_init(
                || vec![0i8; arena_len],
                |arena, input| -> Result<Vec<i8>> {
                    model.input_mut(arena)?.copy_from_slice(input);
                    let mut out = Vec::new();
                    model.run_observed(arena, |j, o| {
                        if j == i {
                            out = o.to_vec();
                        }
                    })?;
                    Ok(out)
                },
            )
            .collect::<Result<_>>()?;
        for (k, out) in outputs.iter().enumerate() {
            let f = crate::parity::nhwc_item(float, k)?;
            for (e, (&q, &f)) in out.iter().zip(&f).enumerate() {
                if relu && (i32::from(q) <= quant.zero_point || f <= 0.0) {
                    continue;
                }
                sum[e % channels] += f64::from(quant.dequantize(q) - f);
                count[e % channels] += 1;
            }
        }
        shifts[i] = sum.iter().zip(&count).map(|(&s, &c)| if c > 0 { (s / c as f64) as f32 } else { 0.0 }).collect();
    }
    Ok((export_shifted(net, calib, IMAGE_INPUT, &shifts)?, shifts))
}

/// The calibrated quantisation of internal value `k` of layer `i`.
fn internal(calib: &Calibration, i: usize, k: usize) -> Result<TensorQuant> {
    let (lo, hi) = calib
        .internals
        .get(i)
        .and_then(|v| v.get(k))
        .copied()
        .ok_or_else(|| QuantizeError::Invalid(format!("no range for internal value {k} of layer {i}")))?;
    Ok(asymmetric(lo, hi))
}

fn sigmoid_table(from: TensorQuant) -> Result<Vec<u8>> {
    let table = Lut::sigmoid(&LutQuant {
        input_scale: f64::from(from.scale),
        input_zero_point: from.zero_point,
        output_scale: f64::from(SIGMOID_OUTPUT.scale),
        output_zero_point: SIGMOID_OUTPUT.zero_point,
    })?;
    Ok(table.table().iter().map(|&v| v as u8).collect())
}

/// The three entries of an scSE layer (see [`blob::expected_entries`]):
/// weights, params, tables, from its float parameters `[squeeze, its bias,
/// excite, its bias, spatial, its bias]` and the quantisation of its
/// internal values.
fn scse_entries(
    float: [&Tensor; 6],
    internal: impl Fn(usize) -> Result<TensorQuant>,
    in_q: TensorQuant,
    out_q: TensorQuant,
) -> Result<[Vec<u8>; 3]> {
    use crate::float::scse::{CHANNEL_LOGITS, CHANNEL_PRODUCT, SPATIAL_LOGITS, SPATIAL_PRODUCT, SQUEEZED};
    let [squeeze, squeeze_bias, excite, excite_bias, spatial, spatial_bias] = float;
    let (squeezed, channel_logits) = (internal(SQUEEZED)?, internal(CHANNEL_LOGITS)?);
    let (channel_product, spatial_logits, spatial_product) =
        (internal(CHANNEL_PRODUCT)?, internal(SPATIAL_LOGITS)?, internal(SPATIAL_PRODUCT)?);
    let layers = [
        quantize_dense(&squeeze.to_vec2::<f32>()?, &squeeze_bias.to_vec1::<f32>()?, in_q, squeezed)?,
        quantize_dense(&excite.to_vec2::<f32>()?, &excite_bias.to_vec1::<f32>()?, squeezed, channel_logits)?,
        quantize_dense(&spatial.to_vec2::<f32>()?, &spatial_bias.to_vec1::<f32>()?, in_q, spatial_logits)?,
    ];
    let mut weights = Vec::new();
    let mut params = Vec::new();
    for d in &layers {
        weights.extend(d.weights.iter().map(|&w| w as u8));
        params.extend(d.bias.iter().chain(&d.multipliers).chain(&d.shifts));
    }
    let product =
        |to: TensorQuant| multiplier(f64::from(in_q.scale) * f64::from(SIGMOID_OUTPUT.scale) / f64::from(to.scale));
    let (channel, spatial) = (product(channel_product)?, product(spatial_product)?);
    let twice_max = 2.0 * f64::from(channel_product.scale.max(spatial_product.scale));
    let a1 = multiplier(f64::from(channel_product.scale) / twice_max)?;
    let a2 = multiplier(f64::from(spatial_product.scale) / twice_max)?;
    let ao = multiplier(twice_max / (f64::from(1u32 << ADD_LEFT_SHIFT) * f64::from(out_q.scale)))?;
    let scalars = [
        squeezed.zero_point,
        channel_logits.zero_point,
        SIGMOID_OUTPUT.zero_point,
        channel.multiplier(),
        channel.shift(),
        channel_product.zero_point,
        spatial_logits.zero_point,
        SIGMOID_OUTPUT.zero_point,
        spatial.multiplier(),
        spatial.shift(),
        spatial_product.zero_point,
        a1.multiplier(),
        a1.shift(),
        a2.multiplier(),
        a2.shift(),
        ADD_LEFT_SHIFT,
        ao.multiplier(),
        ao.shift(),
        0,
        0,
    ];
    debug_assert_eq!(scalars.len(), blob::SCSE_SCALARS);
    params.extend(scalars);
    let mut tables = sigmoid_table(channel_logits)?;
    tables.extend(sigmoid_table(spatial_logits)?);
    Ok([weights, params.iter().flat_map(|v| v.to_le_bytes()).collect(), tables])
}

/// Options of [`export_seeded`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeededExport {
    /// Seed of the He-initialised weights (and, plus one, of the images).
    pub seed: u64,
    /// Calibration images.
    pub images: usize,
    /// Training passes over the images whose running statistics (momentum
    /// 0.1) settle the batch norms: 40 leave 1.5 % of the initial ones in,
    /// and the parity tolerances were set on networks settled so. Computed
    /// in one pass ([`FloatNet::settle_batch_norm`]).
    pub bn_passes: i32,
    /// How ranges are taken.
    pub method: RangeMethod,
}

impl Default for SeededExport {
    fn default() -> Self {
        Self { seed: 7, images: 8, bn_passes: 40, method: RangeMethod::Percentile(99.99) }
    }
}

/// A float network for `arch` with seeded random weights, batch-norm
/// statistics settled and ranges calibrated on synthetic images, and its
/// int8 blob: the stand-in for trained weights in parity checks and budget
/// reports.
///
/// The batch norms hold the statistics `bn_passes` training passes over
/// the images leave, computed in one pass ([`FloatNet::settle_batch_norm`]):
/// 40 passes run were 18 of the 19 s a `quantize --init-seed` of the fusion
/// network took.
///
/// # Errors
/// candle's or the exporter's.
pub fn export_seeded(arch: &Arch, opts: &SeededExport) -> Result<(FloatNet, Vec<u8>)> {
    let device = candle_core::Device::Cpu;
    let varmap = candle_nn::VarMap::new();
    let net = FloatNet::new(arch, &varmap, opts.seed, &device)?;
    let s = arch.shape(arch.input());
    let pixels = crate::parity::synthetic_images(opts.images, s.h, s.w, s.c, opts.seed + 1);
    let x = crate::parity::images_to_nchw(&pixels, opts.images, s.h, s.w, s.c, &device)?;
    net.settle_batch_norm(&varmap, &x, opts.bn_passes)?;
    let calib = Calibration::measure(&net, &[x], opts.method)?;
    let blob = export(&net, &calib, IMAGE_INPUT)?;
    Ok((net, blob))
}
