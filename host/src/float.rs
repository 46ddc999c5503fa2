//! The float models, built with candle from the same [`Arch`] descriptions
//! the int8 core runs. Batch norm is kept as its own layer (trained, then
//! folded by the quantiser); activations are NCHW here, NHWC in the core,
//! and the fully connected layers flatten in NHWC order so that weights need
//! no reordering on export.

pub mod conv;

use candle_core::{DType, Device, Module, ModuleT, Result, Tensor, Var};
use candle_nn::{BatchNorm, BatchNormConfig, VarBuilder, VarMap};
use orbpose_core::model::{Arch, Fused, Op};
use rand_core::{Rng, SeedableRng};

/// One layer's float parameters.
#[derive(Debug, Clone)]
pub enum FloatLayer {
    /// Convolution: weight OIHW, bias, optional batch norm.
    Conv {
        /// `[out, in, k, k]`.
        weight: Tensor,
        /// `[out]`.
        bias: Tensor,
        /// Batch norm after the convolution.
        bn: Option<BatchNorm>,
    },
    /// Transposed convolution: weight `[in, out, k, k]` (candle's layout).
    TransposeConv {
        /// `[in, out, k, k]`.
        weight: Tensor,
        /// `[out]`.
        bias: Tensor,
        /// Batch norm after it.
        bn: Option<BatchNorm>,
    },
    /// Fully connected: weight `[out, depth]` over the NHWC-flattened input.
    FullyConnected {
        /// `[out, depth]`.
        weight: Tensor,
        /// `[out]`.
        bias: Tensor,
    },
    /// ECA: the channel convolution's `[1, 1, k]` weight and `[1]` bias.
    Eca {
        /// `[1, 1, k]`.
        weight: Tensor,
        /// `[1]`.
        bias: Tensor,
    },
    /// scSE: the squeeze `[r, c]` and excite `[c, r]` fully connected
    /// layers and the spatial 1×1 convolution `[1, c]`, with biases.
    Scse {
        /// `[r, c]`.
        squeeze: Tensor,
        /// `[r]`.
        squeeze_bias: Tensor,
        /// `[c, r]`.
        excite: Tensor,
        /// `[c]`.
        excite_bias: Tensor,
        /// `[1, c]`.
        spatial: Tensor,
        /// `[1]`.
        spatial_bias: Tensor,
    },
    /// No parameters (add, concat, sigmoid, max pool, resize, implicit
    /// query).
    None,
}

/// A float network for one description.
#[derive(Debug, Clone)]
pub struct FloatNet {
    arch: Arch,
    layers: Vec<FloatLayer>,
}

/// Every tensor of one forward pass (NCHW, by tensor id), plus the
/// intermediate values inside a layer that the int8 kernel quantises on
/// their own (by layer index).
#[derive(Debug, Clone)]
pub struct Activations {
    /// Tensor `t` of the description is `tensors[t]`.
    pub tensors: Vec<Tensor>,
    /// `internals[i]` for layer `i`: ECA, `[channel logits]`; scSE,
    /// `[squeezed, channel logits, channel product, spatial logits,
    /// spatial product]`; empty for the other operators.
    pub internals: Vec<Vec<Tensor>>,
}

/// Index of the scSE internals in [`Activations::internals`].
pub mod scse {
    /// After the squeeze FC and its ReLU, `[n, r]`.
    pub const SQUEEZED: usize = 0;
    /// The excite FC's output, before the sigmoid, `[n, c]`.
    pub const CHANNEL_LOGITS: usize = 1;
    /// Input × channel gate.
    pub const CHANNEL_PRODUCT: usize = 2;
    /// The spatial 1×1 convolution's output, before the sigmoid.
    pub const SPATIAL_LOGITS: usize = 3;
    /// Input × spatial gate.
    pub const SPATIAL_PRODUCT: usize = 4;
}

/// Bilinear interpolation matrix `[len·factor, len]` of one axis, half-pixel
/// centres, edges clamped (TFLite `RESIZE_BILINEAR`, `half_pixel_centers`).
fn bilinear_matrix(len: usize, factor: usize, device: &Device) -> Result<Tensor> {
    let out = len * factor;
    let mut m = vec![0f32; out * len];
    for i in 0..out {
        let p = ((i as f64 + 0.5) / factor as f64 - 0.5).max(0.0);
        let lo = p.floor();
        let frac = (p - lo) as f32;
        let (a, b) = ((lo as usize).min(len - 1), (lo as usize + 1).min(len - 1));
        m[i * len + a] += 1.0 - frac;
        m[i * len + b] += frac;
    }
    Tensor::from_vec(m, (out, len), device)
}

