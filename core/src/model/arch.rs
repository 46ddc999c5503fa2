//! Architecture descriptions: a layer list over numbered NHWC tensors, built
//! by `const fn`s so that a default network, its memory plan and its arena
//! size are compile-time constants.
//!
//! A description holds shapes and hyper-parameters only; parameters (weights,
//! biases, requantisation) live in a weights blob bound to the description
//! by [`Arch::hash`].

use core::fmt;

use crate::layout::Shape;

/// Most tensors in one description.
pub const MAX_TENSORS: usize = 64;
/// Most layers in one description.
pub const MAX_LAYERS: usize = 64;
/// Most inputs of one layer (concatenation).
pub const MAX_INPUTS: usize = 4;
/// Most graph outputs.
pub const MAX_OUTPUTS: usize = 4;

/// Index of a tensor in its description.
pub type TensorId = u8;

/// Activation fused into a layer's output clamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Fused {
    /// None (clamp to int8 only).
    None,
    /// ReLU: clamp at the output zero point.
    Relu,
}

/// One operator and its hyper-parameters. Channel counts come from the
/// tensor shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Op {
    /// 2-D convolution with "same" padding `dilation * (kernel - 1) / 2`.
    /// `batch_norm`: the float model has a batch norm after it, folded into
    /// the weights when quantised.
    Conv2d {
        /// Square kernel extent.
        kernel: u8,
        /// Stride on both axes.
        stride: u8,
        /// Dilation on both axes.
        dilation: u8,
        /// Fused activation.
        fused: Fused,
        /// Batch norm after the convolution in the float model.
        batch_norm: bool,
    },
    /// Transposed convolution, kernel `kernel`, stride `stride`, no padding:
    /// output extent `input * stride` when `kernel == stride`.
    TransposeConv2d {
        /// Square kernel extent.
        kernel: u8,
        /// Stride on both axes.
        stride: u8,
        /// Fused activation.
        fused: Fused,
        /// Batch norm after it in the float model.
        batch_norm: bool,
    },
    /// Fully connected over the flattened (NHWC) input.
    FullyConnected {
        /// Fused activation.
        fused: Fused,
    },
    /// Efficient Channel Attention with an odd 1-D kernel across channels.
    Eca {
        /// Kernel extent (odd).
        kernel: u8,
    },
    /// Elementwise sum of two tensors of one shape.
    Add {
        /// Fused activation.
        fused: Fused,
    },
    /// Concatenation along channels.
    Concat,
    /// Logistic sigmoid.
    Sigmoid,
    /// Max pool over `window × window` windows at stride `stride`, no
    /// padding. Keeps the input's quantisation.
    MaxPool {
        /// Square window extent.
        window: u8,
        /// Stride on both axes.
        stride: u8,
    },
    /// scSE attention (Roy et al., MICCAI 2018): channel squeeze-excitation
    /// through `c / reduction` channels plus spatial excitation, summed.
    /// Shape preserved.
    Scse {
        /// Channel reduction of the squeeze (divides the channels).
        reduction: u8,
    },
    /// The implicit feature pyramid's query
    /// ([`crate::kernels::reference::implicit`]): the input read at `factor`
    /// times its resolution through its four nearest points, each with the
    /// Fourier codes of its offset at the frequencies
    /// [`implicit_frequency`]`(0..frequencies)`. Output channels
    /// `4·(C + 2·(1 + 2·frequencies))`.
    ImplicitQuery {
        /// Output extent per input extent, both axes.
        factor: u8,
        /// Number of Fourier frequencies `K`.
        frequencies: u8,
    },
    /// Bilinear upsampling by `factor`, half-pixel centres (TFLite
    /// `RESIZE_BILINEAR`, `half_pixel_centers`). Keeps the input's
    /// quantisation.
    ResizeBilinear {
        /// Output extent per input extent, both axes.
        factor: u8,
    },
}

