//! 2-D convolution with a backward pass that runs at GEMM speed on the CPU.
//!
//! candle 0.11 differentiates `conv2d` with respect to its input through
//! `conv_transpose2d`, whose CPU kernel is a direct loop: one dot product of
//! `c_in` values per output pixel, per kernel tap, behind a thread barrier.
//! Profiling the pose stage showed that loop (and the barrier spinning
//! around it) taking about two thirds of every training step. The gradient
//! of a convolution with respect to its input is itself a convolution — of
//! the output gradient, zero-dilated by the stride and padded, with the
//! kernel flipped and its two channel axes swapped — so this op computes it
//! with candle's own `conv2d`, which uses a tiled im2col + GEMM. The forward
//! pass and the kernel gradient are candle's, unchanged.
//!
//! [`conv2d`] is a drop-in for `Tensor::conv2d` (groups 1); a test checks
//! its gradients against candle's.

use candle_core::{CpuStorage, CustomOp2, DType, Layout, Result, Shape, Tensor};

/// Geometry of one convolution (square kernel, symmetric padding).
#[derive(Debug, Clone, Copy)]
struct Conv {
    padding: usize,
    stride: usize,
    dilation: usize,
}

fn contiguous_slice<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    let (start, end) = l
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg("conv2d custom op needs contiguous operands".into()))?;
    s.as_slice::<f32>()?
        .get(start..end)
        .ok_or_else(|| candle_core::Error::Msg("conv2d custom op: layout outside its storage".into()))
}

impl CustomOp2 for Conv {
    fn name(&self) -> &'static str {
        "orbpose-conv2d"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = Tensor::from_slice(contiguous_slice(s1, l1)?, l1.shape(), &candle_core::Device::Cpu)?;
        let w = Tensor::from_slice(contiguous_slice(s2, l2)?, l2.shape(), &candle_core::Device::Cpu)?;
        let y = x.conv2d(&w, self.padding, self.stride, self.dilation, 1)?;
        let shape = y.shape().clone();
        Ok((CpuStorage::F32(y.flatten_all()?.to_vec1::<f32>()?), shape))
    }

    fn bwd(&self, x: &Tensor, w: &Tensor, _y: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let Conv { padding, stride, dilation } = *self;
        let (_, _, h, wd) = x.dims4()?;
        let (_, _, k, _) = w.dims4()?;
        // Zero-dilate the output gradient by the stride.
        let g = dilate(grad, stride)?;
        // Full correlation: pad by d(k − 1) − p before, and after by what
        // makes the result the input's size (the rows the forward pass's
        // stride skipped get zero gradient).
        let reach = dilation * (k - 1);
        let before = reach
            .checked_sub(padding)
            .ok_or_else(|| candle_core::Error::Msg("conv2d backward: padding beyond the kernel's reach".into()))?;
        let after_h = (h + reach)
            .checked_sub(before + g.dim(2)?)
            .ok_or_else(|| candle_core::Error::Msg("conv2d backward: bad shape".into()))?;
        let after_w = (wd + reach)
            .checked_sub(before + g.dim(3)?)
            .ok_or_else(|| candle_core::Error::Msg("conv2d backward: bad shape".into()))?;
        let g = g.pad_with_zeros(2, before, after_h)?.pad_with_zeros(3, before, after_w)?;
        let grad_x = g.contiguous()?.conv2d(&flip_transpose(w)?, 0, 1, dilation, 1)?;
        let grad_w = kernel_gradient(x, grad, k, *self)?;
        Ok((Some(grad_x), Some(grad_w)))
    }
}

/// Every `stride`-th element of `t` along `dim`, from the first, `n` of them.
fn subsample(t: &Tensor, dim: usize, stride: usize, n: usize) -> Result<Tensor> {
    if stride <= 1 {
        return t.narrow(dim, 0, n);
    }
    let t = t.narrow(dim, 0, (n - 1) * stride + 1)?.pad_with_zeros(dim, 0, stride - 1)?;
    let mut dims = t.dims().to_vec();
    dims[dim] = n;
    dims.insert(dim + 1, stride);
    t.reshape(dims)?.narrow(dim + 1, 0, 1)?.squeeze(dim + 1)
}

/// `∂L/∂w[o, i, ky, kx] = Σ_{b,y,x} grad[b, o, y, x] · x_pad[b, i, y·s + ky·d,
/// x·s + kx·d]`: one GEMM over all batch positions per kernel tap (candle's
/// own formula runs a convolution whose kernel is the whole gradient map,
/// through a scalar im2col).
fn kernel_gradient(x: &Tensor, grad: &Tensor, k: usize, conv: Conv) -> Result<Tensor> {
    let Conv { padding, stride, dilation } = conv;
    let (b, c_in, _, _) = x.dims4()?;
    let (_, c_out, gh, gw) = grad.dims4()?;
    let xp = x.pad_with_zeros(2, padding, padding)?.pad_with_zeros(3, padding, padding)?;
    let g = grad.transpose(0, 1)?.contiguous()?.reshape((c_out, b * gh * gw))?;
    let mut taps = Vec::with_capacity(k * k);
    for ky in 0..k {
        let rows = subsample(&xp.narrow(2, ky * dilation, xp.dim(2)? - ky * dilation)?, 2, stride, gh)?;
        for kx in 0..k {
            let cols = subsample(&rows.narrow(3, kx * dilation, rows.dim(3)? - kx * dilation)?, 3, stride, gw)?;
            let patch = cols.transpose(0, 1)?.contiguous()?.reshape((c_in, b * gh * gw))?;
            taps.push(g.matmul(&patch.t()?)?);
        }
    }
    Tensor::stack(&taps, 2)?.reshape((c_out, c_in, k, k))
}

