//! Validation of a blob against its description, and the int8 executor.
//!
//! [`ValidatedModel::new`] checks everything once (the tflite-micro
//! Prepare/Eval split, made total): the blob's structure and CRCs, every
//! parameter's range, and then runs the model once on a zero input in the
//! caller's arena. Kernel checks depend only on shapes and parameters, never
//! on data, so once that run succeeds every later [`ValidatedModel::run`]
//! with the same description succeeds too; its `Result` can only report a
//! wrong-sized arena or input.

use core::ops::Range;

use super::arch::{Arch, Fused, MAX_LAYERS, MAX_TENSORS, Op};
use super::blob::{self, CRC32, DType, EntrySpec, MAX_ENTRIES, ModelError, Role, SCSE_SCALARS};
use super::bytes;
use super::plan::Plan;
use crate::kernels::Geometry;
use crate::kernels::reference::implicit::encoding_len;
use crate::kernels::reference::resize::ResizeBilinearParams;
use crate::kernels::reference::{
    self as k, AddParams, AxisTable, ConcatInput, ConvParams, ConvWeights, EcaParams, FullyConnectedParams,
    ImplicitQueryParams, Lut, MulParams, PoolParams, ScseParams,
};
use crate::layout::{Shape, Tensor, TensorMut};
use crate::quant::{Activation, Requant, Requantization};

/// Quantisation of one activation tensor: `real = scale * (q - zero_point)`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TensorQuant {
    /// Scale (finite, `> 0`).
    pub scale: f32,
    /// Zero point (`-128..=127`).
    pub zero_point: i32,
}

impl TensorQuant {
    /// `scale * (q - zero_point)`.
    #[must_use]
    pub fn dequantize(&self, q: i8) -> f32 {
        self.scale * (i32::from(q) - self.zero_point) as f32
    }
}

/// The parameters of one layer, borrowed from the blob.
#[derive(Debug, Clone, Copy)]
enum LayerParams<'a> {
    None,
    Dense { weights: &'a [i8], bias: &'a [i32], multipliers: &'a [i32], shifts: &'a [i32] },
    Eca { filter: &'a [i8], params: &'a [i32], table: &'a [i8] },
    Scalars(&'a [i32]),
    Table(&'a [i8]),
    Scse { weights: &'a [i8], params: &'a [i32], tables: &'a [i8] },
    Implicit { params: &'a [i32], rows: &'a [i8], cols: &'a [i8] },
}

/// Splits `n` elements off the front of `rest`.
fn split<'a, T>(rest: &mut &'a [T], n: usize) -> Result<&'a [T], ModelError> {
    let (head, tail) = rest.split_at_checked(n).ok_or(ModelError::Parameter)?;
    *rest = tail;
    Ok(head)
}

/// Dense weights `[out, 1, 1, depth]` with per-channel requantisation.
fn dense<'a>(
    weights: &'a [i8],
    out: usize,
    depth: usize,
    params: &mut &'a [i32],
) -> Result<ConvWeights<'a>, ModelError> {
    let bias = split(params, out)?;
    let multipliers = split(params, out)?;
    let shifts = split(params, out)?;
    Ok(ConvWeights {
        filter: Tensor::new(Shape::new(out, 1, 1, depth), weights)?,
        bias: Some(bias),
        requant: Requantization::PerChannel { multipliers, shifts },
    })
}

/// What [`verify_blob`] found: an intact blob's
/// whole-blob CRC-32 (stored and recomputed, equal) and its length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BlobIntegrity {
    /// The whole-blob CRC-32 (ISO-HDLC).
    pub crc: u32,
    /// Bytes checked.
    pub len: usize,
}

/// CRC-32 of `bytes`, read with volatile loads (in 64-byte chunks) so that
/// the compiler cannot reuse what an earlier pass read: the point is to see
/// what the memory holds now.
fn volatile_crc(bytes: &[u8]) -> u32 {
    let mut digest = blob::CRC32.digest();
    let mut chunk = [0u8; 64];
    for part in bytes.chunks(chunk.len()) {
        let n = part.len();
        for (dst, src) in chunk.iter_mut().zip(part) {
            // SAFETY: `src` is a valid `&u8`; a volatile read of it is a read.
            *dst = unsafe { core::ptr::read_volatile(src) };
        }
        digest.update(chunk.get(..n).unwrap_or(&[]));
    }
    digest.finalize()
}

