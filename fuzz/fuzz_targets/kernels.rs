//! Arbitrary shapes, parameters and data into every kernel's validated entry
//! point. Properties: nothing panics (overflow checks are on), a kernel
//! that returns an error has not written its output, and the optimised
//! conv2d and transposed conv2d return what the reference ones do.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use orbpose_core::kernels::reference::activation::LutQuant;
use orbpose_core::kernels::reference::{
    self as k, AddParams, ConcatInput, ConvParams, ConvWeights, EcaParams, FullyConnectedParams, Lut, MulParams,
    Padding4, PoolParams, ScseParams,
};
use orbpose_core::kernels::{ConvKernel, Geometry};
use orbpose_core::quant::{self, Requantization};
use orbpose_core::{Activation, KernelError, Requant, Shape, Tensor, TensorMut};

#[derive(Arbitrary, Debug, Clone, Copy)]
enum Op {
    Conv,
    Depthwise,
    Transposed,
    FullyConnected,
    MaxPool,
    AvgPool,
    GlobalAvgPool,
    Add,
    Mul,
    MulBroadcast,
    Pad,
    Concat,
    Clamp,
    Lut,
    Eca,
    Scse,
    QuantizeMultiplier,
}

#[derive(Arbitrary, Debug)]
struct Input {
    op: Op,
    /// Extents: mostly small, 0 included (invalid), sometimes huge.
    dims: [u8; 16],
    /// Raw parameters: offsets, shifts, multipliers, strides...
    ints: [i32; 16],
    /// Off-by-some adjustments to buffer lengths (0 = exact).
    skew: [i8; 4],
    data: Vec<i8>,
}

impl Input {
    fn dim(&self, i: usize) -> usize {
        let b = self.dims[i % 16];
        match b {
            250 => 1 << 14,
            251 => (1 << 14) + 1,
            252 => 1 << 10,
            253 => (1 << 10) + 1,
            _ => usize::from(b % 9),
        }
    }

    fn shape(&self, first: usize) -> Shape {
        Shape::new(self.dim(first), self.dim(first + 1), self.dim(first + 2), self.dim(first + 3))
    }

    fn int(&self, i: usize) -> i32 {
        self.ints[i % 16]
    }

    /// A plausible value most of the time, the raw one otherwise.
    fn offset(&self, i: usize) -> i32 {
        let v = self.int(i);
        if v & 0x100 == 0 { v % 129 } else { v }
    }

    fn small(&self, i: usize) -> usize {
        let v = self.int(i);
        if v & 0x10000 == 0 { (v.unsigned_abs() % 5) as usize } else { v.unsigned_abs() as usize }
    }

    fn requant(&self, i: usize) -> Requant {
        let m = self.int(i);
        let s = self.int(i + 1) % 40;
        Requant::new(m, s).unwrap_or(Requant::new(m.unsigned_abs() as i32 >> 1, s % 31).unwrap_or(Requant::IDENTITY))
    }

    fn activation(&self, i: usize) -> Activation {
        Activation::new(self.int(i) % 200, self.int(i + 1) % 200).unwrap_or(Activation::NONE)
    }

    /// `n` elements (plus a skew) cycled from the fuzz data.
    fn buffer(&self, n: usize, skew: usize) -> Vec<i8> {
        let len = n.saturating_add_signed(isize::from(self.skew[skew % 4] % 3)).min(1 << 16);
        if self.data.is_empty() { vec![0; len] } else { self.data.iter().copied().cycle().take(len).collect() }
    }

    fn buffer_i32(&self, n: usize) -> Vec<i32> {
        (0..n.min(1 << 12)).map(|i| self.int(i) >> (i % 8)).collect()
    }
}

fn len(shape: Shape) -> usize {
    shape.elements().unwrap_or(0).min(1 << 16)
}

/// Runs `f` on a sentinel-filled output; on error the output must be
/// untouched.
fn checked(n: usize, f: impl FnOnce(&mut [i8]) -> Result<(), KernelError>) {
    let mut out = vec![0x5a_i8; n];
    if f(&mut out).is_err() {
        assert!(out.iter().all(|&v| v == 0x5a), "output written before an error");
    }
}