/// One axis of an implicit query: for each of the two neighbours, the input
/// indices `[len·factor]` and the offset codes `[E, len·factor]`
/// (`δ, sin ω_kδ, cos ω_kδ`), from the core's geometry.
fn query_axis(len: usize, factor: usize, frequencies: u8, device: &Device) -> Result<[(Tensor, Tensor); 2]> {
    use orbpose_core::kernels::reference::implicit::{encoding_len, neighbours};
    let out = len * factor;
    let e = encoding_len(usize::from(frequencies));
    let mut index = [vec![0u32; out], vec![0u32; out]];
    let mut codes = [vec![0f32; e * out], vec![0f32; e * out]];
    for i in 0..out {
        for (a, (n, delta)) in neighbours(i, factor, len).into_iter().enumerate() {
            index[a][i] = n as u32;
            codes[a][i] = delta as f32;
            for k in 0..frequencies {
                let arg = f64::from(orbpose_core::model::implicit_frequency(k)) * delta;
                codes[a][(1 + 2 * usize::from(k)) * out + i] = arg.sin() as f32;
                codes[a][(2 + 2 * usize::from(k)) * out + i] = arg.cos() as f32;
            }
        }
    }
    let [i0, i1] = index;
    let [c0, c1] = codes;
    Ok([
        (Tensor::from_vec(i0, out, device)?, Tensor::from_vec(c0, (e, out), device)?),
        (Tensor::from_vec(i1, out, device)?, Tensor::from_vec(c1, (e, out), device)?),
    ])
}

/// Standard normal samples from a seeded PCG (Box–Muller).
fn normal(rng: &mut rand_pcg::Pcg64, n: usize, std: f32) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let u1 = ((rng.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
            let u2 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32 * std
        })
        .collect()
}

fn bn_config() -> BatchNormConfig {
    BatchNormConfig { eps: 1e-5, remove_mean: true, affine: true, momentum: 0.1 }
}

/// A batch norm's input statistics, per channel (f64).
struct Moments {
    mean: Tensor,
    /// Population variance.
    var: Tensor,
    /// Values per channel.
    count: usize,
}

/// Sets layer `i`'s batch-norm running mean and variance in `varmap` to
/// `update(old mean, old variance)`.
fn set_running_statistics(
    varmap: &VarMap,
    i: usize,
    update: impl FnOnce(&Tensor, &Tensor) -> Result<(Tensor, Tensor)>,
) -> Result<()> {
    let vars = varmap.data().lock().map_err(|_| candle_core::Error::Msg("var map poisoned".into()))?;
    let slot = |name: &str| {
        let key = format!("l{i}.bn.{name}");
        vars.get(&key).ok_or_else(|| candle_core::Error::Msg(format!("no variable `{key}`")))
    };
    let (mean_slot, var_slot) = (slot("running_mean")?, slot("running_var")?);
    let (mean, var) = update(mean_slot.as_tensor(), var_slot.as_tensor())?;
    mean_slot.set(&mean.to_dtype(mean_slot.dtype())?)?;
    var_slot.set(&var.to_dtype(var_slot.dtype())?)
}

fn relu_if(x: Tensor, fused: Fused) -> Result<Tensor> {
    match fused {
        Fused::Relu => x.relu(),
        Fused::None => Ok(x),
    }
}

fn add_channel_bias(x: &Tensor, bias: &Tensor) -> Result<Tensor> {
    x.broadcast_add(&bias.reshape((1, bias.dim(0)?, 1, 1))?)
}

