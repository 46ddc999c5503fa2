//! Property tests of `fully_connected`: per-tensor and per-channel
//! requantisation, filter offsets, against a plain i64 reference and a float
//! computation; invalid parameters are errors.
#![allow(clippy::needless_range_loop, reason = "reference loops index the way the definitions are written")]

mod common;

use common::{Data, finish, finish_float, sentinel};
use orbpose_core::kernels::optimized;
use orbpose_core::kernels::reference::{ConvWeights, FullyConnectedParams, fully_connected};
use orbpose_core::quant::Requantization;
use orbpose_core::{Activation, KernelError, Requant, Shape, Tensor, TensorMut};
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Case {
    batches: usize,
    /// Input item `[h, w, c]`, flattened to the depth.
    item: [usize; 3],
    out: usize,
    per_channel: bool,
    input_offset: i32,
    filter_offset: i32,
    output_offset: i32,
    act: (i32, i32),
    with_bias: bool,
    seed: u64,
}

fn case() -> impl Strategy<Value = Case> {
    (
        1usize..=3,
        (1usize..=3, 1usize..=3, 1usize..=24),
        1usize..=12,
        any::<bool>(),
        -128i32..=128,
        prop_oneof![Just(0), -128i32..=128],
        -128i32..=127,
        (-128i32..=127, -128i32..=127),
        any::<bool>(),
        any::<u64>(),
    )
        .prop_map(|(batches, (h, w, c), out, per_channel, io, fo, oo, (a, b), with_bias, seed)| Case {
            batches,
            item: [h, w, c],
            out,
            per_channel,
            input_offset: io,
            filter_offset: fo,
            output_offset: oo,
            act: (a.min(b), a.max(b)),
            with_bias,
            seed,
        })
}

struct Values {
    input: Vec<i8>,
    weights: Vec<i8>,
    bias: Option<Vec<i32>>,
    multipliers: Vec<i32>,
    shifts: Vec<i32>,
}

fn values(c: &Case) -> Values {
    let mut d = Data::new(c.seed);
    let depth: usize = c.item.iter().product();
    let channels = if c.per_channel { c.out } else { 1 };
    Values {
        input: d.i8s(c.batches * depth),
        weights: d.i8s(c.out * depth),
        bias: c.with_bias.then(|| d.i32s(c.out, -(1 << 16), 1 << 16)),
        multipliers: d.multipliers(channels),
        shifts: d.i32s(channels, -14, 1),
    }
}

