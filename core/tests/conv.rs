//! Property tests of the convolution kernels (conv2d, depthwise,
//! transposed, and the optimised conv2d and transposed conv2d the executor
//! runs) against a plain i64 reference, a float computation of the same
//! quantised model, and invalid parameters; and of the optimised kernels
//! against the reference ones, valid or not, byte for byte.
#![allow(clippy::needless_range_loop, reason = "reference loops index the way the definitions are written")]

mod common;

use common::{Data, at, finish, finish_float, sentinel};
use orbpose_core::kernels::reference::{ConvParams, ConvWeights, conv2d, depthwise_conv2d, transpose_conv2d};
use orbpose_core::kernels::{Geometry, optimized};
use orbpose_core::quant::Requantization;
use orbpose_core::{Activation, KernelError, Shape, Tensor, TensorMut};
use proptest::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Conv,
    /// `conv2d` by [`optimized::conv2d`].
    ConvOptimized,
    /// `conv2d` by [`optimized::conv2d_im2col`] (what `optimized::conv2d`
    /// runs on the DSP extension), here on the DSP instructions' Rust
    /// definitions.
    ConvIm2col,
    Depthwise,
    Transposed,
    /// `transpose_conv2d` by [`optimized::transpose_conv2d`].
    TransposedOptimized,
}

#[derive(Debug, Clone)]
struct Case {
    mode: Mode,
    input: [usize; 4],
    output: [usize; 4],
    filter: [usize; 4],
    geometry: Geometry,
    input_offset: i32,
    output_offset: i32,
    act: (i32, i32),
    with_bias: bool,
    seed: u64,
}

/// Extents of one spatial axis: (input, window, stride, dilation, pad, output).
/// Windows of 5 reach past the optimised kernels' 16 runs a pixel (5 × 5
/// dilated taps, 5 × 5 transposed taps at stride 1), which they hand to
/// the reference kernel.
fn axis(mode: Mode) -> impl Strategy<Value = (usize, usize, usize, usize, usize, usize)> {
    (1usize..=7, 1usize..=5, 1usize..=3, 1usize..=3)
        .prop_flat_map(move |(input, window, stride, dilation)| {
            let transposed = matches!(mode, Mode::Transposed | Mode::TransposedOptimized);
            let dilation = if transposed { 1 } else { dilation };
            let span = (window - 1) * dilation + 1;
            (Just((input, window, stride, dilation)), 0..span)
        })
        .prop_flat_map(move |((input, window, stride, dilation), pad)| {
            let max_out = match mode {
                // Last window starts inside the padded input.
                Mode::Conv | Mode::ConvOptimized | Mode::ConvIm2col | Mode::Depthwise => (input - 1 + pad) / stride + 1,
                // Up to input * stride + span - 1 - pad.
                Mode::Transposed | Mode::TransposedOptimized => input * stride + window - 1 - pad,
            };
            (Just((input, window, stride, dilation, pad)), 1..=max_out.max(1))
        })
        .prop_map(|((i, k, s, d, p), o)| (i, k, s, d, p, o))
}

fn case(mode: Mode) -> impl Strategy<Value = Case> {
    (
        axis(mode),
        axis(mode),
        1usize..=2,
        1usize..=5,
        1usize..=4,
        -128i32..=128,
        -128i32..=127,
        (-128i32..=127, -128i32..=127),
        any::<bool>(),
        any::<u64>(),
    )
        .prop_map(move |(y, x, n, ic, oc_or_mult, input_offset, output_offset, (a, b), with_bias, seed)| {
            let (oc, filter) = match mode {
                Mode::Depthwise => (ic * oc_or_mult, [1, y.1, x.1, ic * oc_or_mult]),
                _ => (oc_or_mult, [oc_or_mult, y.1, x.1, ic]),
            };
            Case {
                mode,
                input: [n, y.0, x.0, ic],
                output: [n, y.5, x.5, oc],
                filter,
                geometry: Geometry {
                    stride_h: y.2,
                    stride_w: x.2,
                    pad_h: y.4,
                    pad_w: x.4,
                    dilation_h: y.3,
                    dilation_w: x.3,
                },
                input_offset,
                output_offset,
                act: (a.min(b), a.max(b)),
                with_bias,
                seed,
            }
        })
}