impl FloatNet {
    /// A network for `arch` with He-initialised weights from `seed`, its
    /// trainable variables registered in `varmap` (names `l{i}.weight`,
    /// `l{i}.bias`, `l{i}.bn.*`).
    pub fn new(arch: &Arch, varmap: &VarMap, seed: u64, device: &Device) -> Result<Self> {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let vb = VarBuilder::from_varmap(varmap, DType::F32, device);
        let register = |name: String, v: Var| -> Result<Tensor> {
            let t = v.as_tensor().clone();
            varmap.data().lock().map_err(|_| candle_core::Error::Msg("var map poisoned".into()))?.insert(name, v);
            Ok(t)
        };
        let mut var = |name: String, shape: &[usize], std: f32| -> Result<Tensor> {
            let n = shape.iter().product();
            register(name, Var::from_tensor(&Tensor::from_vec(normal(&mut rng, n, std), shape, device)?)?)
        };
        let zeros = |name: String, n: usize| -> Result<Tensor> {
            register(name, Var::from_tensor(&Tensor::zeros(n, DType::F32, device)?)?)
        };
        let bn = |i: usize, c: usize, on: bool| -> Result<Option<BatchNorm>> {
            if on { Ok(Some(candle_nn::batch_norm(c, bn_config(), vb.pp(format!("l{i}.bn")))?)) } else { Ok(None) }
        };
        let mut layers = Vec::new();
        for (i, l) in arch.layers().iter().enumerate() {
            let x = arch.shape(l.inputs()[0]);
            let y = arch.shape(l.output);
            let layer = match l.op {
                Op::Conv2d { kernel, batch_norm, .. } => {
                    let k = usize::from(kernel);
                    let fan_in = (k * k * x.c) as f32;
                    let weight = var(format!("l{i}.weight"), &[y.c, x.c, k, k], (2.0 / fan_in).sqrt())?;
                    FloatLayer::Conv { weight, bias: zeros(format!("l{i}.bias"), y.c)?, bn: bn(i, y.c, batch_norm)? }
                }
                Op::TransposeConv2d { kernel, stride, batch_norm, .. } => {
                    let k = usize::from(kernel);
                    // Each output sees about (k / stride)^2 taps of every input channel.
                    let taps = (k * k).div_ceil(usize::from(stride) * usize::from(stride)).max(1);
                    let weight = var(format!("l{i}.weight"), &[x.c, y.c, k, k], (2.0 / (taps * x.c) as f32).sqrt())?;
                    let (bias, bn) = (zeros(format!("l{i}.bias"), y.c)?, bn(i, y.c, batch_norm)?);
                    FloatLayer::TransposeConv { weight, bias, bn }
                }
                Op::FullyConnected { .. } => {
                    let depth = x.h * x.w * x.c;
                    let weight = var(format!("l{i}.weight"), &[y.c, depth], (2.0 / depth as f32).sqrt())?;
                    FloatLayer::FullyConnected { weight, bias: zeros(format!("l{i}.bias"), y.c)? }
                }
                Op::Eca { kernel } => {
                    let k = usize::from(kernel);
                    let weight = var(format!("l{i}.weight"), &[1, 1, k], (1.0 / k as f32).sqrt())?;
                    let bias = var(format!("l{i}.bias"), &[1], 0.1)?;
                    FloatLayer::Eca { weight, bias }
                }
                Op::Scse { reduction } => {
                    let (c, r) = (y.c, y.c / usize::from(reduction).max(1));
                    FloatLayer::Scse {
                        squeeze: var(format!("l{i}.squeeze.weight"), &[r, c], (2.0 / c as f32).sqrt())?,
                        squeeze_bias: zeros(format!("l{i}.squeeze.bias"), r)?,
                        excite: var(format!("l{i}.excite.weight"), &[c, r], (1.0 / r as f32).sqrt())?,
                        excite_bias: zeros(format!("l{i}.excite.bias"), c)?,
                        spatial: var(format!("l{i}.spatial.weight"), &[1, c], (1.0 / c as f32).sqrt())?,
                        spatial_bias: zeros(format!("l{i}.spatial.bias"), 1)?,
                    }
                }
                Op::Add { .. }
                | Op::Concat
                | Op::Sigmoid
                | Op::MaxPool { .. }
                | Op::ImplicitQuery { .. }
                | Op::ResizeBilinear { .. } => FloatLayer::None,
            };
            layers.push(layer);
        }
        Ok(Self { arch: *arch, layers })
    }

    /// Saves the network to `path` (safetensors). Every variable is in
    /// `varmap`, the batch norms' running statistics included: candle's
    /// batch norm keeps the map's variables and updates them in place.
    pub fn save(&self, varmap: &VarMap, path: &std::path::Path) -> Result<()> {
        varmap.save(path)
    }

    /// A network for `arch` with the variables of a checkpoint written by
    /// [`Self::save`]; the returned map holds them (to resume training).
    pub fn load(arch: &Arch, path: &std::path::Path, device: &Device) -> Result<(Self, VarMap)> {
        let mut varmap = VarMap::new();
        let net = Self::new(arch, &varmap, 0, device)?;
        varmap.load(path)?;
        Ok((net, varmap))
    }

