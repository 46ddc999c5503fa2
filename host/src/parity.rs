//! Host-side parity of the int8 core against the float reference: run a
//! [`FloatNet`] and the core's executor on the same inputs and measure how
//! far apart they are, per layer and at the outputs.

use candle_core::{Device, Tensor};
use orbpose_core::model::{Arch, Plan, TensorQuant, ValidatedModel};

use crate::float::FloatNet;

/// A 16-byte aligned copy of a blob (the core reads int32 entries in place).
#[derive(Debug, Clone)]
pub struct AlignedBlob {
    words: Vec<u128>,
    len: usize,
}

impl AlignedBlob {
    /// Copies `bytes`.
    #[must_use]
    pub fn new(bytes: &[u8]) -> Self {
        let mut words = vec![0u128; bytes.len().div_ceil(16)];
        bytemuck::cast_slice_mut::<u128, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        Self { words, len: bytes.len() }
    }

    /// The blob's bytes, 16-aligned.
    #[must_use]
    pub fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u128, u8>(&self.words)[..self.len]
    }
}

/// Signal-to-quantisation-noise ratio, dB: `10 log10(Σ f² / Σ (f − q)²)`.
#[must_use]
pub fn sqnr_db(reference: &[f32], quantised: &[f32]) -> f64 {
    let signal: f64 = reference.iter().map(|&v| f64::from(v).powi(2)).sum();
    let noise: f64 = reference.iter().zip(quantised).map(|(&a, &b)| f64::from(a - b).powi(2)).sum();
    if noise == 0.0 { f64::INFINITY } else { 10.0 * (signal / noise).log10() }
}

/// Peak signal-to-noise ratio, dB, for values whose full scale is `peak`.
#[must_use]
pub fn psnr_db(reference: &[f32], other: &[f32], peak: f64) -> f64 {
    let mse: f64 = reference.iter().zip(other).map(|(&a, &b)| f64::from(a - b).powi(2)).sum::<f64>()
        / reference.len().max(1) as f64;
    if mse == 0.0 { f64::INFINITY } else { 10.0 * (peak * peak / mse).log10() }
}

/// Softmax of `logits` (max-subtracted).
#[must_use]
pub fn softmax(logits: &[f32]) -> Vec<f32> {
    let max = logits.iter().fold(f32::MIN, |m, &v| m.max(v));
    let exps: Vec<f64> = logits.iter().map(|&v| f64::from(v - max).exp()).collect();
    let sum: f64 = exps.iter().sum();
    exps.iter().map(|e| (e / sum) as f32).collect()
}

/// Total-variation distance between two distributions: `½ Σ |p − q|`.
#[must_use]
pub fn total_variation(p: &[f32], q: &[f32]) -> f64 {
    0.5 * p.iter().zip(q).map(|(&a, &b)| f64::from((a - b).abs())).sum::<f64>()
}

/// A `[n, c, h, w]` float tensor of 8-bit NHWC images, `(pixel - 128) /
/// 255` (see [`crate::quantize::IMAGE_INPUT`]).
pub fn images_to_nchw(
    pixels: &[u8],
    n: usize,
    h: usize,
    w: usize,
    c: usize,
    device: &Device,
) -> candle_core::Result<Tensor> {
    let data: Vec<f32> = pixels.iter().map(|&p| (f32::from(p) - 128.0) / 255.0).collect();
    Tensor::from_vec(data, (n, h, w, c), device)?.permute((0, 3, 1, 2))?.contiguous()
}

/// 8-bit pixels as the core's int8 input (`pixel − 128`).
#[must_use]
pub fn images_to_int8(pixels: &[u8]) -> Vec<i8> {
    pixels.iter().map(|&p| orbpose_core::model::pipeline::centre_pixel(p)).collect()
}

/// Item `i` of an NCHW tensor as NHWC floats.
pub fn nhwc_item(t: &Tensor, i: usize) -> candle_core::Result<Vec<f32>> {
    t.get(i)?.permute((1, 2, 0))?.contiguous()?.flatten_all()?.to_vec1::<f32>()
}

/// `q` dequantised.
#[must_use]
pub fn dequantize(q: &[i8], quant: TensorQuant) -> Vec<f32> {
    q.iter().map(|&v| quant.dequantize(v)).collect()
}

/// Float and int8 values of one tensor for one input.
#[derive(Debug, Clone)]
pub struct TensorPair {
    /// The float model's values (NHWC).
    pub float: Vec<f32>,
    /// The int8 core's values, dequantised (NHWC).
    pub int8: Vec<f32>,
    /// The tensor's calibrated range (`255 * scale`): what one output can
    /// span, the yardstick for output errors.
    pub range: f32,
}

