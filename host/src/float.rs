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
    /// No parameters (add, concat, sigmoid).
    None,
}

/// A float network for one description.
#[derive(Debug, Clone)]
pub struct FloatNet {
    arch: Arch,
    layers: Vec<FloatLayer>,
}

/// Every tensor of one forward pass (NCHW, by tensor id), plus the
/// pre-sigmoid channel logits of each ECA layer (by layer index).
#[derive(Debug, Clone)]
pub struct Activations {
    /// Tensor `t` of the description is `tensors[t]`.
    pub tensors: Vec<Tensor>,
    /// `eca_logits[i]` is `Some([n, 1, c])` for an ECA layer `i`.
    pub eca_logits: Vec<Option<Tensor>>,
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
                Op::Add { .. } | Op::Concat | Op::Sigmoid => FloatLayer::None,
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
        let mut tensors: Vec<Option<Tensor>> = vec![None; self.arch.tensor_count()];
        tensors[0] = Some(input.clone());
        let mut eca_logits = vec![None; self.layers.len()];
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
                        y = bn.forward_t(&y, train)?;
                    }
                    relu_if(y, fused)?
                }
                (Op::TransposeConv2d { stride, fused, .. }, FloatLayer::TransposeConv { weight, bias, bn }) => {
                    let mut y = add_channel_bias(&conv::conv_transpose2d(&x, weight, usize::from(stride))?, bias)?;
                    if let Some(bn) = bn {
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
                    eca_logits[i] = Some(logits);
                    x.broadcast_mul(&gate)?
                }
                (Op::Add { fused }, FloatLayer::None) => relu_if((&x + &get(l.inputs()[1])?)?, fused)?,
                (Op::Concat, FloatLayer::None) => {
                    let parts = l.inputs().iter().map(|&t| get(t)).collect::<Result<Vec<_>>>()?;
                    Tensor::cat(&parts, 1)?
                }
                (Op::Sigmoid, FloatLayer::None) => candle_nn::ops::sigmoid(&x)?,
                _ => candle_core::bail!("layer {i}: parameters do not match the operator"),
            };
            tensors[usize::from(l.output)] = Some(out);
        }
        let tensors = tensors
            .into_iter()
            .map(|t| t.ok_or_else(|| candle_core::Error::Msg("tensor not computed".into())))
            .collect::<Result<Vec<_>>>()?;
        Ok(Activations { tensors, eca_logits })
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