    /// The description.
    #[must_use]
    pub fn arch(&self) -> &Arch {
        &self.arch
    }

    /// The parameters of layer `i`.
    #[must_use]
    pub fn layer(&self, i: usize) -> Option<&FloatLayer> {
        self.layers.get(i)
    }

    /// One forward pass on `input` (NCHW); `train` selects batch statistics
    /// (and updates the running ones) in the batch norms.
    pub fn forward(&self, input: &Tensor, train: bool) -> Result<Activations> {
        self.forward_recording(input, train, None)
    }

    /// Sets every batch norm's running mean and variance to the mean and
    /// (population) variance of its input over all of `batches` (NCHW
    /// network inputs), the network run as in training, on batch
    /// statistics: "precise BN" (Wu & Johnson, "Rethinking 'Batch' in
    /// BatchNorm", 2021). Training's running averages (momentum 0.1) weigh
    /// mostly the last few dozen batches, 8 pairs each here; when those
    /// happen to be unlike the rest (a run of dark-scene pairs seen by the
    /// visible-only network) the network is wrong at inference though right
    /// in training. Returns the pairs averaged over; the weights are not
    /// changed.
    ///
    /// # Errors
    /// A forward pass fails, or `varmap` lacks a batch norm's statistics.
    pub fn precise_batch_norm(
        &self,
        varmap: &VarMap,
        batches: impl IntoIterator<Item = Result<Tensor>>,
    ) -> Result<usize> {
        let (moments, pairs) = self.batch_norm_moments(batches)?;
        for (i, m) in moments.into_iter().enumerate() {
            let Some(Moments { mean, var, .. }) = m else { continue };
            set_running_statistics(varmap, i, |_, _| Ok((mean, var)))?;
        }
        Ok(pairs)
    }

    /// Sets every batch norm's running mean and variance to what `passes`
    /// training passes over the one batch `x` leave them at (momentum 0.1,
    /// the unbiased variance, as candle's batch norm updates them). The
    /// network normalises on batch statistics in training, so every pass
    /// over the same batch sees the same statistics `s`, and `passes`
    /// updates `r ← 0.9·r + 0.1·s` come to `0.9^passes·r + (1 − 0.9^passes)·s`:
    /// one pass instead of `passes`. The weights are not changed.
    ///
    /// # Errors
    /// A forward pass fails, or `varmap` lacks a batch norm's statistics.
    pub fn settle_batch_norm(&self, varmap: &VarMap, x: &Tensor, passes: i32) -> Result<()> {
        if passes < 1 {
            return Ok(());
        }
        // Measuring is itself the first training pass (it updates the
        // running statistics once); the other `passes − 1` are the blend.
        let (moments, _) = self.batch_norm_moments([Ok(x.clone())])?;
        let keep = (1.0 - bn_config().momentum).powi(passes - 1);
        for (i, m) in moments.into_iter().enumerate() {
            let Some(Moments { mean, var, count }) = m else { continue };
            let unbiased = (var * (count as f64 / (count as f64 - 1.0)))?;
            let blend = |old: &Tensor, new: &Tensor| (old.to_dtype(DType::F64)? * keep)? + (new * (1.0 - keep))?;
            set_running_statistics(varmap, i, |m, v| Ok((blend(m, &mean)?, blend(v, &unbiased)?)))?;
        }
        Ok(())
    }