/// Fourier frequency `k` of an [`Op::ImplicitQuery`]: `ω_k = π·2^k`
/// (radians per input pixel), the NeRF / LIIF positional encoding.
#[must_use]
pub fn implicit_frequency(k: u8) -> f32 {
    core::f32::consts::PI * f32::from(1u16 << (k & 15))
}

impl Op {
    const fn tag(&self) -> u8 {
        match self {
            Self::Conv2d { .. } => 1,
            Self::TransposeConv2d { .. } => 2,
            Self::FullyConnected { .. } => 3,
            Self::Eca { .. } => 4,
            Self::Add { .. } => 5,
            Self::Concat => 6,
            Self::Sigmoid => 7,
            Self::MaxPool { .. } => 8,
            Self::Scse { .. } => 9,
            Self::ImplicitQuery { .. } => 10,
            Self::ResizeBilinear { .. } => 11,
        }
    }
}

/// One layer: an operator from input tensors to one output tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Layer {
    /// What it computes.
    pub op: Op,
    /// Input tensors; the first `n_inputs` are used.
    pub inputs: [TensorId; MAX_INPUTS],
    /// How many inputs.
    pub n_inputs: u8,
    /// Output tensor.
    pub output: TensorId,
}

impl Layer {
    /// The used inputs.
    #[must_use]
    pub fn inputs(&self) -> &[TensorId] {
        self.inputs.get(..usize::from(self.n_inputs)).unwrap_or(&[])
    }
}

const EMPTY_LAYER: Layer = Layer { op: Op::Concat, inputs: [0; MAX_INPUTS], n_inputs: 0, output: 0 };
const EMPTY_SHAPE: Shape = Shape::new(0, 0, 0, 0);

/// Why a description is not well formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ArchError {
    /// More tensors, layers, inputs or outputs than the fixed capacities.
    Capacity,
    /// A layer names a tensor that does not exist (yet).
    UnknownTensor,
    /// Operand shapes do not fit the operator.
    Shape,
    /// A hyper-parameter is out of range (zero stride, even ECA kernel...).
    Parameter,
}

impl fmt::Display for ArchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Capacity => "description exceeds the fixed tensor/layer capacity",
            Self::UnknownTensor => "a layer refers to an unknown tensor",
            Self::Shape => "operand shapes do not fit the operator",
            Self::Parameter => "a hyper-parameter is out of range",
        })
    }
}

/// A network description. Build one with the `const fn` methods; the first
/// error any of them meets is kept in [`Arch::error`] (and the builder goes
/// on without effect), so a `const` description can be checked with
/// `const _: () = assert!(D.error().is_none());`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arch {
    name: &'static str,
    tensors: [Shape; MAX_TENSORS],
    n_tensors: usize,
    layers: [Layer; MAX_LAYERS],
    n_layers: usize,
    input: TensorId,
    outputs: [TensorId; MAX_OUTPUTS],
    n_outputs: usize,
    error: Option<ArchError>,
}

// Every index below is checked against the array's length (or a count kept
// below it) just before use; in const evaluation an out-of-bounds index would
// be a build error, never a run-time panic.
#[allow(clippy::indexing_slicing)]
impl Arch {
    /// An empty description whose graph input has `shape`.
    #[must_use]
    pub const fn new(name: &'static str, input: Shape) -> Self {
        let mut arch = Self {
            name,
            tensors: [EMPTY_SHAPE; MAX_TENSORS],
            n_tensors: 1,
            layers: [EMPTY_LAYER; MAX_LAYERS],
            n_layers: 0,
            input: 0,
            outputs: [0; MAX_OUTPUTS],
            n_outputs: 0,
            error: None,
        };
        arch.tensors[0] = input;
        if input.n != 1 {
            arch.error = Some(ArchError::Shape);
        }
        arch
    }

    const fn fail(&mut self, e: ArchError) -> TensorId {
        if self.error.is_none() {
            self.error = Some(e);
        }
        0
    }