/// `x.conv2d(w, padding, stride, dilation, 1)` for f32 tensors on the CPU,
/// differentiated with GEMM-speed kernels (see the [module docs](self)).
/// Other dtypes fall back to candle's own op.
pub fn conv2d(x: &Tensor, w: &Tensor, padding: usize, stride: usize, dilation: usize) -> Result<Tensor> {
    if x.dtype() != DType::F32 || !x.device().is_cpu() {
        return x.conv2d(w, padding, stride, dilation, 1);
    }
    x.contiguous()?.apply_op2(&w.contiguous()?, Conv { padding, stride, dilation })
}

/// Inserts `stride − 1` zeros between the rows and between the columns of
/// an NCHW tensor (differentiable: reshapes, zero padding and narrowing).
fn dilate(t: &Tensor, stride: usize) -> Result<Tensor> {
    if stride <= 1 {
        return Ok(t.clone());
    }
    let (b, c, h, w) = t.dims4()?;
    t.reshape((b, c, h, 1, w, 1))?
        .pad_with_zeros(3, 0, stride - 1)?
        .pad_with_zeros(5, 0, stride - 1)?
        .reshape((b, c, h * stride, w * stride))?
        .narrow(2, 0, (h - 1) * stride + 1)?
        .narrow(3, 0, (w - 1) * stride + 1)
}

/// `w` (`[a, b, k, k]`) with its channel axes swapped and both spatial axes
/// reversed: `[b, a, k, k]`.
fn flip_transpose(w: &Tensor) -> Result<Tensor> {
    let k = w.dim(2)?;
    let flip: Vec<u32> = (0..k as u32).rev().collect();
    let flip = Tensor::new(flip.as_slice(), w.device())?;
    w.transpose(0, 1)?.contiguous()?.index_select(&flip, 2)?.index_select(&flip, 3)?.contiguous()
}