    /// Per layer with a batch norm: the moments of its input over all of
    /// `batches`, the network run on batch statistics as in training; and
    /// the number of pairs.
    fn batch_norm_moments(
        &self,
        batches: impl IntoIterator<Item = Result<Tensor>>,
    ) -> Result<(Vec<Option<Moments>>, usize)> {
        // Per layer: sum and sum of squares per channel (f64), and the count.
        let mut sums: Vec<Option<(Tensor, Tensor, usize)>> = vec![None; self.layers.len()];
        let mut pairs = 0;
        for x in batches {
            let x = x?;
            pairs += x.dim(0)?;
            let mut inputs = Vec::new();
            self.forward_recording(&x, true, Some(&mut inputs))?;
            for (i, y) in inputs {
                let (n, c, h, w) = y.dims4()?;
                // Detached: the sums must not keep every batch's graph alive.
                let y = y.detach().to_dtype(DType::F64)?.permute((1, 0, 2, 3))?.reshape((c, n * h * w))?;
                let (sum, squares) = (y.sum(1)?, y.sqr()?.sum(1)?);
                sums[i] = Some(match sums[i].take() {
                    None => (sum, squares, n * h * w),
                    Some((s, q, k)) => ((s + sum)?, (q + squares)?, k + n * h * w),
                });
            }
        }
        if pairs == 0 {
            candle_core::bail!("no pairs to measure the batch norms on");
        }
        let moments = sums
            .into_iter()
            .map(|m| {
                m.map(|(sum, squares, count)| {
                    let mean = (sum / count as f64)?;
                    let var = ((squares / count as f64)? - mean.sqr()?)?.relu()?;
                    Ok(Moments { mean, var, count })
                })
                .transpose()
            })
            .collect::<Result<_>>()?;
        Ok((moments, pairs))
    }

    /// [`Self::forward`], pushing each batch norm's input (layer, tensor)
    /// to `record` when given.
    fn forward_recording(
        &self,
        input: &Tensor,
        train: bool,
        mut record: Option<&mut Vec<(usize, Tensor)>>,
    ) -> Result<Activations> {
        let mut tensors: Vec<Option<Tensor>> = vec![None; self.arch.tensor_count()];
        tensors[0] = Some(input.clone());
        let mut internals = vec![Vec::new(); self.layers.len()];
        for (i, (l, params)) in self.arch.layers().iter().zip(&self.layers).enumerate() {
            let get = |t: u8| {
                tensors[usize::from(t)]
                    .clone()
                    .ok_or_else(|| candle_core::Error::Msg(format!("tensor {t} not computed")))
            };
            let x = get(l.inputs()[0])?;
            let out = match (l.op, params) {
                (Op::Conv2d { kernel, stride, dilation, fused, .. }, FloatLayer::Conv { weight, bias, bn }) => {
                    let pad = usize::from(dilation) * (usize::from(kernel) - 1) / 2;
                    let mut y = add_channel_bias(
                        &conv::conv2d(&x, weight, pad, usize::from(stride), usize::from(dilation))?,
                        bias,
                    )?;
                    if let Some(bn) = bn {
                        if let Some(r) = record.as_deref_mut() {
                            r.push((i, y.clone()));
                        }
                        y = bn.forward_t(&y, train)?;
                    }
                    relu_if(y, fused)?
                }
                (Op::TransposeConv2d { stride, fused, .. }, FloatLayer::TransposeConv { weight, bias, bn }) => {
                    let mut y = add_channel_bias(&conv::conv_transpose2d(&x, weight, usize::from(stride))?, bias)?;
                    if let Some(bn) = bn {
                        if let Some(r) = record.as_deref_mut() {
                            r.push((i, y.clone()));
                        }
                        y = bn.forward_t(&y, train)?;
                    }
                    relu_if(y, fused)?
                }
                (Op::FullyConnected { fused }, FloatLayer::FullyConnected { weight, bias }) => {
                    let n = x.dim(0)?;
                    let flat = x.permute((0, 2, 3, 1))?.contiguous()?.reshape((n, ()))?;
                    let y = flat.matmul(&weight.t()?)?.broadcast_add(bias)?;
                    relu_if(y, fused)?.reshape((n, (), 1, 1))?
                }
                (Op::Eca { kernel }, FloatLayer::Eca { weight, bias }) => {
                    let (n, c, _, _) = x.dims4()?;
                    let pooled = x.mean_keepdim(3)?.mean_keepdim(2)?.reshape((n, 1, c))?;
                    let logits = pooled.conv1d(weight, (usize::from(kernel) - 1) / 2, 1, 1, 1)?.broadcast_add(bias)?;
                    let gate = candle_nn::ops::sigmoid(&logits)?.reshape((n, c, 1, 1))?;
                    internals[i] = vec![logits];
                    x.broadcast_mul(&gate)?
                }
                (Op::Add { fused }, FloatLayer::None) => relu_if((&x + &get(l.inputs()[1])?)?, fused)?,
                (Op::Concat, FloatLayer::None) => {
                    let parts = l.inputs().iter().map(|&t| get(t)).collect::<Result<Vec<_>>>()?;
                    Tensor::cat(&parts, 1)?
                }
                (Op::Sigmoid, FloatLayer::None) => candle_nn::ops::sigmoid(&x)?,
                (Op::MaxPool { window, stride }, FloatLayer::None) => {
                    let (k, s) = (usize::from(window), usize::from(stride));
                    x.max_pool2d_with_stride((k, k), (s, s))?
                }
                (Op::ResizeBilinear { factor }, FloatLayer::None) => {
                    let (_, _, h, w) = x.dims4()?;
                    let f = usize::from(factor);
                    let (mh, mw) = (bilinear_matrix(h, f, x.device())?, bilinear_matrix(w, f, x.device())?);
                    mh.broadcast_matmul(&x.broadcast_matmul(&mw.t()?)?)?
                }
                (Op::ImplicitQuery { factor, frequencies }, FloatLayer::None) => {
                    let (n, _, h, w) = x.dims4()?;
                    let f = usize::from(factor);
                    let rows = query_axis(h, f, frequencies, x.device())?;
                    let cols = query_axis(w, f, frequencies, x.device())?;
                    let (oh, ow) = (h * f, w * f);
                    let mut parts = Vec::with_capacity(12);
                    for (row_index, row_codes) in &rows {
                        for (col_index, col_codes) in &cols {
                            let e = row_codes.dim(0)?;
                            parts.push(x.index_select(row_index, 2)?.index_select(col_index, 3)?);
                            parts.push(row_codes.reshape((1, e, oh, 1))?.broadcast_as((n, e, oh, ow))?);
                            parts.push(col_codes.reshape((1, e, 1, ow))?.broadcast_as((n, e, oh, ow))?);
                        }
                    }
                    Tensor::cat(&parts, 1)?
                }
                (
                    Op::Scse { .. },
                    FloatLayer::Scse { squeeze, squeeze_bias, excite, excite_bias, spatial, spatial_bias },
                ) => {
                    let (n, c, _, _) = x.dims4()?;
                    let pooled = x.mean_keepdim(3)?.mean_keepdim(2)?.reshape((n, c))?;
                    let squeezed = pooled.matmul(&squeeze.t()?)?.broadcast_add(squeeze_bias)?.relu()?;
                    let channel_logits = squeezed.matmul(&excite.t()?)?.broadcast_add(excite_bias)?;
                    let channel_gate = candle_nn::ops::sigmoid(&channel_logits)?.reshape((n, c, 1, 1))?;
                    let channel = x.broadcast_mul(&channel_gate)?;
                    let spatial_logits = spatial
                        .reshape((1, c, 1, 1))?
                        .broadcast_mul(&x)?
                        .sum_keepdim(1)?
                        .broadcast_add(&spatial_bias.reshape((1, 1, 1, 1))?)?;
                    let spatial_gate = candle_nn::ops::sigmoid(&spatial_logits)?;
                    let spatial_product = x.broadcast_mul(&spatial_gate)?;
                    let y = (&channel + &spatial_product)?;
                    internals[i] = vec![squeezed, channel_logits, channel, spatial_logits, spatial_product];
                    y
                }
                _ => candle_core::bail!("layer {i}: parameters do not match the operator"),
            };
            tensors[usize::from(l.output)] = Some(out);
        }
        let tensors = tensors
            .into_iter()
            .map(|t| t.ok_or_else(|| candle_core::Error::Msg("tensor not computed".into())))
            .collect::<Result<Vec<_>>>()?;
        Ok(Activations { tensors, internals })
    }
}