fn run(input: &Input) -> Result<(), KernelError> {
    let is = input.shape(0);
    let fs = input.shape(4);
    let os = input.shape(8);
    let x = input.buffer(len(is), 0);
    let filter = input.buffer(len(fs), 1);
    let bias = input.buffer_i32(fs.n.min(64));
    let mults: Vec<i32> = (0..os.c.min(64)).map(|i| input.int(i).wrapping_abs()).collect();
    let shifts: Vec<i32> = (0..os.c.min(64)).map(|i| input.int(i + 3) % 34).collect();
    let geometry = Geometry {
        stride_h: input.small(0),
        stride_w: input.small(1),
        pad_h: input.small(2),
        pad_w: input.small(3),
        dilation_h: input.small(4),
        dilation_w: input.small(5),
    };
    let act = input.activation(6);
    match input.op {
        Op::Conv | Op::Depthwise | Op::Transposed => {
            let weights = ConvWeights {
                filter: Tensor::new(fs, &filter)?,
                bias: (input.int(9) & 1 == 0).then_some(&bias[..]),
                requant: Requantization::PerChannel { multipliers: &mults, shifts: &shifts },
            };
            let params = ConvParams {
                geometry,
                input_offset: input.offset(10),
                output_offset: input.offset(11),
                activation: act,
            };
            let t = Tensor::new(is, &x)?;
            checked(len(os), |out| {
                let out = TensorMut::new(os, out)?;
                match input.op {
                    Op::Conv => k::conv2d(t, &weights, &params, out),
                    Op::Depthwise => k::depthwise_conv2d(t, &weights, &params, out),
                    _ => k::transpose_conv2d(t, &weights, &params, out),
                }
            });
            // The optimised kernels the executor runs (and the packed
            // windows `conv2d` runs on the DSP extension, here on the
            // instructions' Rust definitions) give the reference's result:
            // the same error, or the same bytes.
            use orbpose_core::kernels::optimized;
            let pairs: &[(ConvKernel, ConvKernel)] = match input.op {
                Op::Conv => &[(k::conv2d, optimized::conv2d), (k::conv2d, optimized::conv2d_im2col)],
                Op::Transposed => &[(k::transpose_conv2d, optimized::transpose_conv2d)],
                _ => &[],
            };
            for &(reference_kernel, optimized_kernel) in pairs {
                let (mut reference, mut optimized) = (vec![0x5a_i8; len(os)], vec![0x5a_i8; len(os)]);
                let expected =
                    TensorMut::new(os, &mut reference).and_then(|out| reference_kernel(t, &weights, &params, out));
                let got =
                    TensorMut::new(os, &mut optimized).and_then(|out| optimized_kernel(t, &weights, &params, out));
                assert_eq!(got, expected, "{:?}: the optimised kernel's result differs from the reference's", input.op);
                assert!(
                    optimized == reference,
                    "{:?}: the optimised kernel's output differs from the reference's",
                    input.op
                );
            }
        }
        Op::FullyConnected => {
            let requant = if input.int(12) & 1 == 0 {
                Requantization::PerTensor(input.requant(13))
            } else {
                Requantization::PerChannel { multipliers: &mults, shifts: &shifts }
            };
            let weights = ConvWeights { filter: Tensor::new(fs, &filter)?, bias: Some(&bias), requant };
            let params = FullyConnectedParams {
                input_offset: input.offset(10),
                filter_offset: input.offset(14),
                output_offset: input.offset(11),
                activation: act,
            };
            let t = Tensor::new(is, &x)?;
            checked(len(os), |out| k::fully_connected(t, &weights, &params, TensorMut::new(os, out)?));
        }
        Op::MaxPool | Op::AvgPool | Op::GlobalAvgPool => {
            let params = PoolParams {
                window_h: fs.h,
                window_w: fs.w,
                stride_h: geometry.stride_h,
                stride_w: geometry.stride_w,
                pad_h: geometry.pad_h,
                pad_w: geometry.pad_w,
                activation: act,
            };
            let t = Tensor::new(is, &x)?;
            checked(len(os), |out| {
                let out = TensorMut::new(os, out)?;
                match input.op {
                    Op::MaxPool => k::max_pool(t, &params, out),
                    Op::AvgPool => k::avg_pool(t, &params, out),
                    _ => k::global_avg_pool(t, out),
                }
            });
        }
        Op::Add | Op::Mul | Op::Clamp => {
            let y = input.buffer(x.len(), 2);
            let n = x.len().saturating_add_signed(isize::from(input.skew[3] % 2));
            checked(n, |out| match input.op {
                Op::Add => {
                    let p = AddParams {
                        input1_offset: input.offset(10),
                        input1: input.requant(0),
                        input2_offset: input.offset(11),
                        input2: input.requant(2),
                        left_shift: input.int(12).unsigned_abs() % 26,
                        output: input.requant(4),
                        output_offset: input.offset(14),
                        activation: act,
                    };
                    k::add(&x, &y, &p, out)
                }
                Op::Mul => {
                    let p = MulParams {
                        input1_offset: input.offset(10),
                        input2_offset: input.offset(11),
                        output: input.requant(4),
                        output_offset: input.offset(14),
                        activation: act,
                    };
                    k::mul(&x, &y, &p, out)
                }
                _ => k::clamp(&x, act, out),
            });
        }
        Op::MulBroadcast => {
            let p = MulParams {
                input1_offset: input.offset(10),
                input2_offset: input.offset(11),
                output: input.requant(4),
                output_offset: input.offset(14),
                activation: act,
            };
            let (a, b) = (Tensor::new(is, &x)?, Tensor::new(fs, &filter)?);
            checked(len(os), |out| k::mul_broadcast(a, b, &p, TensorMut::new(os, out)?));
        }
        Op::Pad => {
            let padding = Padding4 {
                before: [input.small(0), input.small(1), input.small(2), input.small(3)],
                after: [input.small(4), input.small(5), input.small(6), input.small(7)],
            };
            let t = Tensor::new(is, &x)?;
            checked(len(os), |out| k::pad(t, &padding, input.int(8) as i8, TensorMut::new(os, out)?));
        }
        Op::Concat => {
            let parts = [
                ConcatInput { tensor: Tensor::new(is, &x)?, input_offset: input.offset(10), requant: input.requant(0) },
                ConcatInput {
                    tensor: Tensor::new(fs, &filter)?,
                    input_offset: input.offset(11),
                    requant: input.requant(2),
                },
            ];
            checked(len(os), |out| k::concat_channels(&parts, input.offset(14), TensorMut::new(os, out)?));
        }
        Op::Lut | Op::Eca | Op::Scse => {
            let q = LutQuant {
                input_scale: f64::from(input.int(0)) * 1e-6,
                input_zero_point: input.int(1) % 130,
                output_scale: f64::from(input.int(2)) * 1e-6,
                output_zero_point: input.int(3) % 130,
            };
            let lut = Lut::sigmoid(&q).unwrap_or(Lut::from_table([0; 256]));
            let t = Tensor::new(is, &x)?;
            let scratch_len = len(os).saturating_mul(4);
            let mut scratch = vec![0i8; scratch_len];
            let mul = MulParams {
                input1_offset: input.offset(10),
                input2_offset: input.offset(11),
                output: input.requant(4),
                output_offset: input.offset(14),
                activation: act,
            };
            match input.op {
                Op::Lut => checked(x.len(), |out| lut.apply(&x, out)),
                Op::Eca => {
                    let p = EcaParams {
                        input_offset: input.offset(10),
                        filter: &filter[..filter.len().min(9)],
                        bias: Some(input.int(9)),
                        conv_requant: input.requant(6),
                        conv_output_offset: input.offset(12),
                        gate: &lut,
                        scale: mul,
                    };
                    checked(len(os), |out| k::eca(t, &p, &mut scratch, TensorMut::new(os, out)?));
                }
                _ => {
                    let reduced = Shape::new(fs.n, 1, 1, is.c);
                    let w1 = input.buffer(len(reduced), 1);
                    let expand = Shape::new(is.c, 1, 1, fs.n);
                    let w2 = input.buffer(len(expand), 2);
                    let ws = input.buffer(is.c, 3);
                    let fc = FullyConnectedParams {
                        input_offset: input.offset(10),
                        filter_offset: 0,
                        output_offset: input.offset(12),
                        activation: act,
                    };
                    let p = ScseParams {
                        squeeze: ConvWeights {
                            filter: Tensor::new(reduced, &w1)?,
                            bias: None,
                            requant: Requantization::PerTensor(input.requant(6)),
                        },
                        squeeze_params: fc,
                        excite: ConvWeights {
                            filter: Tensor::new(expand, &w2)?,
                            bias: None,
                            requant: Requantization::PerTensor(input.requant(8)),
                        },
                        excite_params: fc,
                        channel_gate: &lut,
                        channel_scale: mul,
                        spatial: ConvWeights {
                            filter: Tensor::new(Shape::new(1, 1, 1, is.c), &ws)?,
                            bias: None,
                            requant: Requantization::PerTensor(input.requant(10)),
                        },
                        spatial_params: ConvParams::new(Geometry::UNIT, input.offset(13), input.offset(15)),
                        spatial_gate: &lut,
                        spatial_scale: mul,
                        combine: AddParams {
                            input1_offset: 0,
                            input1: input.requant(0),
                            input2_offset: 0,
                            input2: input.requant(2),
                            left_shift: input.int(12).unsigned_abs() % 24,
                            output: input.requant(4),
                            output_offset: input.offset(14),
                            activation: act,
                        },
                    };
                    checked(len(os), |out| k::scse(t, &p, &mut scratch, TensorMut::new(os, out)?));
                }
            }
        }
        Op::QuantizeMultiplier => {
            let bits = (i64::from(input.int(0)) << 32) | i64::from(input.int(1) as u32);
            let _ = quant::quantize_multiplier(f64::from_bits(bits as u64));
            let r = input.requant(2);
            let _ = r.apply(input.int(4));
        }
    }
    Ok(())
}

fuzz_target!(|input: Input| {
    let _ = run(&input);
});