    /// Shape of tensor `t` (a zero shape for an unknown id).
    #[must_use]
    pub const fn shape(&self, t: TensorId) -> Shape {
        if (t as usize) < self.n_tensors { self.tensors[t as usize] } else { EMPTY_SHAPE }
    }

    const fn known(&self, t: TensorId) -> bool {
        (t as usize) < self.n_tensors
    }

    const fn push(&mut self, op: Op, inputs: &[TensorId], output: Shape) -> TensorId {
        if self.error.is_some() {
            return 0;
        }
        if self.n_tensors >= MAX_TENSORS || self.n_layers >= MAX_LAYERS || inputs.len() > MAX_INPUTS {
            return self.fail(ArchError::Capacity);
        }
        if output.n == 0 || output.h == 0 || output.w == 0 || output.c == 0 {
            return self.fail(ArchError::Shape);
        }
        let id = self.n_tensors as TensorId;
        self.tensors[self.n_tensors] = output;
        self.n_tensors += 1;
        let mut layer = Layer { op, inputs: [0; MAX_INPUTS], n_inputs: inputs.len() as u8, output: id };
        let mut i = 0;
        while i < inputs.len() {
            if !self.known(inputs[i]) {
                return self.fail(ArchError::UnknownTensor);
            }
            layer.inputs[i] = inputs[i];
            i += 1;
        }
        self.layers[self.n_layers] = layer;
        self.n_layers += 1;
        id
    }

    /// A convolution to `out_channels` with "same" padding.
    #[allow(clippy::too_many_arguments, reason = "mirrors the fields of Op::Conv2d one for one")]
    pub const fn conv(
        &mut self,
        x: TensorId,
        out_channels: usize,
        kernel: u8,
        stride: u8,
        dilation: u8,
        fused: Fused,
        batch_norm: bool,
    ) -> TensorId {
        if kernel == 0 || stride == 0 || dilation == 0 || kernel.is_multiple_of(2) {
            return self.fail(ArchError::Parameter);
        }
        let s = self.shape(x);
        let span = (kernel as usize - 1) * dilation as usize + 1;
        let pad = (span - 1) / 2;
        if s.h + 2 * pad < span || s.w + 2 * pad < span {
            return self.fail(ArchError::Shape);
        }
        let oh = (s.h + 2 * pad - span) / stride as usize + 1;
        let ow = (s.w + 2 * pad - span) / stride as usize + 1;
        let op = Op::Conv2d { kernel, stride, dilation, fused, batch_norm };
        self.push(op, &[x], Shape::new(1, oh, ow, out_channels))
    }

    /// A transposed convolution to `out_channels`, output extent
    /// `input * stride` (requires `kernel >= stride`).
    pub const fn transpose_conv(
        &mut self,
        x: TensorId,
        out_channels: usize,
        kernel: u8,
        stride: u8,
        fused: Fused,
        batch_norm: bool,
    ) -> TensorId {
        if kernel == 0 || stride == 0 || kernel < stride {
            return self.fail(ArchError::Parameter);
        }
        let s = self.shape(x);
        let op = Op::TransposeConv2d { kernel, stride, fused, batch_norm };
        self.push(op, &[x], Shape::new(1, s.h * stride as usize, s.w * stride as usize, out_channels))
    }

    /// A fully connected layer to `outputs` values.
    pub const fn fully_connected(&mut self, x: TensorId, outputs: usize, fused: Fused) -> TensorId {
        self.push(Op::FullyConnected { fused }, &[x], Shape::new(1, 1, 1, outputs))
    }

    /// Efficient Channel Attention (shape preserved).
    pub const fn eca(&mut self, x: TensorId, kernel: u8) -> TensorId {
        if kernel.is_multiple_of(2) {
            return self.fail(ArchError::Parameter);
        }
        let s = self.shape(x);
        self.push(Op::Eca { kernel }, &[x], s)
    }