/// A fully connected kernel: the reference or the optimised one.
type Kernel = fn(Tensor<'_>, &ConvWeights<'_>, &FullyConnectedParams, TensorMut<'_>) -> Result<(), KernelError>;

/// Both kernels, the reference first.
const KERNELS: [Kernel; 2] = [fully_connected, optimized::fully_connected];

fn run(c: &Case, v: &Values, p: &FullyConnectedParams, out: &mut [i8]) -> Result<(), KernelError> {
    run_with(fully_connected, c, v, p, out)
}

fn run_with(kernel: Kernel, c: &Case, v: &Values, p: &FullyConnectedParams, out: &mut [i8]) -> Result<(), KernelError> {
    let depth: usize = c.item.iter().product();
    let requant = if c.per_channel {
        Requantization::PerChannel { multipliers: &v.multipliers, shifts: &v.shifts }
    } else {
        Requantization::PerTensor(Requant::new(v.multipliers[0], v.shifts[0])?)
    };
    let weights = ConvWeights {
        filter: Tensor::new(Shape::new(c.out, 1, 1, depth), &v.weights)?,
        bias: v.bias.as_deref(),
        requant,
    };
    let [h, w, ch] = c.item;
    kernel(
        Tensor::new(Shape::new(c.batches, h, w, ch), &v.input)?,
        &weights,
        p,
        TensorMut::new(Shape::new(c.batches, 1, 1, c.out), out)?,
    )
}

fn params(c: &Case) -> FullyConnectedParams {
    FullyConnectedParams {
        input_offset: c.input_offset,
        filter_offset: c.filter_offset,
        output_offset: c.output_offset,
        activation: Activation::new(c.act.0, c.act.1).unwrap(),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn fully_connected_matches_reference(c in case(), optimised in any::<bool>()) {
        let v = values(&c);
        let depth: usize = c.item.iter().product();
        let mut out = sentinel(c.batches * c.out);
        let kernel = KERNELS[usize::from(optimised)];
        run_with(kernel, &c, &v, &params(&c), &mut out).map_err(|e| TestCaseError::fail(e.to_string()))?;
        for b in 0..c.batches {
            for o in 0..c.out {
                let mut acc: i64 = v.bias.as_ref().map_or(0, |bias| i64::from(bias[o]));
                for i in 0..depth {
                    acc += (i64::from(v.input[b * depth + i]) + i64::from(c.input_offset))
                        * (i64::from(v.weights[o * depth + i]) + i64::from(c.filter_offset));
                }
                let ch = if c.per_channel { o } else { 0 };
                let (m, s) = (v.multipliers[ch], v.shifts[ch]);
                let got = out[b * c.out + o];
                prop_assert_eq!(got, finish(acc, m, s, c.output_offset, c.act.0, c.act.1));
                let float = finish_float(acc, m, s, c.output_offset, c.act.0, c.act.1);
                prop_assert!((i32::from(got) - i32::from(float)).abs() <= 1);
            }
        }
    }

    #[test]
    fn invalid_fully_connected_parameters_are_errors(c in case(), which in 0usize..6, k in 1i32..500) {
        let mut v = values(&c);
        let mut p = params(&c);
        let mut c = c;
        match which {
            0 => p.filter_offset = 255 + k,
            1 => p.input_offset = -255 - k,
            2 => p.output_offset = 127 + k,
            3 => v.bias = Some(vec![0; c.out + 1]),
            4 => { c.per_channel = true; v.multipliers = vec![1 << 30; c.out + 1]; v.shifts = vec![0; c.out + 1]; }
            _ => v.shifts[0] = 31 + k,
        }
        let mut out = sentinel(c.batches * c.out);
        let expected = run(&c, &v, &p, &mut out);
        prop_assert!(expected.is_err());
        prop_assert!(out.iter().all(|&x| x == 0x5a));
        // The optimised kernel: the same error, nothing written.
        prop_assert_eq!(run_with(optimized::fully_connected, &c, &v, &p, &mut out), expected);
        prop_assert!(out.iter().all(|&x| x == 0x5a));
    }
}

#[test]
fn depth_mismatch_and_overflow_are_errors() {
    let input = [0i8; 8];
    let weights = [0i8; 3 * 7];
    let w = ConvWeights {
        filter: Tensor::new(Shape::new(3, 1, 1, 7), &weights).unwrap(),
        bias: None,
        requant: Requantization::PerTensor(Requant::IDENTITY),
    };
    let p = FullyConnectedParams { input_offset: 0, filter_offset: 0, output_offset: 0, activation: Activation::NONE };
    let mut out = [0i8; 3];
    let r = fully_connected(
        Tensor::new(Shape::new(1, 1, 1, 8), &input).unwrap(),
        &w,
        &p,
        TensorMut::new(Shape::new(1, 1, 1, 3), &mut out).unwrap(),
    );
    assert_eq!(r, Err(KernelError::ShapeMismatch));

    // 65_536 terms of up to 255 * 255 overflow i32; the weights may take
    // the input item's shape, so depth is not limited by one dimension.
    let big = vec![0i8; 4 * 16384];
    let w = ConvWeights {
        filter: Tensor::new(Shape::new(1, 4, 1, 16384), &big).unwrap(),
        bias: None,
        requant: Requantization::PerTensor(Requant::IDENTITY),
    };
    let p =
        FullyConnectedParams { input_offset: 128, filter_offset: 128, output_offset: 0, activation: Activation::NONE };
    let mut out = [0i8; 1];
    let r = fully_connected(
        Tensor::new(Shape::new(1, 4, 1, 16384), &big).unwrap(),
        &w,
        &p,
        TensorMut::new(Shape::new(1, 1, 1, 1), &mut out).unwrap(),
    );
    assert_eq!(r, Err(KernelError::AccumulatorOverflow));
}
