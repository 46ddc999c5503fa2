//! Attention blocks built from the kernels above: Efficient Channel
//! Attention (ECA, used by VIPE's fusion network) and concurrent spatial and
//! channel squeeze-excitation (scSE, used by the DP-PnP head).
//!
//! Both need intermediate buffers; they take one caller-provided scratch
//! slice (in firmware: part of the static arena) whose required length the
//! `scratch_len` functions give. Only scratch is written before the last
//! step, which validates before writing, so on error `output` is untouched.

use super::elementwise::{channel_gate_shape, spatial_gate_shape};
use super::{
    AddParams, ConvParams, ConvWeights, FullyConnectedParams, Lut, MulParams, add, conv2d, fully_connected,
    global_avg_pool, mul_broadcast,
};
use crate::KernelError;
use crate::kernels::geometry::Geometry;
use crate::layout::{Shape, Tensor, TensorMut};
use crate::quant::{Requant, Requantization};

/// Splits `len` elements off the front of `scratch`.
fn take<'a>(scratch: &mut &'a mut [i8], len: usize) -> Result<&'a mut [i8], KernelError> {
    let (head, tail) = core::mem::take(scratch).split_at_mut_checked(len).ok_or(KernelError::ScratchTooSmall)?;
    *scratch = tail;
    Ok(head)
}

/// Parameters of an ECA block (Wang et al., CVPR 2020): global average pool
/// → 1-D convolution across channels with an odd kernel `k` (zero padding
/// `(k-1)/2`) → sigmoid → per-channel scale of the input.
#[derive(Debug, Clone, Copy)]
pub struct EcaParams<'a> {
    /// Minus the zero point of the input (average pooling keeps it, so it is
    /// also the pooled vector's).
    pub input_offset: i32,
    /// The `k` taps of the channel convolution; `k` odd.
    pub filter: &'a [i8],
    /// Its bias (`None`: 0).
    pub bias: Option<i32>,
    /// Its output requantisation.
    pub conv_requant: Requant,
    /// Its output zero point.
    pub conv_output_offset: i32,
    /// Sigmoid from the convolution's quantisation to the gate's.
    pub gate: &'a Lut,
    /// Input × gate → output (`input1` is the input, `input2` the gate).
    pub scale: MulParams,
}

impl EcaParams<'_> {
    /// Scratch elements needed for an input of `shape`: `2 * n * c`.
    #[must_use]
    pub const fn scratch_len(shape: Shape) -> usize {
        2 * shape.n * shape.c
    }
}

/// Efficient Channel Attention on `input` `[n, h, w, c]` into `output` of the
/// same shape.
pub fn eca(
    input: Tensor<'_>,
    params: &EcaParams<'_>,
    mut scratch: &mut [i8],
    output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let s = input.shape();
    let k = params.filter.len();
    if k.is_multiple_of(2) {
        return Err(KernelError::BadWindow);
    }
    let gate_shape = channel_gate_shape(s);
    let pooled = take(&mut scratch, s.n * s.c)?;
    let gate = take(&mut scratch, s.n * s.c)?;

    global_avg_pool(input, TensorMut::new(gate_shape, &mut *pooled)?)?;
    // The pooled [n, 1, 1, c] vector read as an [n, 1, c, 1] image: the
    // channel convolution is a [1, 1, k, 1] conv2d along its width.
    let row = Shape::new(s.n, 1, s.c, 1);
    let bias = params.bias.as_ref().map(core::slice::from_ref);
    let weights = ConvWeights {
        filter: Tensor::new(Shape::new(1, 1, k, 1), params.filter)?,
        bias,
        requant: Requantization::PerTensor(params.conv_requant),
    };
    let geometry = Geometry { pad_w: (k - 1) / 2, ..Geometry::UNIT };
    let conv = ConvParams::new(geometry, params.input_offset, params.conv_output_offset);
    conv2d(Tensor::new(row, pooled)?, &weights, &conv, TensorMut::new(row, &mut *gate)?)?;
    params.gate.apply_in_place(gate);
    mul_broadcast(input, Tensor::new(gate_shape, gate)?, &params.scale, output)
}

/// Parameters of an scSE block (Roy et al., MICCAI 2018): the channel
/// squeeze-excitation (global average pool → FC `c → c/r` with ReLU → FC
/// `c/r → c` → sigmoid → channel scale) and the spatial excitation (1×1
/// convolution `c → 1` → sigmoid → position scale), combined by addition.
#[derive(Debug, Clone, Copy)]
pub struct ScseParams<'a> {
    /// FC `c → c/r`, weights `[c/r, 1, 1, c]`.
    pub squeeze: ConvWeights<'a>,
    /// Its quantisation; `input_offset` is minus the input's zero point and
    /// the activation is the ReLU clamp.
    pub squeeze_params: FullyConnectedParams,
    /// FC `c/r → c`, weights `[c, 1, 1, c/r]`.
    pub excite: ConvWeights<'a>,
    /// Its quantisation.
    pub excite_params: FullyConnectedParams,
    /// Sigmoid for the channel gate.
    pub channel_gate: &'a Lut,
    /// Input × channel gate.
    pub channel_scale: MulParams,
    /// 1×1 convolution `c → 1`, filter `[1, 1, 1, c]`.
    pub spatial: ConvWeights<'a>,
    /// Its quantisation (`input_offset`: minus the input's zero point).
    pub spatial_params: ConvParams,
    /// Sigmoid for the spatial gate.
    pub spatial_gate: &'a Lut,
    /// Input × spatial gate.
    pub spatial_scale: MulParams,
    /// Channel branch + spatial branch → output.
    pub combine: AddParams,
}