    /// `a + b` (same shapes).
    pub const fn add(&mut self, a: TensorId, b: TensorId, fused: Fused) -> TensorId {
        let (sa, sb) = (self.shape(a), self.shape(b));
        if sa.h != sb.h || sa.w != sb.w || sa.c != sb.c {
            return self.fail(ArchError::Shape);
        }
        self.push(Op::Add { fused }, &[a, b], sa)
    }

    /// Concatenation of `parts` along channels.
    pub const fn concat(&mut self, parts: &[TensorId]) -> TensorId {
        if parts.is_empty() {
            return self.fail(ArchError::Parameter);
        }
        let first = self.shape(parts[0]);
        let mut channels = 0;
        let mut i = 0;
        while i < parts.len() {
            let s = self.shape(parts[i]);
            if s.h != first.h || s.w != first.w {
                return self.fail(ArchError::Shape);
            }
            channels += s.c;
            i += 1;
        }
        self.push(Op::Concat, parts, Shape::new(1, first.h, first.w, channels))
    }

    /// Logistic sigmoid (shape preserved).
    pub const fn sigmoid(&mut self, x: TensorId) -> TensorId {
        let s = self.shape(x);
        self.push(Op::Sigmoid, &[x], s)
    }

    /// A max pool (no padding): output extent `(input − window) / stride + 1`.
    pub const fn max_pool(&mut self, x: TensorId, window: u8, stride: u8) -> TensorId {
        if window == 0 || stride == 0 {
            return self.fail(ArchError::Parameter);
        }
        let s = self.shape(x);
        let k = window as usize;
        if s.h < k || s.w < k {
            return self.fail(ArchError::Shape);
        }
        let (oh, ow) = ((s.h - k) / stride as usize + 1, (s.w - k) / stride as usize + 1);
        self.push(Op::MaxPool { window, stride }, &[x], Shape::new(1, oh, ow, s.c))
    }

    /// scSE attention (shape preserved); `reduction` must divide the
    /// channels.
    pub const fn scse(&mut self, x: TensorId, reduction: u8) -> TensorId {
        let s = self.shape(x);
        if reduction == 0 || !s.c.is_multiple_of(reduction as usize) {
            return self.fail(ArchError::Parameter);
        }
        self.push(Op::Scse { reduction }, &[x], s)
    }

    /// The implicit feature pyramid's query at `factor` times the input's
    /// resolution with `frequencies` Fourier frequencies (at most
    /// [`crate::kernels::reference::implicit::MAX_FREQUENCIES`]).
    pub const fn implicit_query(&mut self, x: TensorId, factor: u8, frequencies: u8) -> TensorId {
        if factor == 0 || frequencies as usize > crate::kernels::reference::implicit::MAX_FREQUENCIES {
            return self.fail(ArchError::Parameter);
        }
        let s = self.shape(x);
        let c = crate::kernels::reference::implicit::output_channels(s.c, frequencies as usize);
        let f = factor as usize;
        self.push(Op::ImplicitQuery { factor, frequencies }, &[x], Shape::new(1, s.h * f, s.w * f, c))
    }

    /// Bilinear upsampling by `factor` (half-pixel centres).
    pub const fn resize_bilinear(&mut self, x: TensorId, factor: u8) -> TensorId {
        if factor == 0 {
            return self.fail(ArchError::Parameter);
        }
        let s = self.shape(x);
        let f = factor as usize;
        self.push(Op::ResizeBilinear { factor }, &[x], Shape::new(1, s.h * f, s.w * f, s.c))
    }

    /// Marks `t` as a graph output.
    pub const fn output(&mut self, t: TensorId) {
        if self.n_outputs >= MAX_OUTPUTS {
            self.fail(ArchError::Capacity);
            return;
        }
        if !self.known(t) {
            self.fail(ArchError::UnknownTensor);
            return;
        }
        self.outputs[self.n_outputs] = t;
        self.n_outputs += 1;
    }