/// A convolution of 24 to 70 input channels: windows up to and past
/// `optimized::MAX_IM2COL_TAPS` (576, a 3 × 3 window of 64 channels) for
/// `conv2d_im2col`, whose buffers the small cases above fill only in part.
fn deep_case() -> impl Strategy<Value = Case> {
    (case(Mode::Conv), 24usize..=70).prop_map(|(mut c, ic)| {
        (c.input[3], c.filter[3]) = (ic, ic);
        c
    })
}

/// A pointwise convolution (1 × 1, stride 1, no padding), which the
/// optimised kernel runs through its own loop: odd and even pixel and
/// channel counts, input depths with and without a tail after whole words.
fn pointwise_case() -> impl Strategy<Value = Case> {
    (case(Mode::Conv), 1usize..=5, 1usize..=5, 1usize..=9, 1usize..=6, 1usize..=3).prop_map(
        |(c, h, w, ic, oc, dilation)| Case {
            input: [c.input[0], h, w, ic],
            output: [c.input[0], h, w, oc],
            filter: [oc, 1, 1, ic],
            geometry: Geometry { dilation_h: dilation, dilation_w: dilation, ..Geometry::UNIT },
            ..c
        },
    )
}

struct Data4 {
    input: Vec<i8>,
    filter: Vec<i8>,
    bias: Option<Vec<i32>>,
    multipliers: Vec<i32>,
    shifts: Vec<i32>,
}

fn data(c: &Case) -> Data4 {
    let mut d = Data::new(c.seed);
    let oc = c.output[3];
    Data4 {
        input: d.i8s(c.input.iter().product()),
        filter: d.i8s(c.filter.iter().product()),
        bias: c.with_bias.then(|| d.i32s(oc, -(1 << 16), 1 << 16)),
        multipliers: d.multipliers(oc),
        shifts: d.i32s(oc, -14, 1),
    }
}