fn stored_u32(blob: &[u8], at: usize) -> Result<u32, ModelError> {
    match blob.get(at..at + 4) {
        Some(&[a, b, c, d]) => Ok(u32::from_le_bytes([a, b, c, d])),
        _ => Err(ModelError::Length),
    }
}

/// Re-reads a blob that validated earlier (at boot) and checks its header
/// CRC and its whole-blob CRC against the bytes in memory now: the
/// in-flight integrity check against a bit flipped in flash or RAM after
/// boot, as cFS's checksum application does for its tables. The whole-blob
/// CRC-32 covers every byte and detects any error of up to 32 bits in a row.
/// One CRC pass over the blob (volatile reads), no inference.
///
/// # Errors
/// [`ModelError::Length`], [`ModelError::HeaderCrc`] or
/// [`ModelError::BlobCrc`] if anything changed.
pub fn verify_blob(blob: &[u8]) -> Result<BlobIntegrity, ModelError> {
    let [stored, computed] = blob_crcs(blob)?;
    if stored != computed {
        return Err(ModelError::BlobCrc);
    }
    Ok(BlobIntegrity { crc: stored, len: blob.len() })
}

/// The whole-blob CRC-32 a blob stores and the one its bytes have now
/// (volatile reads), for a report that shows both; see [`verify_blob`].
///
/// # Errors
/// [`ModelError::Length`] if the length field no longer matches,
/// [`ModelError::HeaderCrc`] if the header changed.
pub fn blob_crcs(blob: &[u8]) -> Result<[u32; 2], ModelError> {
    let len = blob.len();
    if len < blob::HEADER_LEN + 4 || stored_u32(blob, 36)? as usize != len {
        return Err(ModelError::Length);
    }
    if volatile_crc(blob.get(..44).ok_or(ModelError::Length)?) != stored_u32(blob, 44)? {
        return Err(ModelError::HeaderCrc);
    }
    Ok([stored_u32(blob, len - 4)?, volatile_crc(blob.get(..len - 4).ok_or(ModelError::Length)?)])
}

/// A blob proven to fit its description: evaluation needs no further
/// checks.
#[derive(Debug, Clone)]
pub struct ValidatedModel<'a> {
    arch: &'a Arch,
    blob: &'a [u8],
    plan: Plan,
    quant: [TensorQuant; MAX_TENSORS],
    layers: [LayerParams<'a>; MAX_LAYERS],
}

fn entry_bytes<'a>(blob: &'a [u8], offset: usize, spec: &EntrySpec) -> Result<&'a [u8], ModelError> {
    let len = (spec.count as usize).checked_mul(spec.dtype.size()).ok_or(ModelError::Layout)?;
    blob.get(offset..offset.checked_add(len).ok_or(ModelError::Layout)?).ok_or(ModelError::Layout)
}

fn requant(multiplier: i32, shift: i32) -> Result<Requant, ModelError> {
    Requant::new(multiplier, shift).map_err(|_| ModelError::Parameter)
}

fn pair(p: &[i32], i: usize) -> Result<Requant, ModelError> {
    match (p.get(2 * i), p.get(2 * i + 1)) {
        (Some(&m), Some(&s)) => requant(m, s),
        _ => Err(ModelError::Parameter),
    }
}

fn scalar(p: &[i32], i: usize) -> Result<i32, ModelError> {
    p.get(i).copied().ok_or(ModelError::Parameter)
}

/// Scalar `i` of `p` as a zero point: an int8 value, so that its negation
/// (a kernel's input offset) cannot overflow; anything else in the blob is
/// a bad parameter.
fn zero_point(p: &[i32], i: usize) -> Result<i32, ModelError> {
    scalar(p, i).and_then(|z| if i8::try_from(z).is_ok() { Ok(z) } else { Err(ModelError::Parameter) })
}