/// `x.conv_transpose2d(w, 0, 0, stride, 1)` (kernel `[c_in, c_out, k, k]`),
/// computed as the equivalent convolution of the zero-dilated, padded input
/// with the flipped kernel, so that both passes run through [`conv2d`]
/// instead of candle's direct transposed-convolution loop.
pub fn conv_transpose2d(x: &Tensor, w: &Tensor, stride: usize) -> Result<Tensor> {
    if x.dtype() != DType::F32 || !x.device().is_cpu() {
        return x.conv_transpose2d(w, 0, 0, stride, 1);
    }
    let k = w.dim(2)?;
    let xd = dilate(x, stride)?.pad_with_zeros(2, k - 1, k - 1)?.pad_with_zeros(3, k - 1, k - 1)?;
    conv2d(&xd, &flip_transpose(w)?, 0, 1, 1)
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};

    use super::*;

    fn random(shape: &[usize], seed: u64) -> Tensor {
        let n: usize = shape.iter().product();
        let mut s = seed;
        let v: Vec<f32> = (0..n)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 24) as f32) - 0.5
            })
            .collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    #[test]
    fn transposed_convolution_matches_candle() {
        for (i, &(ci, co, h, w, k, s)) in
            [(8, 4, 5, 6, 2, 2), (4, 3, 7, 5, 3, 2), (3, 2, 4, 4, 4, 2), (2, 5, 6, 3, 3, 1)].iter().enumerate()
        {
            let x = Var::from_tensor(&random(&[2, ci, h, w], 11 + i as u64)).unwrap();
            let wt = Var::from_tensor(&random(&[ci, co, k, k], 200 + i as u64)).unwrap();
            let y_ref = x.as_tensor().conv_transpose2d(wt.as_tensor(), 0, 0, s, 1).unwrap();
            let y = conv_transpose2d(x.as_tensor(), wt.as_tensor(), s).unwrap();
            assert_eq!(y.dims(), y_ref.dims(), "case {i}");
            assert!(max_diff(&y, &y_ref) < 1e-5, "case {i}: forward");
            let r = random(y.dims(), 9 + i as u64);
            let g_ref = (&y_ref * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let g = (&y * &r).unwrap().sum_all().unwrap().backward().unwrap();
            for (name, v) in [("input", &x), ("kernel", &wt)] {
                let (a, b) = (g.get(v.as_tensor()).unwrap(), g_ref.get(v.as_tensor()).unwrap());
                assert_eq!(a.dims(), b.dims(), "case {i}: {name}");
                assert!(max_diff(a, b) <= 1e-4 * max_abs(b).max(1.0), "case {i}: {name} gradient differs");
            }
        }
    }

    fn max_abs(t: &Tensor) -> f32 {
        t.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    /// The convolution by its definition (NCHW, zero padding), in f64.
    fn direct_conv(x: &Tensor, w: &Tensor, p: usize, s: usize, d: usize) -> Vec<f32> {
        let (b, ci, h, wd) = x.dims4().unwrap();
        let (co, _, k, _) = w.dims4().unwrap();
        let (xv, wv) =
            (x.flatten_all().unwrap().to_vec1::<f32>().unwrap(), w.flatten_all().unwrap().to_vec1::<f32>().unwrap());
        let (oh, ow) = ((h + 2 * p - d * (k - 1) - 1) / s + 1, (wd + 2 * p - d * (k - 1) - 1) / s + 1);
        let mut out = Vec::with_capacity(b * co * oh * ow);
        for n in 0..b {
            for o in 0..co {
                for y in 0..oh {
                    for xo in 0..ow {
                        let mut acc = 0f64;
                        for c in 0..ci {
                            for ky in 0..k {
                                for kx in 0..k {
                                    let (iy, ix) =
                                        ((y * s + ky * d).wrapping_sub(p), (xo * s + kx * d).wrapping_sub(p));
                                    if iy < h && ix < wd {
                                        let xi = xv[((n * ci + c) * h + iy) * wd + ix];
                                        acc += f64::from(xi) * f64::from(wv[((o * ci + c) * k + ky) * k + kx]);
                                    }
                                }
                            }
                        }
                        out.push(acc as f32);
                    }
                }
            }
        }
        out
    }

    /// Against the definition, not against candle: candle 0.9.2 read an
    /// NCHW input as if it were NHWC whenever `c_in == h == w` (the two
    /// layouts' strides coincide there), which broke the DP-PnP head's
    /// 32-channel 32×32 convolutions while every test that compared with
    /// candle itself passed. The first cases are that shape.
    #[test]
    fn forward_matches_the_definition() {
        // (c_in, c_out, h, w, k, padding, stride, dilation)
        for (i, &(ci, co, h, w, k, p, s, d)) in
            [(8, 4, 8, 8, 3, 1, 2, 1), (6, 3, 6, 6, 3, 1, 1, 1), (5, 4, 9, 7, 3, 2, 2, 2), (3, 2, 8, 8, 1, 0, 1, 1)]
                .iter()
                .enumerate()
        {
            let x = random(&[2, ci, h, w], 31 + i as u64);
            let wt = random(&[co, ci, k, k], 300 + i as u64);
            let want = direct_conv(&x, &wt, p, s, d);
            for (which, y) in
                [("conv2d", conv2d(&x, &wt, p, s, d).unwrap()), ("candle", x.conv2d(&wt, p, s, d, 1).unwrap())]
            {
                let got = y.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                assert_eq!(got.len(), want.len(), "case {i}: {which}");
                let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
                assert!(worst < 1e-5, "case {i}: {which} is {worst} off the definition");
            }
        }
    }

    #[test]
    fn gradients_match_candle() {
        // (c_in, c_out, h, w, k, padding, stride, dilation)
        for (i, &(ci, co, h, w, k, p, s, d)) in [
            (3, 8, 16, 12, 3, 1, 1, 1),
            (4, 6, 15, 17, 3, 1, 2, 1),
            (5, 4, 16, 16, 5, 2, 2, 1),
            (2, 3, 14, 13, 3, 2, 1, 2),
            (6, 5, 9, 11, 1, 0, 2, 1),
            (3, 4, 10, 10, 7, 3, 1, 1),
        ]
        .iter()
        .enumerate()
        {
            let x = Var::from_tensor(&random(&[2, ci, h, w], 1 + i as u64)).unwrap();
            let wt = Var::from_tensor(&random(&[co, ci, k, k], 100 + i as u64)).unwrap();
            let y_ref = x.as_tensor().conv2d(wt.as_tensor(), p, s, d, 1).unwrap();
            let y = conv2d(x.as_tensor(), wt.as_tensor(), p, s, d).unwrap();
            assert_eq!(y.dims(), y_ref.dims(), "case {i}");
            assert!(max_diff(&y, &y_ref) < 1e-5, "case {i}: forward");
            // A loss that weights every output differently.
            let r = random(y.dims(), 7 + i as u64);
            let g_ref = (&y_ref * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let g = (&y * &r).unwrap().sum_all().unwrap().backward().unwrap();
            for (name, v) in [("input", &x), ("kernel", &wt)] {
                let (a, b) = (g.get(v.as_tensor()).unwrap(), g_ref.get(v.as_tensor()).unwrap());
                assert_eq!(a.dims(), b.dims(), "case {i}: {name}");
                assert!(max_diff(a, b) <= 1e-4 * max_abs(b).max(1.0), "case {i}: {name} gradient differs");
            }
        }
    }
}
