//! Property tests of add, mul, broadcast mul, clamp, pad, channel concat and
//! lookup-table activations against plain references.
#![allow(clippy::needless_range_loop, reason = "reference loops index the way the definitions are written")]

mod common;

use common::{Data, finish, requant, sentinel};
use orbpose_core::kernels::optimized;
use orbpose_core::kernels::reference::activation::LutQuant;
use orbpose_core::kernels::reference::{
    AddParams, ConcatInput, Lut, MulParams, Padding4, add, clamp, concat_channels, mul, mul_broadcast, pad,
};
use orbpose_core::{Activation, KernelError, Requant, Shape, Tensor, TensorMut};
use proptest::prelude::*;

fn requant_strategy() -> impl Strategy<Value = (i32, i32)> {
    ((1i32 << 30)..=i32::MAX, -12i32..=0)
}

fn act() -> impl Strategy<Value = (i32, i32)> {
    (-128i32..=127, -128i32..=127).prop_map(|(a, b)| (a.min(b), a.max(b)))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Both kernels: the optimised one reads the inputs' rescales from
    /// tables from 512 elements on.
    #[test]
    fn add_matches_reference(
        len in prop_oneof![1usize..200, 500usize..1200], seed in any::<u64>(),
        o1 in -128i32..=128, o2 in -128i32..=128, oo in -128i32..=127,
        r1 in requant_strategy(), r2 in requant_strategy(), ro in ((1i32 << 30)..=i32::MAX, -24i32..=-10),
        left in 0u32..=20, (lo, hi) in act(),
    ) {
        let mut d = Data::new(seed);
        let (a, b) = (d.i8s(len), d.i8s(len));
        let p = AddParams {
            input1_offset: o1, input1: Requant::new(r1.0, r1.1).unwrap(),
            input2_offset: o2, input2: Requant::new(r2.0, r2.1).unwrap(),
            left_shift: left, output: Requant::new(ro.0, ro.1).unwrap(), output_offset: oo,
            activation: Activation::new(lo, hi).unwrap(),
        };
        for kernel in [add, optimized::add] {
            let mut out = sentinel(len);
            kernel(&a, &b, &p, &mut out).unwrap();
            for i in 0..len {
                let s1 = requant((i64::from(a[i]) + i64::from(o1)) << left, r1.0, r1.1);
                let s2 = requant((i64::from(b[i]) + i64::from(o2)) << left, r2.0, r2.1);
                prop_assert_eq!(out[i], finish(s1 + s2, ro.0, ro.1, oo, lo, hi));
            }
        }
    }

    #[test]
    fn mul_matches_reference(
        len in 1usize..200, seed in any::<u64>(),
        o1 in -128i32..=128, o2 in -128i32..=128, oo in -128i32..=127,
        ro in ((1i32 << 30)..=i32::MAX, -16i32..=0), (lo, hi) in act(),
    ) {
        let mut d = Data::new(seed);
        let (a, b) = (d.i8s(len), d.i8s(len));
        let p = MulParams { input1_offset: o1, input2_offset: o2, output: Requant::new(ro.0, ro.1).unwrap(), output_offset: oo, activation: Activation::new(lo, hi).unwrap() };
        let mut out = sentinel(len);
        mul(&a, &b, &p, &mut out).unwrap();
        for i in 0..len {
            let prod = (i64::from(a[i]) + i64::from(o1)) * (i64::from(b[i]) + i64::from(o2));
            prop_assert_eq!(out[i], finish(prod, ro.0, ro.1, oo, lo, hi));
        }
    }

    #[test]
    fn broadcast_mul_matches_reference(
        n in 1usize..=2, h in 1usize..=5, w in 1usize..=5, c in 1usize..=6,
        keep in (any::<bool>(), any::<bool>(), any::<bool>(), any::<bool>()),
        seed in any::<u64>(), o1 in -128i32..=128, o2 in -128i32..=128, oo in -128i32..=127,
        ro in ((1i32 << 30)..=i32::MAX, -16i32..=0),
    ) {
        let bs = [if keep.0 { n } else { 1 }, if keep.1 { h } else { 1 }, if keep.2 { w } else { 1 }, if keep.3 { c } else { 1 }];
        let mut d = Data::new(seed);
        let a = d.i8s(n * h * w * c);
        let b = d.i8s(bs.iter().product());
        let p = MulParams { input1_offset: o1, input2_offset: o2, output: Requant::new(ro.0, ro.1).unwrap(), output_offset: oo, activation: Activation::NONE };
        let mut out = sentinel(a.len());
        let sa = Shape::new(n, h, w, c);
        mul_broadcast(
            Tensor::new(sa, &a).unwrap(),
            Tensor::new(Shape::new(bs[0], bs[1], bs[2], bs[3]), &b).unwrap(),
            &p,
            TensorMut::new(sa, &mut out).unwrap(),
        ).unwrap();
        for (bn, y, x, k) in itertools_product(n, h, w, c) {
            let pick = |i: usize, d: usize| if d == 1 { 0 } else { i };
            let bi = common::at(bs, pick(bn, bs[0]), pick(y, bs[1]), pick(x, bs[2]), pick(k, bs[3]));
            let ai = common::at([n, h, w, c], bn, y, x, k);
            let prod = (i64::from(a[ai]) + i64::from(o1)) * (i64::from(b[bi]) + i64::from(o2));
            prop_assert_eq!(out[ai], finish(prod, ro.0, ro.1, oo, -128, 127));
        }
    }

    #[test]
    fn clamp_matches_reference(len in 1usize..300, seed in any::<u64>(), (lo, hi) in act()) {
        let x = Data::new(seed).i8s(len);
        let mut out = sentinel(len);
        clamp(&x, Activation::new(lo, hi).unwrap(), &mut out).unwrap();
        for (o, v) in out.iter().zip(&x) {
            prop_assert_eq!(i32::from(*o), i32::from(*v).clamp(lo, hi));
        }
    }

    #[test]
    fn pad_matches_reference(
        ins in (1usize..=3, 1usize..=4, 1usize..=4, 1usize..=4),
        before in [0usize..=2, 0usize..=2, 0usize..=2, 0usize..=2],
        after in [0usize..=2, 0usize..=2, 0usize..=2, 0usize..=2],
        value in any::<i8>(), seed in any::<u64>(),
    ) {
        let is = [ins.0, ins.1, ins.2, ins.3];
        let os: Vec<usize> = (0..4).map(|i| is[i] + before[i] + after[i]).collect();
        let os = [os[0], os[1], os[2], os[3]];
        let x = Data::new(seed).i8s(is.iter().product());
        let mut out = sentinel(os.iter().product());
        pad(
            Tensor::new(Shape::new(is[0], is[1], is[2], is[3]), &x).unwrap(),
            &Padding4 { before, after },
            value,
            TensorMut::new(Shape::new(os[0], os[1], os[2], os[3]), &mut out).unwrap(),
        ).unwrap();
        for (n, y, xx, c) in itertools_product(os[0], os[1], os[2], os[3]) {
            let coord = [n, y, xx, c];
            let inside: Option<Vec<usize>> = (0..4).map(|i| coord[i].checked_sub(before[i]).filter(|&v| v < is[i])).collect();
            let expected = inside.map_or(value, |v| x[common::at(is, v[0], v[1], v[2], v[3])]);
            prop_assert_eq!(out[common::at(os, n, y, xx, c)], expected);
        }
    }

    #[test]
    fn concat_matches_reference(
        n in 1usize..=2, h in 1usize..=4, w in 1usize..=4,
        parts in prop::collection::vec((1usize..=5, -128i32..=128, ((1i32 << 30)..=i32::MAX, -2i32..=1)), 1..=4),
        oo in -128i32..=127, seed in any::<u64>(),
    ) {
        let mut d = Data::new(seed);
        let datas: Vec<Vec<i8>> = parts.iter().map(|(c, _, _)| d.i8s(n * h * w * c)).collect();
        let inputs: Vec<ConcatInput<'_>> = parts.iter().zip(&datas).map(|((c, off, (m, s)), data)| ConcatInput {
            tensor: Tensor::new(Shape::new(n, h, w, *c), data).unwrap(),
            input_offset: *off,
            requant: Requant::new(*m, *s).unwrap(),
        }).collect();
        let total: usize = parts.iter().map(|p| p.0).sum();
        let mut out = sentinel(n * h * w * total);
        concat_channels(&inputs, oo, TensorMut::new(Shape::new(n, h, w, total), &mut out).unwrap()).unwrap();
        for (b, y, x, _) in itertools_product(n, h, w, 1) {
            let mut oc = 0;
            for ((c, off, (m, s)), data) in parts.iter().zip(&datas) {
                for k in 0..*c {
                    let v = i64::from(data[common::at([n, h, w, *c], b, y, x, k)]) + i64::from(*off);
                    prop_assert_eq!(out[common::at([n, h, w, total], b, y, x, oc)], finish(v, *m, *s, oo, -128, 127));
                    oc += 1;
                }
            }
        }
    }

    #[test]
    fn lut_tables_match_float(in_scale in 0.001f64..0.5, in_zp in -128i32..=127, use_tanh in any::<bool>()) {
        let (out_scale, out_zp) = if use_tanh { (1.0 / 128.0, 0) } else { (1.0 / 256.0, -128) };
        let q = LutQuant { input_scale: in_scale, input_zero_point: in_zp, output_scale: out_scale, output_zero_point: out_zp };
        let lut = if use_tanh { Lut::tanh(&q).unwrap() } else { Lut::sigmoid(&q).unwrap() };
        let mut input: Vec<i8> = (i8::MIN..=i8::MAX).collect();
        input.reverse();
        let mut out = sentinel(256);
        lut.apply(&input, &mut out).unwrap();
        for (&x, &y) in input.iter().zip(&out) {
            let real = in_scale * f64::from(i32::from(x) - in_zp);
            let f = if use_tanh { real.tanh() } else { 1.0 / (1.0 + (-real).exp()) };
            let expected = ((f / out_scale).round() as i32 + out_zp).clamp(-128, 127);
            prop_assert!((i32::from(y) - expected).abs() <= 1, "{} -> {} vs {}", x, y, expected);
        }
    }
}