fn table(t: &[i8]) -> Result<Lut, ModelError> {
    let t: [i8; 256] = t.try_into().map_err(|_| ModelError::Parameter)?;
    Ok(Lut::from_table(t))
}

impl<'a> ValidatedModel<'a> {
    /// Validates `blob` for `arch`, using `arena` (at least
    /// [`Plan::arena_len`] bytes) for one evaluation on a zero input.
    ///
    /// Truncating, extending or flipping any bit of a valid blob makes this
    /// return an error (the whole-blob CRC covers every byte).
    pub fn new(arch: &'a Arch, blob: &'a [u8], arena: &mut [i8]) -> Result<Self, ModelError> {
        arch.check().map_err(|_| ModelError::Arch)?;
        let header = blob::parse_header(blob)?;
        if header.arch_hash != arch.hash() {
            return Err(ModelError::ArchHash);
        }
        if !(blob.as_ptr() as usize).is_multiple_of(4) {
            return Err(ModelError::Misaligned);
        }
        let mut specs = [EntrySpec { layer: 0, role: Role::Weights, dtype: DType::I8, count: 0 }; MAX_ENTRIES];
        let n = blob::expected_entries(arch, &mut specs);
        let specs = specs.get(..n).ok_or(ModelError::Table)?;
        if header.entry_count != n {
            return Err(ModelError::Table);
        }
        let mut offsets = [0usize; MAX_ENTRIES];
        let (payload_offset, total) = blob::layout(specs, &mut offsets);
        if payload_offset != header.payload_offset || total != header.total_len {
            return Err(ModelError::Layout);
        }

        let mut model = Self {
            arch,
            blob,
            plan: Plan::new(arch),
            quant: [TensorQuant { scale: 1.0, zero_point: 0 }; MAX_TENSORS],
            layers: [LayerParams::None; MAX_LAYERS],
        };
        let mut entries = specs.iter().zip(offsets.iter()).enumerate();
        let mut next = |want: Role| -> Result<&'a [u8], ModelError> {
            let (i, (spec, &offset)) = entries.next().ok_or(ModelError::Table)?;
            let stored = blob::stored_entry(blob, i)?;
            if stored.spec != *spec || spec.role != want {
                return Err(ModelError::Table);
            }
            if stored.offset != offset {
                return Err(ModelError::Layout);
            }
            let bytes = entry_bytes(blob, offset, spec)?;
            if CRC32.checksum(bytes) != stored.crc {
                return Err(ModelError::EntryCrc);
            }
            Ok(bytes)
        };
        let ints = |b: &'a [u8]| bytes::as_i32(b).ok_or(ModelError::Misaligned);

        let scales = bytes::as_f32(next(Role::Scales)?).ok_or(ModelError::Misaligned)?;
        let zero_points = ints(next(Role::ZeroPoints)?)?;
        for ((slot, &scale), &zero_point) in model.quant.iter_mut().zip(scales).zip(zero_points) {
            if !(scale.is_finite() && scale > 0.0 && (-128..=127).contains(&zero_point)) {
                return Err(ModelError::Parameter);
            }
            *slot = TensorQuant { scale, zero_point };
        }