/// Plain accumulators: gather form for forward convolutions, scatter form
/// (as TFLite writes it) for the transposed one.
fn reference_acc(c: &Case, d: &Data4) -> Vec<i64> {
    let [n, ih, iw, ic] = c.input;
    let [_, oh, ow, oc] = c.output;
    let [_, kh, kw, _] = c.filter;
    let g = c.geometry;
    let x = |b, y, xx, ch| i64::from(d.input[at(c.input, b, y, xx, ch)]) + i64::from(c.input_offset);
    let mut acc = vec![0i64; c.output.iter().product()];
    match c.mode {
        Mode::Conv | Mode::ConvOptimized | Mode::ConvIm2col | Mode::Depthwise => {
            for b in 0..n {
                for oy in 0..oh {
                    for ox in 0..ow {
                        for o in 0..oc {
                            let mut sum = 0i64;
                            for ky in 0..kh {
                                for kx in 0..kw {
                                    let iy = (oy * g.stride_h + ky * g.dilation_h) as i64 - g.pad_h as i64;
                                    let ixx = (ox * g.stride_w + kx * g.dilation_w) as i64 - g.pad_w as i64;
                                    if iy < 0 || ixx < 0 || iy >= ih as i64 || ixx >= iw as i64 {
                                        continue;
                                    }
                                    let (iy, ixx) = (iy as usize, ixx as usize);
                                    if c.mode == Mode::Depthwise {
                                        let w = i64::from(d.filter[at(c.filter, 0, ky, kx, o)]);
                                        sum += x(b, iy, ixx, o / (oc / ic)) * w;
                                    } else {
                                        for i in 0..ic {
                                            sum += x(b, iy, ixx, i) * i64::from(d.filter[at(c.filter, o, ky, kx, i)]);
                                        }
                                    }
                                }
                            }
                            acc[at(c.output, b, oy, ox, o)] = sum;
                        }
                    }
                }
            }
        }
        Mode::Transposed | Mode::TransposedOptimized => {
            for b in 0..n {
                for iy in 0..ih {
                    for ixx in 0..iw {
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let oy = (iy * g.stride_h + ky) as i64 - g.pad_h as i64;
                                let ox = (ixx * g.stride_w + kx) as i64 - g.pad_w as i64;
                                if oy < 0 || ox < 0 || oy >= oh as i64 || ox >= ow as i64 {
                                    continue;
                                }
                                for o in 0..oc {
                                    let mut sum = 0i64;
                                    for i in 0..ic {
                                        sum += x(b, iy, ixx, i) * i64::from(d.filter[at(c.filter, o, ky, kx, i)]);
                                    }
                                    acc[at(c.output, b, oy as usize, ox as usize, o)] += sum;
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    for (i, a) in acc.iter_mut().enumerate() {
        *a += d.bias.as_ref().map_or(0, |b| i64::from(b[i % oc]));
    }
    acc
}

fn shape(s: [usize; 4]) -> Shape {
    Shape::new(s[0], s[1], s[2], s[3])
}

fn run(c: &Case, d: &Data4, params: &ConvParams, out: &mut [i8]) -> Result<(), KernelError> {
    let weights = ConvWeights {
        filter: Tensor::new(shape(c.filter), &d.filter)?,
        bias: d.bias.as_deref(),
        requant: Requantization::PerChannel { multipliers: &d.multipliers, shifts: &d.shifts },
    };
    let input = Tensor::new(shape(c.input), &d.input)?;
    let output = TensorMut::new(shape(c.output), out)?;
    match c.mode {
        Mode::Conv => conv2d(input, &weights, params, output),
        Mode::ConvOptimized => optimized::conv2d(input, &weights, params, output),
        Mode::ConvIm2col => optimized::conv2d_im2col(input, &weights, params, output),
        Mode::Depthwise => depthwise_conv2d(input, &weights, params, output),
        Mode::Transposed => transpose_conv2d(input, &weights, params, output),
        Mode::TransposedOptimized => optimized::transpose_conv2d(input, &weights, params, output),
    }
}

fn params(c: &Case) -> ConvParams {
    ConvParams {
        geometry: c.geometry,
        input_offset: c.input_offset,
        output_offset: c.output_offset,
        activation: Activation::new(c.act.0, c.act.1).unwrap(),
    }
}

fn check_against_reference(c: &Case) -> Result<(), TestCaseError> {
    let d = data(c);
    let mut out = sentinel(c.output.iter().product());
    run(c, &d, &params(c), &mut out).map_err(|e| TestCaseError::fail(format!("kernel refused a valid case: {e}")))?;
    let oc = c.output[3];
    for (i, (&got, &acc)) in out.iter().zip(&reference_acc(c, &d)).enumerate() {
        let (m, s) = (d.multipliers[i % oc], d.shifts[i % oc]);
        let exact = finish(acc, m, s, c.output_offset, c.act.0, c.act.1);
        let float = finish_float(acc, m, s, c.output_offset, c.act.0, c.act.1);
        prop_assert_eq!(got, exact, "output {} (acc {})", i, acc);
        prop_assert!((i32::from(got) - i32::from(float)).abs() <= 1, "output {}: {} vs float {}", i, got, float);
    }
    Ok(())
}

/// One way to break a valid case.
#[derive(Debug, Clone, Copy)]
enum Break {
    StrideZero,
    DilationZero,
    PadTooLarge,
    OutputTooLarge,
    ChannelMismatch,
    BiasLength,
    ShiftRange,
    NegativeMultiplier,
    InputOffset,
    OutputOffset,
}

fn breaks() -> impl Strategy<Value = Break> {
    prop_oneof![
        Just(Break::StrideZero),
        Just(Break::DilationZero),
        Just(Break::PadTooLarge),
        Just(Break::OutputTooLarge),
        Just(Break::ChannelMismatch),
        Just(Break::BiasLength),
        Just(Break::ShiftRange),
        Just(Break::NegativeMultiplier),
        Just(Break::InputOffset),
        Just(Break::OutputOffset),
    ]
}

/// `c` broken by `brk`: its case, data and parameters.
fn broken(mut c: Case, brk: Break, offset: i32) -> (Case, Data4, ConvParams) {
    let mut p = params(&c);
    let mut d = data(&c);
    match brk {
        Break::StrideZero => p.geometry.stride_w = 0,
        Break::DilationZero => p.geometry.dilation_h = 0,
        Break::PadTooLarge => p.geometry.pad_h = (c.filter[1] - 1) * c.geometry.dilation_h + 1,
        Break::OutputTooLarge => c.output[2] += 64,
        Break::ChannelMismatch => {
            c.output[3] += 1;
            let oc = c.output[3];
            d.multipliers.resize(oc, 1 << 30);
            d.shifts.resize(oc, 0);
            if let Some(b) = d.bias.as_mut() {
                b.resize(oc, 0);
            }
        }
        Break::BiasLength => d.bias = Some(vec![0; c.output[3] + 1]),
        Break::ShiftRange => d.shifts[0] = if offset > 0 { 32 } else { -32 },
        Break::NegativeMultiplier => d.multipliers[0] = -1 - offset.abs(),
        Break::InputOffset => p.input_offset = if offset > 0 { 256 + offset } else { -256 + offset },
        Break::OutputOffset => p.output_offset = if offset > 0 { 128 + offset } else { -129 + offset },
    }
    (c, d, p)
}

/// `c` (a reference kernel's case), broken by `brk` if any, gives the same
/// result through the optimised kernel `optimized`: the same bytes, or the
/// same error with nothing written.
fn check_optimized_equals_reference(
    c: Case,
    optimized: Mode,
    brk: Option<Break>,
    offset: i32,
) -> Result<(), TestCaseError> {
    let (c, d, p) = match brk {
        Some(brk) => broken(c, brk, offset),
        None => {
            let (d, p) = (data(&c), params(&c));
            (c, d, p)
        }
    };
    let len: usize = c.output.iter().product();
    let (mut expected_out, mut got_out) = (sentinel(len), sentinel(len));
    let expected = run(&c, &d, &p, &mut expected_out);
    let got = run(&Case { mode: optimized, ..c.clone() }, &d, &p, &mut got_out);
    prop_assert_eq!(got, expected);
    prop_assert_eq!(got_out, expected_out);
    Ok(())
}

fn check_rejects(c: Case, brk: Break, offset: i32) -> Result<(), TestCaseError> {
    let (c, d, p) = broken(c, brk, offset);
    let mut out = sentinel(c.output.iter().product());
    let result = run(&c, &d, &p, &mut out);
    prop_assert!(result.is_err(), "{:?} was accepted", brk);
    prop_assert!(out.iter().all(|&v| v == 0x5a), "output written before the error");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn conv2d_matches_reference(c in case(Mode::Conv)) {
        check_against_reference(&c)?;
    }

    #[test]
    fn optimized_conv2d_matches_reference(c in case(Mode::ConvOptimized)) {
        check_against_reference(&c)?;
    }

    /// The same result as the reference kernel, valid case or broken: the
    /// same bytes, or the same error with nothing written.
    #[test]
    fn optimized_conv2d_equals_the_reference_kernel(
        c in case(Mode::Conv),
        brk in proptest::option::of(breaks()),
        offset in -1000i32..1000,
    ) {
        check_optimized_equals_reference(c, Mode::ConvOptimized, brk, offset)?;
    }

    #[test]
    fn im2col_conv2d_matches_reference(c in case(Mode::ConvIm2col)) {
        check_against_reference(&c)?;
    }

    #[test]
    fn im2col_conv2d_equals_the_reference_kernel(
        c in case(Mode::Conv),
        brk in proptest::option::of(breaks()),
        offset in -1000i32..1000,
    ) {
        check_optimized_equals_reference(c, Mode::ConvIm2col, brk, offset)?;
    }

    #[test]
    fn im2col_conv2d_of_deep_windows_matches_reference(c in deep_case()) {
        check_against_reference(&Case { mode: Mode::ConvIm2col, ..c })?;
    }

    #[test]
    fn optimized_pointwise_conv2d_matches_reference(c in pointwise_case()) {
        check_against_reference(&Case { mode: Mode::ConvOptimized, ..c })?;
    }

    #[test]
    fn optimized_pointwise_conv2d_equals_the_reference_kernel(
        c in pointwise_case(),
        brk in proptest::option::of(breaks()),
        offset in -1000i32..1000,
    ) {
        check_optimized_equals_reference(c, Mode::ConvOptimized, brk, offset)?;
    }

    /// A 1 × 1 transposed convolution at stride 1 without padding, which
    /// the optimised kernel runs as a pointwise one.
    #[test]
    fn optimized_pointwise_transpose_conv2d_matches_reference(c in pointwise_case()) {
        let geometry = Geometry { dilation_h: 1, dilation_w: 1, ..c.geometry };
        check_against_reference(&Case { mode: Mode::TransposedOptimized, geometry, ..c })?;
    }

    #[test]
    fn optimized_pointwise_transpose_conv2d_equals_the_reference_kernel(
        c in pointwise_case(),
        brk in proptest::option::of(breaks()),
        offset in -1000i32..1000,
    ) {
        check_optimized_equals_reference(Case { mode: Mode::Transposed, ..c }, Mode::TransposedOptimized, brk, offset)?;
    }

    #[test]
    fn optimized_transpose_conv2d_matches_reference(c in case(Mode::TransposedOptimized)) {
        check_against_reference(&c)?;
    }

    /// As for conv2d. With `dilate`, the case's height dilation is 2 (the
    /// i64 reference above has none), which the optimised kernel hands to
    /// the reference one.
    #[test]
    fn optimized_transpose_conv2d_equals_the_reference_kernel(
        mut c in case(Mode::Transposed),
        brk in proptest::option::of(breaks()),
        offset in -1000i32..1000,
        dilate in any::<bool>(),
    ) {
        if dilate {
            c.geometry.dilation_h = 2;
        }
        check_optimized_equals_reference(c, Mode::TransposedOptimized, brk, offset)?;
    }

    #[test]
    fn depthwise_conv2d_matches_reference(c in case(Mode::Depthwise)) {
        check_against_reference(&c)?;
    }

    #[test]
    fn transpose_conv2d_matches_reference(c in case(Mode::Transposed)) {
        check_against_reference(&c)?;
    }

    #[test]
    fn invalid_conv_parameters_are_errors(
        c in prop_oneof![
            case(Mode::Conv),
            case(Mode::ConvOptimized),
            case(Mode::ConvIm2col),
            case(Mode::Depthwise),
            case(Mode::Transposed),
            case(Mode::TransposedOptimized),
        ],
        brk in breaks(),
        offset in -1000i32..1000,
    ) {
        check_rejects(c, brk, offset)?;
    }
}

#[test]
fn accumulator_depth_is_bounded() {
    // Worst case per term with input offset 128: 255 * 128 = 32_640, so
    // 2^31 / 32_640 ~ 65_793 terms fit and 64 x 64 taps x 17 channels =
    // 69_632 terms do not.
    let input = vec![0i8; 64 * 64 * 17];
    let filter = vec![0i8; 64 * 64 * 17];
    let mut out = vec![0i8; 1];
    let weights = ConvWeights {
        filter: Tensor::new(Shape::new(1, 64, 64, 17), &filter).unwrap(),
        bias: None,
        requant: Requantization::PerTensor(orbpose_core::Requant::IDENTITY),
    };
    let params = ConvParams::new(Geometry::UNIT, 128, 0);
    for kernel in [conv2d, optimized::conv2d, optimized::conv2d_im2col] {
        let r = kernel(
            Tensor::new(Shape::new(1, 64, 64, 17), &input).unwrap(),
            &weights,
            &params,
            TensorMut::new(Shape::new(1, 1, 1, 1), &mut out).unwrap(),
        );
        assert_eq!(r, Err(KernelError::AccumulatorOverflow));
    }
}