impl TensorPair {
    /// Largest `|int8 - float|`.
    #[must_use]
    pub fn max_abs_error(&self) -> f32 {
        self.float.iter().zip(&self.int8).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max)
    }
}

/// Per-layer outputs of both models on each input, by layer index.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// `layers[i][k]`: layer `i`'s output on input `k`.
    pub layers: Vec<Vec<TensorPair>>,
}

impl Comparison {
    /// SQNR of layer `i` over all inputs.
    #[must_use]
    pub fn layer_sqnr_db(&self, i: usize) -> f64 {
        let (f, q): (Vec<f32>, Vec<f32>) =
            self.layers[i].iter().flat_map(|p| p.float.iter().copied().zip(p.int8.iter().copied())).unzip();
        sqnr_db(&f, &q)
    }

    /// The pair of the layer that writes graph output `o` of `arch`, for
    /// input `k`.
    #[must_use]
    pub fn output(&self, arch: &Arch, o: usize, k: usize) -> &TensorPair {
        let t = arch.outputs()[o];
        let layer = arch.layers().iter().position(|l| l.output == t).unwrap_or(0);
        &self.layers[layer][k]
    }
}

/// Runs `net` (eval mode) and the validated `blob` on every input image
/// (8-bit NHWC, `pixels.len() = n * h * w * c`) and pairs up every layer's
/// output.
pub fn compare(net: &FloatNet, blob: &[u8], pixels: &[u8], n: usize) -> Result<Comparison, String> {
    let arch = net.arch();
    let s = arch.shape(arch.input());
    let item = s.h * s.w * s.c;
    if pixels.len() != n * item {
        return Err(format!("{} pixels for {n} inputs of {item}", pixels.len()));
    }
    let mut arena = vec![0i8; Plan::new(arch).arena_len()];
    let model = ValidatedModel::new(arch, blob, &mut arena).map_err(|e| format!("blob refused: {e}"))?;
    let device = Device::Cpu;
    let input = images_to_nchw(pixels, n, s.h, s.w, s.c, &device).map_err(|e| e.to_string())?;
    let acts = net.forward(&input, false).map_err(|e| e.to_string())?;
    let mut layers: Vec<Vec<TensorPair>> = vec![Vec::new(); arch.layer_count()];
    for k in 0..n {
        let q = images_to_int8(&pixels[k * item..(k + 1) * item]);
        model.input_mut(&mut arena).map_err(|e| e.to_string())?.copy_from_slice(&q);
        let mut observed: Vec<Vec<i8>> = vec![Vec::new(); arch.layer_count()];
        model.run_observed(&mut arena, |i, out| observed[i] = out.to_vec()).map_err(|e| e.to_string())?;
        for (i, l) in arch.layers().iter().enumerate() {
            let float = nhwc_item(&acts.tensors[usize::from(l.output)], k).map_err(|e| e.to_string())?;
            let quant = model.quant(l.output);
            let int8 = dequantize(&observed[i], quant);
            layers[i].push(TensorPair { float, int8, range: 255.0 * quant.scale });
        }
    }
    Ok(Comparison { layers })
}

/// Smooth synthetic images for calibration and parity (random Gaussian
/// blobs over a gradient), 8-bit NHWC, from `seed`.
#[must_use]
pub fn synthetic_images(n: usize, h: usize, w: usize, c: usize, seed: u64) -> Vec<u8> {
    use rand_core::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut unit = move || (rng.next_u64() >> 11) as f32 / (1u64 << 53) as f32;
    let mut out = Vec::with_capacity(n * h * w * c);
    for _ in 0..n {
        let blobs: Vec<[f32; 5]> = (0..6)
            .map(|_| [unit() * w as f32, unit() * h as f32, 4.0 + unit() * w as f32 / 4.0, unit(), unit()])
            .collect();
        let (gx, gy) = (unit() - 0.5, unit() - 0.5);
        for y in 0..h {
            for x in 0..w {
                for ch in 0..c {
                    let mut v = 0.3 + 0.3 * (gx * x as f32 / w as f32 + gy * y as f32 / h as f32);
                    for b in &blobs {
                        let d2 = ((x as f32 - b[0]).powi(2) + (y as f32 - b[1]).powi(2)) / (b[2] * b[2]);
                        let tint = if ch % 2 == 0 { b[3] } else { b[4] };
                        v += 0.6 * tint * (-d2).exp();
                    }
                    out.push((v.clamp(0.0, 1.0) * 255.0).round() as u8);
                }
            }
        }
    }
    out
}
