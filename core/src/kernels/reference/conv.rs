//! Convolutions: 2-D, depthwise (with channel multiplier), transposed.

use super::dot;
use crate::KernelError;
use crate::kernels::geometry::{Axis, Geometry};
use crate::layout::{Tensor, TensorMut};
use crate::quant::{self, Activation, ChannelParams, Requantization};

/// The weights of a convolution-like layer: filter, optional bias, and the
/// per-output-channel requantisation.
#[derive(Debug, Clone, Copy)]
pub struct ConvWeights<'a> {
    /// OHWI filter (`[1, kh, kw, out_ch]` for depthwise).
    pub filter: Tensor<'a>,
    /// One `i32` per output channel; `None` is a bias of zero.
    pub bias: Option<&'a [i32]>,
    /// Output requantisation, per tensor or per channel.
    pub requant: Requantization<'a>,
}

/// Geometry and quantisation of a convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvParams {
    /// Stride, padding, dilation.
    pub geometry: Geometry,
    /// Added to every input value (minus the input zero point).
    pub input_offset: i32,
    /// Added after requantisation (the output zero point).
    pub output_offset: i32,
    /// Output clamp.
    pub activation: Activation,
}

impl ConvParams {
    /// `geometry` with the given offsets and no clamp beyond int8.
    #[must_use]
    pub const fn new(geometry: Geometry, input_offset: i32, output_offset: i32) -> Self {
        Self { geometry, input_offset, output_offset, activation: Activation::NONE }
    }

    fn check_offsets(&self, depth: usize) -> Result<(), KernelError> {
        quant::check_input_offset(self.input_offset)?;
        quant::check_output_offset(self.output_offset)?;
        quant::check_depth(depth, self.input_offset, 0)
    }
}

/// 2-D convolution, TFLite `CONV_2D` int8 reference semantics.
///
/// `input` is NHWC `[n, ih, iw, ic]`, `weights.filter` OHWI
/// `[oc, kh, kw, ic]`, `output` NHWC `[n, oh, ow, oc]`. For each output,
/// the sum over in-bounds taps `iy = oy*stride - pad + ky*dilation` (same in
/// x) of `(in + input_offset) * w`, plus bias, requantised per channel, plus
/// `output_offset`, clamped. Out-of-bounds taps contribute nothing.
pub fn conv2d(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    output: TensorMut<'_>,
) -> Result<(), KernelError> {
    dense(input, weights, params, output, Direction::Forward)
}

/// Which way a dense (all input channels per output) convolution maps
/// input pixels to output pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Direction {
    /// `iy = oy*stride - pad + ky*dilation` (gather).
    Forward,
    /// `oy = iy*stride - pad + ky*dilation` (scatter, computed as a gather).
    Transposed,
}

/// conv2d and transpose_conv2d: the same sum over taps and input channels,
/// differing only in which input pixel a tap of an output pixel reads.
fn dense(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    mut output: TensorMut<'_>,
    direction: Direction,
) -> Result<(), KernelError> {
    let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
    let (ay, ax, channels) = check_dense(&input, weights, params, &output, direction)?;
    let tap = match direction {
        Direction::Forward => Axis::forward_tap,
        Direction::Transposed => Axis::transposed_tap,
    };

    let mut pixels = output.data_mut().chunks_exact_mut(os.c);
    for n in 0..os.n {
        for oy in 0..os.h {
            for ox in 0..os.w {
                let out = pixels.next().ok_or(KernelError::LengthMismatch)?;
                for ((oc, slot), (bias, requant)) in out.iter_mut().enumerate().zip(channels.iter()) {
                    let mut acc = 0i32;
                    for ky in 0..fs.h {
                        let Some(iy) = tap(&ay, oy, ky, is.h) else { continue };
                        for kx in 0..fs.w {
                            let Some(ix) = tap(&ax, ox, kx, is.w) else { continue };
                            let x = input.pixel(n, iy, ix).ok_or(KernelError::LengthMismatch)?;
                            let w = weights.filter.pixel(oc, ky, kx).ok_or(KernelError::LengthMismatch)?;
                            acc += dot(x, params.input_offset, w, 0);
                        }
                    }
                    *slot = quant::finish(acc.wrapping_add(bias), requant, params.output_offset, params.activation);
                }
            }
        }
    }
    Ok(())
}

