//! Fully connected (dense) layer.

use super::{ConvWeights, dot};
use crate::KernelError;
use crate::layout::{Tensor, TensorMut};
use crate::quant::{self, Activation, ChannelParams};

/// Quantisation of a fully connected layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FullyConnectedParams {
    /// Added to every input value (minus the input zero point).
    pub input_offset: i32,
    /// Added to every weight (minus the weight zero point; 0 for symmetric
    /// weights).
    pub filter_offset: i32,
    /// Added after requantisation (the output zero point).
    pub output_offset: i32,
    /// Output clamp.
    pub activation: Activation,
}

/// Fully connected layer, TFLite `FULLY_CONNECTED` int8 reference semantics.
///
/// `input` `[n, h, w, c]` is read as `n` rows of depth `h*w*c` (NHWC
/// flattening); `weights.filter` is `[out, 1, 1, depth]` or any
/// `[out, h', w', c']` with `h'*w'*c' = depth` (e.g. the input item's own
/// shape, for depths beyond one dimension's limit); `output` is
/// `[n, 1, 1, out]`. Each output is
/// `sum (in + input_offset) * (w + filter_offset) + bias`, requantised per
/// tensor or per channel, plus `output_offset`, clamped.
pub fn fully_connected(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &FullyConnectedParams,
    mut output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let (depth, channels) = check(&input, weights, params, &output)?;
    let out_len = output.shape().c;
    let rows = input.data().chunks_exact(depth);
    for (row, out) in rows.zip(output.data_mut().chunks_exact_mut(out_len)) {
        let filters = weights.filter.data().chunks_exact(depth);
        for ((slot, w), (bias, requant)) in out.iter_mut().zip(filters).zip(channels.iter()) {
            let acc = dot(row, params.input_offset, w, params.filter_offset);
            *slot = quant::finish(acc.wrapping_add(bias), requant, params.output_offset, params.activation);
        }
    }
    Ok(())
}

/// [`fully_connected`]'s checks, in its order: the depth and the
/// per-channel parameters.
pub(crate) fn check<'w>(
    input: &Tensor<'_>,
    weights: &ConvWeights<'w>,
    params: &FullyConnectedParams,
    output: &TensorMut<'_>,
) -> Result<(usize, ChannelParams<'w>), KernelError> {
    let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
    let depth = is.item_len();
    if fs.item_len() != depth || os.n != is.n || os.h != 1 || os.w != 1 || os.c != fs.n {
        return Err(KernelError::ShapeMismatch);
    }
    quant::check_input_offset(params.input_offset)?;
    quant::check_input_offset(params.filter_offset)?;
    quant::check_output_offset(params.output_offset)?;
    quant::check_depth(depth, params.input_offset, params.filter_offset)?;
    Ok((depth, ChannelParams::new(weights.bias, weights.requant, fs.n)?))
}