impl ScseParams<'_> {
    /// Scratch elements needed for an input of `shape`:
    /// `n*c + n*c/r + n*c + n*h*w + 2*n*h*w*c`.
    #[must_use]
    pub fn scratch_len(&self, shape: Shape) -> usize {
        let reduced = self.squeeze.filter.shape().n;
        let (n, h, w, c) = (shape.n, shape.h, shape.w, shape.c);
        2 * n * c + n * reduced + n * h * w + 2 * n * h * w * c
    }
}

/// scSE's scratch, in the order [`ScseParams::scratch_len`] counts it.
pub(crate) struct ScseScratch<'a> {
    /// The pooled input, `[n, 1, 1, c]`.
    pub pooled: &'a mut [i8],
    /// The squeeze's output, `[n, 1, 1, c / r]`.
    pub squeezed: &'a mut [i8],
    /// The channel gate, `[n, 1, 1, c]`.
    pub channel_gate: &'a mut [i8],
    /// The spatial gate, `[n, h, w, 1]`.
    pub spatial_gate: &'a mut [i8],
    /// Input × channel gate, `[n, h, w, c]`.
    pub channel_out: &'a mut [i8],
    /// Input × spatial gate, `[n, h, w, c]`.
    pub spatial_out: &'a mut [i8],
}

impl<'a> ScseScratch<'a> {
    /// Splits `scratch` for an input of shape `s`.
    pub(crate) fn take(mut scratch: &'a mut [i8], s: Shape, params: &ScseParams<'_>) -> Result<Self, KernelError> {
        let reduced = params.squeeze.filter.shape().n;
        let elements = s.elements()?;
        Ok(Self {
            pooled: take(&mut scratch, s.n * s.c)?,
            squeezed: take(&mut scratch, s.n * reduced)?,
            channel_gate: take(&mut scratch, s.n * s.c)?,
            spatial_gate: take(&mut scratch, s.n * s.h * s.w)?,
            channel_out: take(&mut scratch, elements)?,
            spatial_out: take(&mut scratch, elements)?,
        })
    }

    /// The channel gate of `input`, `sigmoid(excite(squeeze(avg_pool)))`,
    /// into `channel_gate`.
    pub(crate) fn channel_branch(&mut self, input: Tensor<'_>, params: &ScseParams<'_>) -> Result<(), KernelError> {
        let s = input.shape();
        let gate_shape = channel_gate_shape(s);
        let squeezed_shape = Shape::new(s.n, 1, 1, params.squeeze.filter.shape().n);
        global_avg_pool(input, TensorMut::new(gate_shape, &mut *self.pooled)?)?;
        fully_connected(
            Tensor::new(gate_shape, self.pooled)?,
            &params.squeeze,
            &params.squeeze_params,
            TensorMut::new(squeezed_shape, &mut *self.squeezed)?,
        )?;
        fully_connected(
            Tensor::new(squeezed_shape, self.squeezed)?,
            &params.excite,
            &params.excite_params,
            TensorMut::new(gate_shape, &mut *self.channel_gate)?,
        )?;
        params.channel_gate.apply_in_place(self.channel_gate);
        Ok(())
    }

    /// The spatial gate of `input`, `sigmoid(conv1x1)`, into
    /// `spatial_gate`.
    pub(crate) fn spatial_branch(&mut self, input: Tensor<'_>, params: &ScseParams<'_>) -> Result<(), KernelError> {
        let spatial_shape = spatial_gate_shape(input.shape());
        conv2d(
            input,
            &params.spatial,
            &params.spatial_params,
            TensorMut::new(spatial_shape, &mut *self.spatial_gate)?,
        )?;
        params.spatial_gate.apply_in_place(self.spatial_gate);
        Ok(())
    }
}

/// scSE on `input` `[n, h, w, c]` into `output` of the same shape.
pub fn scse(
    input: Tensor<'_>,
    params: &ScseParams<'_>,
    scratch: &mut [i8],
    output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let s = input.shape();
    let mut b = ScseScratch::take(scratch, s, params)?;
    b.channel_branch(input, params)?;
    let channel_gate = Tensor::new(channel_gate_shape(s), b.channel_gate)?;
    mul_broadcast(input, channel_gate, &params.channel_scale, TensorMut::new(s, &mut *b.channel_out)?)?;
    b.spatial_branch(input, params)?;
    let spatial_gate = Tensor::new(spatial_gate_shape(s), b.spatial_gate)?;
    mul_broadcast(input, spatial_gate, &params.spatial_scale, TensorMut::new(s, &mut *b.spatial_out)?)?;
    if output.shape() != s {
        return Err(KernelError::ShapeMismatch);
    }
    add(b.channel_out, b.spatial_out, &params.combine, output.into_data())
}