/// Every check of a dense convolution, in order, before anything is
/// written: shapes, both window axes, offsets and accumulator depth, bias
/// and requantisation. Returns the axes and the per-channel parameters;
/// the optimised kernels make the same checks by calling this.
pub(crate) fn check_dense<'w>(
    input: &Tensor<'_>,
    weights: &ConvWeights<'w>,
    params: &ConvParams,
    output: &TensorMut<'_>,
    direction: Direction,
) -> Result<(Axis, Axis, ChannelParams<'w>), KernelError> {
    let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
    if fs.c != is.c || os.n != is.n || os.c != fs.n {
        return Err(KernelError::ShapeMismatch);
    }
    let (ay, ax) = (params.geometry.height(fs.h), params.geometry.width(fs.w));
    match direction {
        Direction::Forward => {
            ay.check_forward(is.h, os.h)?;
            ax.check_forward(is.w, os.w)?;
        }
        Direction::Transposed => {
            ay.check_transposed(is.h, os.h)?;
            ax.check_transposed(is.w, os.w)?;
        }
    }
    params.check_offsets(fs.item_len())?;
    let channels = ChannelParams::new(weights.bias, weights.requant, fs.n)?;
    Ok((ay, ax, channels))
}

/// Depthwise 2-D convolution, TFLite `DEPTHWISE_CONV_2D` int8 reference
/// semantics.
///
/// `weights.filter` is `[1, kh, kw, oc]` with `oc = ic * multiplier`;
/// output channel `oc` reads input channel `oc / multiplier`.
pub fn depthwise_conv2d(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    mut output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
    if fs.n != 1 || os.c != fs.c || os.n != is.n || fs.c % is.c != 0 {
        return Err(KernelError::ShapeMismatch);
    }
    let multiplier = fs.c / is.c;
    let (ay, ax) = (params.geometry.height(fs.h), params.geometry.width(fs.w));
    ay.check_forward(is.h, os.h)?;
    ax.check_forward(is.w, os.w)?;
    params.check_offsets(fs.h * fs.w)?;
    let channels = ChannelParams::new(weights.bias, weights.requant, fs.c)?;

    let mut pixels = output.data_mut().chunks_exact_mut(os.c);
    for n in 0..os.n {
        for oy in 0..os.h {
            for ox in 0..os.w {
                let out = pixels.next().ok_or(KernelError::LengthMismatch)?;
                for ((oc, slot), (bias, requant)) in out.iter_mut().enumerate().zip(channels.iter()) {
                    let ic = oc / multiplier;
                    let mut acc = 0i32;
                    for ky in 0..fs.h {
                        let Some(iy) = ay.forward_tap(oy, ky, is.h) else { continue };
                        for kx in 0..fs.w {
                            let Some(ix) = ax.forward_tap(ox, kx, is.w) else { continue };
                            let x =
                                input.pixel(n, iy, ix).and_then(|p| p.get(ic)).ok_or(KernelError::LengthMismatch)?;
                            let w = weights
                                .filter
                                .pixel(0, ky, kx)
                                .and_then(|p| p.get(oc))
                                .ok_or(KernelError::LengthMismatch)?;
                            acc += (i32::from(*x) + params.input_offset) * i32::from(*w);
                        }
                    }
                    *slot = quant::finish(acc.wrapping_add(bias), requant, params.output_offset, params.activation);
                }
            }
        }
    }
    Ok(())
}

/// Transposed 2-D convolution, TFLite `TRANSPOSE_CONV` int8 reference
/// semantics (the scatter form, computed here as the equivalent gather so no
/// scratch accumulator is needed).
///
/// Each input pixel `(iy, ix)` and tap `(ky, kx)` adds
/// `sum_ic (in + input_offset) * w[oc, ky, kx, ic]` to output
/// `(iy*stride - pad + ky*dilation, ...)` when that lies inside the output;
/// then bias, requantisation, offset and clamp per element.
pub fn transpose_conv2d(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    output: TensorMut<'_>,
) -> Result<(), KernelError> {
    dense(input, weights, params, output, Direction::Transposed)
}