    /// The first error met while building, if any.
    #[must_use]
    pub const fn error(&self) -> Option<ArchError> {
        self.error
    }

    /// `Ok` when the description is well formed.
    pub const fn check(&self) -> Result<(), ArchError> {
        match self.error {
            Some(e) => Err(e),
            None if self.n_outputs == 0 => Err(ArchError::Parameter),
            None => Ok(()),
        }
    }

    /// The description's name.
    #[must_use]
    pub const fn name(&self) -> &'static str {
        self.name
    }

    /// Number of tensors (ids `0..n`).
    #[must_use]
    pub const fn tensor_count(&self) -> usize {
        self.n_tensors
    }

    /// The graph input (always tensor 0).
    #[must_use]
    pub const fn input(&self) -> TensorId {
        self.input
    }

    /// The layers in execution order.
    #[must_use]
    pub fn layers(&self) -> &[Layer] {
        self.layers.get(..self.n_layers).unwrap_or(&[])
    }

    /// Number of layers.
    #[must_use]
    pub const fn layer_count(&self) -> usize {
        self.n_layers
    }

    /// Layer `i` (an empty concat past the end).
    #[must_use]
    pub const fn layer(&self, i: usize) -> Layer {
        if i < self.n_layers { self.layers[i] } else { EMPTY_LAYER }
    }

    /// The graph outputs.
    #[must_use]
    pub fn outputs(&self) -> &[TensorId] {
        self.outputs.get(..self.n_outputs).unwrap_or(&[])
    }

    /// Output `i` (tensor 0 past the end).
    #[must_use]
    pub const fn output_at(&self, i: usize) -> TensorId {
        if i < self.n_outputs { self.outputs[i] } else { 0 }
    }

    /// Number of graph outputs.
    #[must_use]
    pub const fn output_count(&self) -> usize {
        self.n_outputs
    }

    /// Multiply-accumulates of one inference.
    #[must_use]
    pub const fn macs(&self) -> u64 {
        let mut total = 0u64;
        let mut i = 0;
        while i < self.n_layers {
            total += self.layer_macs(i);
            i += 1;
        }
        total
    }

    /// Multiply-accumulates of layer `i`.
    #[must_use]
    pub const fn layer_macs(&self, i: usize) -> u64 {
        let l = self.layer(i);
        let x = self.shape(l.inputs[0]);
        let y = self.shape(l.output);
        let out = (y.h * y.w * y.c) as u64;
        match l.op {
            Op::Conv2d { kernel, .. } => out * (kernel as u64 * kernel as u64 * x.c as u64),
            // Every input pixel scatters kernel^2 taps onto out channels.
            Op::TransposeConv2d { kernel, .. } => (x.h * x.w * x.c) as u64 * kernel as u64 * kernel as u64 * y.c as u64,
            Op::FullyConnected { .. } => out * (x.h * x.w * x.c) as u64,
            // Channel convolution plus the per-element scale.
            Op::Eca { kernel } => (y.c as u64) * kernel as u64 + out,
            // Squeeze and excite FCs, the spatial 1x1 convolution and the
            // two gate products.
            Op::Scse { reduction } => {
                let r = (y.c / reduction as usize) as u64;
                2 * r * y.c as u64 + (y.h * y.w * y.c) as u64 + 2 * out
            }
            // Four neighbours, each weighted per output element.
            Op::ResizeBilinear { .. } => 4 * out,
            Op::Add { .. } | Op::Concat | Op::Sigmoid | Op::MaxPool { .. } | Op::ImplicitQuery { .. } => 0,
        }
    }

    /// Parameter bytes of layer `i` as stored in a blob: int8 weights, then
    /// int32 bias, multiplier and shift per output channel; 256-byte tables.
    #[must_use]
    pub const fn layer_parameter_bytes(&self, i: usize) -> usize {
        let l = self.layer(i);
        let x = self.shape(l.inputs[0]);
        let y = self.shape(l.output);
        match l.op {
            Op::Conv2d { kernel, .. } | Op::TransposeConv2d { kernel, .. } => {
                y.c * kernel as usize * kernel as usize * x.c + 12 * y.c
            }
            Op::FullyConnected { .. } => y.c * x.h * x.w * x.c + 12 * y.c,
            Op::Eca { kernel } => kernel as usize + 256 + 4 * 8,
            Op::Add { .. } => 4 * 8,
            Op::Concat => 4 * 2 * l.n_inputs as usize,
            Op::Sigmoid => 256,
            Op::MaxPool { .. } | Op::ResizeBilinear { .. } => 0,
            Op::Scse { reduction } => {
                let r = y.c / reduction as usize;
                (2 * r * y.c + y.c) + 4 * (3 * r + 3 * y.c + 3 + crate::model::blob::SCSE_SCALARS) + 512
            }
            Op::ImplicitQuery { frequencies, .. } => {
                let e = crate::kernels::reference::implicit::encoding_len(frequencies as usize);
                4 * (2 + 2 * y.h + 2 * y.w) + 2 * y.h * e + 2 * y.w * e
            }
        }
    }

    /// 64-bit FNV-1a over the structure (shapes, operators,
    /// hyper-parameters, wiring; not the name). A blob records the hash of
    /// the description it was exported for.
    #[must_use]
    pub const fn hash(&self) -> u64 {
        let mut h = Fnv::new();
        h = h.word(self.n_tensors as u64).word(self.n_layers as u64).word(self.n_outputs as u64);
        let mut t = 0;
        while t < self.n_tensors {
            let s = self.tensors[t];
            h = h.word(s.n as u64).word(s.h as u64).word(s.w as u64).word(s.c as u64);
            t += 1;
        }
        let mut i = 0;
        while i < self.n_layers {
            let l = self.layers[i];
            h = h.word(l.op.tag() as u64).word(l.output as u64).word(l.n_inputs as u64);
            let mut k = 0;
            while k < l.n_inputs as usize {
                h = h.word(l.inputs[k] as u64);
                k += 1;
            }
            let (a, b, c, d) = match l.op {
                Op::Conv2d { kernel, stride, dilation, fused, batch_norm } => {
                    (kernel, stride, dilation, fused as u8 | (batch_norm as u8) << 1)
                }
                Op::TransposeConv2d { kernel, stride, fused, batch_norm } => {
                    (kernel, stride, 0, fused as u8 | (batch_norm as u8) << 1)
                }
                Op::FullyConnected { fused } | Op::Add { fused } => (0, 0, 0, fused as u8),
                Op::Eca { kernel } => (kernel, 0, 0, 0),
                Op::MaxPool { window, stride } => (window, stride, 0, 0),
                Op::Scse { reduction } => (reduction, 0, 0, 0),
                Op::ImplicitQuery { factor, frequencies } => (factor, frequencies, 0, 0),
                Op::ResizeBilinear { factor } => (factor, 0, 0, 0),
                Op::Concat | Op::Sigmoid => (0, 0, 0, 0),
            };
            h = h.word(a as u64).word(b as u64).word(c as u64).word(d as u64);
            i += 1;
        }
        let mut o = 0;
        while o < self.n_outputs {
            h = h.word(self.outputs[o] as u64);
            o += 1;
        }
        h.0
    }
}

/// FNV-1a, 64-bit, over little-endian words.
struct Fnv(u64);

impl Fnv {
    const fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    const fn word(self, w: u64) -> Self {
        let mut h = self.0;
        let mut i = 0;
        while i < 8 {
            h ^= (w >> (8 * i)) & 0xff;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
            i += 1;
        }
        Self(h)
    }
}