fn itertools_product(a: usize, b: usize, c: usize, d: usize) -> impl Iterator<Item = (usize, usize, usize, usize)> {
    (0..a).flat_map(move |i| (0..b).flat_map(move |j| (0..c).flat_map(move |k| (0..d).map(move |l| (i, j, k, l)))))
}

#[test]
fn elementwise_shape_and_parameter_errors() {
    let a = [1i8; 4];
    let mut out = sentinel(3);
    let mp = MulParams {
        input1_offset: 0,
        input2_offset: 0,
        output: Requant::IDENTITY,
        output_offset: 0,
        activation: Activation::NONE,
    };
    assert_eq!(mul(&a, &a, &mp, &mut out), Err(KernelError::LengthMismatch));
    let mut out4 = sentinel(4);
    assert_eq!(mul(&a, &a, &MulParams { output_offset: 200, ..mp }, &mut out4), Err(KernelError::BadOffset));
    let ap = AddParams {
        input1_offset: 0,
        input1: Requant::IDENTITY,
        input2_offset: 0,
        input2: Requant::IDENTITY,
        left_shift: 23,
        output: Requant::IDENTITY,
        output_offset: 0,
        activation: Activation::NONE,
    };
    assert_eq!(add(&a, &a, &ap, &mut out4), Err(KernelError::BadRequant));
    assert!(out4.iter().all(|&v| v == 0x5a));
    // The optimised add, on tensors long enough for its tables: the same
    // errors, nothing written.
    let (long, mut out_long, mut short) = ([1i8; 600], sentinel(600), sentinel(599));
    assert_eq!(optimized::add(&long, &long, &ap, &mut out_long), Err(KernelError::BadRequant));
    let ap = AddParams { left_shift: 20, ..ap };
    assert_eq!(optimized::add(&long, &long, &ap, &mut short), Err(KernelError::LengthMismatch));
    assert!(out_long.iter().chain(&short).all(|&v| v == 0x5a));
    // A broadcast operand whose extent is neither 1 nor the input's.
    let b = [1i8; 2];
    let r = mul_broadcast(
        Tensor::new(Shape::new(1, 1, 1, 4), &a).unwrap(),
        Tensor::new(Shape::new(1, 1, 1, 2), &b).unwrap(),
        &mp,
        TensorMut::new(Shape::new(1, 1, 1, 4), &mut out4).unwrap(),
    );
    assert_eq!(r, Err(KernelError::ShapeMismatch));
    // Concat whose channels do not add up.
    let r = concat_channels(
        &[ConcatInput {
            tensor: Tensor::new(Shape::new(1, 1, 1, 4), &a).unwrap(),
            input_offset: 0,
            requant: Requant::IDENTITY,
        }],
        0,
        TensorMut::new(Shape::new(1, 1, 1, 3), &mut out).unwrap(),
    );
    assert_eq!(r, Err(KernelError::ShapeMismatch));
    // Pad whose output extent is not before + input + after.
    let r = pad(
        Tensor::new(Shape::new(1, 1, 1, 4), &a).unwrap(),
        &Padding4 { before: [0, 0, 0, 1], after: [0; 4] },
        0,
        TensorMut::new(Shape::new(1, 1, 1, 4), &mut out4).unwrap(),
    );
    assert_eq!(r, Err(KernelError::OutputShape));
    assert!(out4.iter().all(|&v| v == 0x5a));
}