impl Module for FloatNet {
    /// The graph outputs are in [`Activations`]; as a `Module` this returns
    /// the first graph output (eval mode).
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        let acts = FloatNet::forward(self, xs, false)?;
        let t = self.arch.outputs().first().copied().unwrap_or(0);
        Ok(acts.tensors[usize::from(t)].clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise(shape: (usize, usize, usize, usize), seed: &mut u64) -> Tensor {
        let n = shape.0 * shape.1 * shape.2 * shape.3;
        let v: Vec<f32> = (0..n)
            .map(|_| {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    fn outputs(arch: &Arch, acts: &Activations) -> Vec<f32> {
        arch.outputs()
            .iter()
            .flat_map(|&t| acts.tensors[usize::from(t)].flatten_all().unwrap().to_vec1::<f32>().unwrap())
            .collect()
    }

    /// Settling in one pass gives the running statistics that that many
    /// training passes over the batch leave, to float rounding.
    #[test]
    fn settling_equals_training_passes() {
        let arch = crate::inspect::arch_by_name("vipe-fusion").unwrap();
        let s = arch.shape(arch.input());
        let mut seed = 3;
        let x = noise((2, s.c, s.h / 4, s.w / 4), &mut seed);
        let statistics = |varmap: &VarMap| -> Vec<f32> {
            let data = varmap.data().lock().unwrap();
            let mut keys: Vec<&String> = data.keys().filter(|k| k.contains(".bn.running_")).collect();
            keys.sort();
            keys.iter().flat_map(|k| data[*k].as_tensor().to_vec1::<f32>().unwrap()).collect()
        };
        for passes in [1, 3, 40] {
            let (trained, settled) = (VarMap::new(), VarMap::new());
            let net = FloatNet::new(arch, &trained, 5, &Device::Cpu).unwrap();
            for _ in 0..passes {
                net.forward(&x, true).unwrap();
            }
            let net = FloatNet::new(arch, &settled, 5, &Device::Cpu).unwrap();
            let initial = statistics(&settled);
            net.settle_batch_norm(&settled, &x, passes).unwrap();
            let (want, got) = (statistics(&trained), statistics(&settled));
            assert_eq!(want.len(), got.len());
            assert!(!want.is_empty());
            let far = want.iter().zip(&got).map(|(w, g)| (w - g).abs() / w.abs().max(1e-3)).fold(0f32, f32::max);
            assert!(far < 1e-4, "{passes} passes: {far}");
            let moved = initial.iter().zip(&got).filter(|(a, b)| a != b).count();
            assert!(moved > got.len() / 2, "{passes} passes: {moved} of {} moved", got.len());
        }
    }

    /// Measured on one batch, the running statistics are that batch's, so
    /// inference on it equals training on it; from statistics far off, it
    /// did not. Over two batches the first batch norm's mean is the pooled
    /// mean of its input.
    #[test]
    fn precise_batch_norm_makes_inference_equal_training_on_its_batch() {
        let arch = crate::inspect::arch_by_name("vipe-pose").unwrap();
        let varmap = VarMap::new();
        let net = FloatNet::new(arch, &varmap, 5, &Device::Cpu).unwrap();
        let s = arch.shape(arch.input());
        let mut seed = 11;
        let (a, b) = (noise((4, s.c, s.h, s.w), &mut seed), noise((2, s.c, s.h, s.w), &mut seed));
        for (name, var) in varmap.data().lock().unwrap().iter() {
            let fill = if name.ends_with("running_mean") {
                3.0
            } else if name.ends_with("running_var") {
                0.01
            } else {
                continue;
            };
            var.set(&var.as_tensor().ones_like().unwrap().affine(fill, 0.0).unwrap()).unwrap();
        }
        let far =
            |x: &[f32], y: &[f32]| x.iter().zip(y).map(|(p, q)| (p - q).abs() / q.abs().max(1.0)).fold(0.0, f32::max);
        let stale = outputs(arch, &net.forward(&a, false).unwrap());
        assert_eq!(net.precise_batch_norm(&varmap, [Ok(a.clone())]).unwrap(), 4);
        let inferred = outputs(arch, &net.forward(&a, false).unwrap());
        let trained = outputs(arch, &net.forward(&a, true).unwrap());
        assert!(far(&inferred, &trained) < 1e-3, "{}", far(&inferred, &trained));
        assert!(far(&stale, &trained) > 0.1, "{}", far(&stale, &trained));

        assert_eq!(net.precise_batch_norm(&varmap, [Ok(a.clone()), Ok(b.clone())]).unwrap(), 6);
        let first = (0..arch.layers().len())
            .find(|&i| varmap.data().lock().unwrap().contains_key(&format!("l{i}.bn.running_mean")))
            .unwrap();
        let mut inputs = Vec::new();
        net.forward_recording(&Tensor::cat(&[&a, &b], 0).unwrap(), true, Some(&mut inputs)).unwrap();
        let (_, y) = inputs.iter().find(|(i, _)| *i == first).unwrap();
        let want = y
            .mean_keepdim(0)
            .unwrap()
            .mean_keepdim(2)
            .unwrap()
            .mean_keepdim(3)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let got =
            varmap.data().lock().unwrap()[&format!("l{first}.bn.running_mean")].as_tensor().to_vec1::<f32>().unwrap();
        assert!(far(&got, &want) < 1e-5, "{got:?} vs {want:?}");
    }
}