        for (slot, layer) in model.layers.iter_mut().zip(arch.layers()) {
            *slot = match layer.op {
                Op::Conv2d { .. } | Op::TransposeConv2d { .. } | Op::FullyConnected { .. } => {
                    let weights = bytes::as_i8(next(Role::Weights)?);
                    let bias = ints(next(Role::Bias)?)?;
                    let multipliers = ints(next(Role::Multiplier)?)?;
                    let shifts = ints(next(Role::Shift)?)?;
                    for (&m, &s) in multipliers.iter().zip(shifts) {
                        requant(m, s)?;
                    }
                    LayerParams::Dense { weights, bias, multipliers, shifts }
                }
                Op::Eca { .. } => {
                    let filter = bytes::as_i8(next(Role::Weights)?);
                    let params = ints(next(Role::Params)?)?;
                    let table = bytes::as_i8(next(Role::Table)?);
                    requant(scalar(params, 1)?, scalar(params, 2)?)?;
                    requant(scalar(params, 4)?, scalar(params, 5)?)?;
                    LayerParams::Eca { filter, params, table }
                }
                Op::Add { .. } => {
                    let params = ints(next(Role::Params)?)?;
                    pair(params, 0)?;
                    pair(params, 1)?;
                    requant(scalar(params, 5)?, scalar(params, 6)?)?;
                    if !(0..=22).contains(&scalar(params, 4)?) {
                        return Err(ModelError::Parameter);
                    }
                    LayerParams::Scalars(params)
                }
                Op::Concat => {
                    let params = ints(next(Role::Params)?)?;
                    for i in 0..layer.inputs().len() {
                        pair(params, i)?;
                    }
                    LayerParams::Scalars(params)
                }
                Op::Sigmoid => LayerParams::Table(bytes::as_i8(next(Role::Table)?)),
                // Pools and resizes keep the quantisation: a blob that gives
                // the output another one would be read wrongly downstream.
                Op::MaxPool { .. } | Op::ResizeBilinear { .. } => {
                    let same = |t: u8| model.quant.get(usize::from(t)).map(|q| (q.scale.to_bits(), q.zero_point));
                    if same(layer.output) != layer.inputs().first().and_then(|&t| same(t)) {
                        return Err(ModelError::Parameter);
                    }
                    LayerParams::None
                }
                Op::Scse { .. } => LayerParams::Scse {
                    weights: bytes::as_i8(next(Role::Weights)?),
                    params: ints(next(Role::Params)?)?,
                    tables: bytes::as_i8(next(Role::Table)?),
                },
                Op::ImplicitQuery { .. } => LayerParams::Implicit {
                    params: ints(next(Role::Params)?)?,
                    rows: bytes::as_i8(next(Role::Table)?),
                    cols: bytes::as_i8(next(Role::Table)?),
                },
            };
        }
        // The validation run: every kernel sees its real shapes and
        // parameters once.
        let input_len = arch.shape(arch.input()).elements()?;
        let arena_len = model.plan.arena_len();
        let input_range = model.plan.tensor(arch.input());
        arena.get_mut(..arena_len).ok_or(ModelError::Arena)?.fill(0);
        if input_range.len() != input_len {
            return Err(ModelError::Arch);
        }
        model.execute(arena)?;
        Ok(model)
    }

    /// The description.
    #[must_use]
    pub fn arch(&self) -> &'a Arch {
        self.arch
    }

    /// Checks the blob this model was validated from again; see
    /// [`verify_blob`].
    ///
    /// # Errors
    /// As [`verify_blob`]; the model must not be used after an error.
    pub fn verify_integrity(&self) -> Result<BlobIntegrity, ModelError> {
        verify_blob(self.blob)
    }

    /// The memory plan.
    #[must_use]
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Quantisation of tensor `t`.
    #[must_use]
    pub fn quant(&self, t: u8) -> TensorQuant {
        self.quant.get(usize::from(t)).copied().unwrap_or(TensorQuant { scale: 1.0, zero_point: 0 })
    }

    /// The arena slice of the graph input, to fill before [`Self::run`].
    pub fn input_mut<'b>(&self, arena: &'b mut [i8]) -> Result<&'b mut [i8], ModelError> {
        arena.get_mut(self.plan.tensor(self.arch.input())).ok_or(ModelError::Arena)
    }

    /// Graph output `i` after [`Self::run`].
    pub fn output<'b>(&self, arena: &'b [i8], i: usize) -> Result<&'b [i8], ModelError> {
        let t = *self.arch.outputs().get(i).ok_or(ModelError::Arch)?;
        arena.get(self.plan.tensor(t)).ok_or(ModelError::Arena)
    }

    /// Quantisation of graph output `i`.
    #[must_use]
    pub fn output_quant(&self, i: usize) -> TensorQuant {
        self.quant(self.arch.outputs().get(i).copied().unwrap_or(0))
    }

    /// Runs the network on the input already in the arena (see
    /// [`Self::input_mut`]); outputs are read with [`Self::output`].
    pub fn run(&self, arena: &mut [i8]) -> Result<(), ModelError> {
        if arena.len() < self.plan.arena_len() {
            return Err(ModelError::Arena);
        }
        self.execute(arena)
    }

    /// Copies `input` into the arena and runs.
    pub fn run_on(&self, arena: &mut [i8], input: &[i8]) -> Result<(), ModelError> {
        let slot = self.input_mut(arena)?;
        if slot.len() != input.len() {
            return Err(ModelError::Input);
        }
        slot.copy_from_slice(input);
        self.run(arena)
    }

    /// [`Self::run`], calling `observe(layer, output)` after each layer
    /// with that layer's output tensor (for per-layer parity checks).
    pub fn run_observed(&self, arena: &mut [i8], mut observe: impl FnMut(usize, &[i8])) -> Result<(), ModelError> {
        if arena.len() < self.plan.arena_len() {
            return Err(ModelError::Arena);
        }
        for (i, (layer, params)) in self.arch.layers().iter().zip(&self.layers).enumerate() {
            self.layer(arena, i, layer, params)?;
            observe(i, arena.get(self.plan.tensor(layer.output)).ok_or(ModelError::Arena)?);
        }
        Ok(())
    }

    fn execute(&self, arena: &mut [i8]) -> Result<(), ModelError> {
        for (i, (layer, params)) in self.arch.layers().iter().zip(&self.layers).enumerate() {
            self.layer(arena, i, layer, params)?;
        }
        Ok(())
    }

    fn layer(
        &self,
        arena: &mut [i8],
        i: usize,
        layer: &super::Layer,
        params: &LayerParams<'_>,
    ) -> Result<(), ModelError> {
        let end = arena.len();
        let empty = end..end;
        let ins = layer.inputs();
        let range = |slot: usize| -> Range<usize> { ins.get(slot).map_or(empty.clone(), |&t| self.plan.tensor(t)) };
        let ranges = [range(0), range(1), range(2), range(3), self.plan.tensor(layer.output), self.plan.scratch(i)];
        let [a, b, c, d, out, scratch] = arena.get_disjoint_mut(ranges).map_err(|_| ModelError::Arena)?;
        let inputs = [&*a, &*b, &*c, &*d];
        let shape = |t: u8| self.arch.shape(t);
        let zp = |t: u8| self.quant(t).zero_point;
        let x_id = ins.first().copied().unwrap_or(0);
        let x = Tensor::new(shape(x_id), inputs[0])?;
        let y_id = layer.output;
        let y = TensorMut::new(shape(y_id), out)?;
        let clamp = |fused: Fused| -> Result<Activation, ModelError> {
            Ok(match fused {
                Fused::Relu => Activation::relu(zp(y_id))?,
                Fused::None => Activation::NONE,
            })
        };
        match (layer.op, *params) {
            (
                Op::Conv2d { kernel, stride, dilation, fused, .. },
                LayerParams::Dense { weights, bias, multipliers, shifts },
            ) => {
                let (kernel, stride, dilation) = (usize::from(kernel), usize::from(stride), usize::from(dilation));
                let pad = dilation * (kernel - 1) / 2;
                let w = ConvWeights {
                    filter: Tensor::new(Shape::new(shape(y_id).c, kernel, kernel, shape(x_id).c), weights)?,
                    bias: Some(bias),
                    requant: Requantization::PerChannel { multipliers, shifts },
                };
                let geometry = Geometry {
                    stride_h: stride,
                    stride_w: stride,
                    pad_h: pad,
                    pad_w: pad,
                    dilation_h: dilation,
                    dilation_w: dilation,
                };
                let p = ConvParams {
                    geometry,
                    input_offset: -zp(x_id),
                    output_offset: zp(y_id),
                    activation: clamp(fused)?,
                };
                crate::kernels::optimized::conv2d(x, &w, &p, y)?;
            }
            (
                Op::TransposeConv2d { kernel, stride, fused, .. },
                LayerParams::Dense { weights, bias, multipliers, shifts },
            ) => {
                let (kernel, stride) = (usize::from(kernel), usize::from(stride));
                let w = ConvWeights {
                    filter: Tensor::new(Shape::new(shape(y_id).c, kernel, kernel, shape(x_id).c), weights)?,
                    bias: Some(bias),
                    requant: Requantization::PerChannel { multipliers, shifts },
                };
                let p = ConvParams {
                    geometry: Geometry::strided(stride, 0),
                    input_offset: -zp(x_id),
                    output_offset: zp(y_id),
                    activation: clamp(fused)?,
                };
                crate::kernels::optimized::transpose_conv2d(x, &w, &p, y)?;
            }
            (Op::FullyConnected { fused }, LayerParams::Dense { weights, bias, multipliers, shifts }) => {
                let xs = shape(x_id);
                let w = ConvWeights {
                    filter: Tensor::new(Shape::new(shape(y_id).c, xs.h, xs.w, xs.c), weights)?,
                    bias: Some(bias),
                    requant: Requantization::PerChannel { multipliers, shifts },
                };
                let p = FullyConnectedParams {
                    input_offset: -zp(x_id),
                    filter_offset: 0,
                    output_offset: zp(y_id),
                    activation: clamp(fused)?,
                };
                crate::kernels::optimized::fully_connected(x, &w, &p, y)?;
            }
            (Op::Eca { .. }, LayerParams::Eca { filter, params, table: t }) => {
                let gate = table(t)?;
                let p = EcaParams {
                    input_offset: -zp(x_id),
                    filter,
                    bias: Some(scalar(params, 0)?),
                    conv_requant: requant(scalar(params, 1)?, scalar(params, 2)?)?,
                    conv_output_offset: zero_point(params, 3)?,
                    gate: &gate,
                    scale: MulParams {
                        input1_offset: -zp(x_id),
                        input2_offset: -zero_point(params, 6)?,
                        output: requant(scalar(params, 4)?, scalar(params, 5)?)?,
                        output_offset: zp(y_id),
                        activation: Activation::NONE,
                    },
                };
                k::eca(x, &p, scratch, y)?;
            }
            (Op::Add { fused }, LayerParams::Scalars(p)) => {
                let b_id = ins.get(1).copied().unwrap_or(0);
                let ap = AddParams {
                    input1_offset: -zp(x_id),
                    input1: pair(p, 0)?,
                    input2_offset: -zp(b_id),
                    input2: pair(p, 1)?,
                    left_shift: u32::try_from(scalar(p, 4)?).map_err(|_| ModelError::Parameter)?,
                    output: requant(scalar(p, 5)?, scalar(p, 6)?)?,
                    output_offset: zp(y_id),
                    activation: clamp(fused)?,
                };
                crate::kernels::optimized::add(inputs[0], inputs[1], &ap, y.into_data())?;
            }
            (Op::Concat, LayerParams::Scalars(p)) => {
                let mut parts = [ConcatInput { tensor: x, input_offset: 0, requant: Requant::IDENTITY }; 4];
                for (j, (slot, &t)) in parts.iter_mut().zip(ins).enumerate() {
                    let data = inputs.get(j).copied().ok_or(ModelError::Arch)?;
                    *slot = ConcatInput {
                        tensor: Tensor::new(shape(t), data)?,
                        input_offset: -zp(t),
                        requant: pair(p, j)?,
                    };
                }
                k::concat_channels(parts.get(..ins.len()).ok_or(ModelError::Arch)?, zp(y_id), y)?;
            }
            (Op::Sigmoid, LayerParams::Table(t)) => {
                table(t)?.apply(inputs[0], y.into_data())?;
            }
            (Op::MaxPool { window, stride }, LayerParams::None) => {
                let (window, stride) = (usize::from(window), usize::from(stride));
                let p = PoolParams {
                    window_h: window,
                    window_w: window,
                    stride_h: stride,
                    stride_w: stride,
                    pad_h: 0,
                    pad_w: 0,
                    activation: Activation::NONE,
                };
                k::max_pool(x, &p, y)?;
            }
            (Op::ResizeBilinear { factor }, LayerParams::None) => {
                let f = usize::from(factor);
                k::resize_bilinear(x, &ResizeBilinearParams { factor_h: f, factor_w: f }, y)?;
            }
            (Op::Scse { reduction }, LayerParams::Scse { weights, params, tables }) => {
                let c = shape(x_id).c;
                let r = c / usize::from(reduction).max(1);
                let mut w = weights;
                let mut p = params;
                let squeeze = dense(split(&mut w, r * c)?, r, c, &mut p)?;
                let excite = dense(split(&mut w, c * r)?, c, r, &mut p)?;
                let spatial = dense(split(&mut w, c)?, 1, c, &mut p)?;
                let v = split(&mut p, SCSE_SCALARS)?;
                let at = |i: usize| scalar(v, i);
                let zp_at = |i: usize| zero_point(v, i);
                let rq = |i: usize| -> Result<Requant, ModelError> { requant(at(i)?, at(i + 1)?) };
                let channel_gate = table(tables.get(..256).ok_or(ModelError::Parameter)?)?;
                let spatial_gate = table(tables.get(256..).ok_or(ModelError::Parameter)?)?;
                let plain = |input_offset: i32, output_offset: i32| FullyConnectedParams {
                    input_offset,
                    filter_offset: 0,
                    output_offset,
                    activation: Activation::NONE,
                };
                let (zp_x, zp_squeezed) = (zp(x_id), zp_at(0)?);
                let p = ScseParams {
                    squeeze,
                    squeeze_params: FullyConnectedParams {
                        activation: Activation::relu(zp_squeezed)?,
                        ..plain(-zp_x, zp_squeezed)
                    },
                    excite,
                    excite_params: plain(-zp_squeezed, zp_at(1)?),
                    channel_gate: &channel_gate,
                    channel_scale: MulParams {
                        input1_offset: -zp_x,
                        input2_offset: -zp_at(2)?,
                        output: rq(3)?,
                        output_offset: zp_at(5)?,
                        activation: Activation::NONE,
                    },
                    spatial,
                    spatial_params: ConvParams {
                        geometry: Geometry::UNIT,
                        input_offset: -zp_x,
                        output_offset: zp_at(6)?,
                        activation: Activation::NONE,
                    },
                    spatial_gate: &spatial_gate,
                    spatial_scale: MulParams {
                        input1_offset: -zp_x,
                        input2_offset: -zp_at(7)?,
                        output: rq(8)?,
                        output_offset: zp_at(10)?,
                        activation: Activation::NONE,
                    },
                    combine: AddParams {
                        input1_offset: -zp_at(5)?,
                        input1: rq(11)?,
                        input2_offset: -zp_at(10)?,
                        input2: rq(13)?,
                        left_shift: u32::try_from(at(15)?).map_err(|_| ModelError::Parameter)?,
                        output: rq(16)?,
                        output_offset: zp(y_id),
                        activation: Activation::NONE,
                    },
                };
                crate::kernels::optimized::scse(x, &p, scratch, y)?;
            }
            (Op::ImplicitQuery { factor, frequencies }, LayerParams::Implicit { params, rows, cols }) => {
                let (oh, ow) = (shape(y_id).h, shape(y_id).w);
                let mut p = params;
                let rq = split(&mut p, 2)?;
                let row_index = split(&mut p, 2 * oh)?;
                let col_index = split(&mut p, 2 * ow)?;
                let q = ImplicitQueryParams {
                    factor: usize::from(factor),
                    encoding: encoding_len(usize::from(frequencies)),
                    rows: AxisTable { index: row_index, codes: rows },
                    cols: AxisTable { index: col_index, codes: cols },
                    input_offset: -zp(x_id),
                    requant: pair(rq, 0)?,
                    output_offset: zp(y_id),
                };
                crate::kernels::optimized::implicit_query(x, &q, y)?;
            }
            _ => return Err(ModelError::Table),
        }
        Ok(())
    }
}
