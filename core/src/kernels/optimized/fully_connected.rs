//! Fully connected layer on the convolutions' dot products.

use crate::KernelError;
use crate::kernels::Geometry;
use crate::kernels::reference::fully_connected::check;
use crate::kernels::reference::{ConvParams, ConvWeights, FullyConnectedParams};
use crate::layout::{Tensor, TensorMut};

/// [`reference::fully_connected`](crate::kernels::reference::fully_connected())'s
/// signature, checks and outputs, bit for bit. A row of a fully connected
/// layer is a 1 × 1 convolution's pixel with the whole row as its depth,
/// so with symmetric weights (a filter offset of 0, as every blob has) it
/// runs the convolutions' per-pixel loop: two output channels a step on
/// the DSP dot products where the board has them. Another filter offset
/// runs the reference kernel.
pub fn fully_connected(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &FullyConnectedParams,
    mut output: TensorMut<'_>,
) -> Result<(), KernelError> {
    if params.filter_offset != 0 {
        return crate::kernels::reference::fully_connected(input, weights, params, output);
    }
    let (depth, channels) = check(&input, weights, params, &output)?;
    let conv = ConvParams {
        geometry: Geometry::UNIT,
        input_offset: params.input_offset,
        output_offset: params.output_offset,
        activation: params.activation,
    };
    let out_len = output.shape().c;
    for (row, out) in input.data().chunks_exact(depth).zip(output.data_mut().chunks_exact_mut(out_len)) {
        super::conv::dense_row(out, row, weights, &channels, &conv)?;
    }
    Ok(())
}
