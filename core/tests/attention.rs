//! Property tests of the ECA and scSE blocks against a composition written
//! out plainly here. The sigmoid tables are the core's (their entries are
//! checked against floating point in `elementwise.rs`); everything else is
//! recomputed from the definitions.
#![allow(clippy::needless_range_loop, reason = "reference loops index the way the definitions are written")]

mod common;

use common::{Data, at, finish, sentinel};
use orbpose_core::kernels::reference::activation::LutQuant;
use orbpose_core::kernels::reference::{
    AddParams, ConvParams, ConvWeights, EcaParams, FullyConnectedParams, Lut, MulParams, ScseParams, eca, scse,
};
use orbpose_core::kernels::{Geometry, optimized};
use orbpose_core::quant::Requantization;
use orbpose_core::{Activation, KernelError, Requant, Shape, Tensor, TensorMut};
use proptest::prelude::*;

fn round_div(sum: i64, count: i64) -> i64 {
    (sum.abs() * 2 + count) / (2 * count) * sum.signum()
}

/// Global average pool, `[n, h, w, c] -> [n][c]`.
fn gap(x: &[i8], s: [usize; 4]) -> Vec<i64> {
    let [n, h, w, c] = s;
    let mut out = Vec::new();
    for b in 0..n {
        for k in 0..c {
            let sum: i64 = (0..h)
                .flat_map(|y| (0..w).map(move |xx| (y, xx)))
                .map(|(y, xx)| i64::from(x[at(s, b, y, xx, k)]))
                .sum();
            out.push(round_div(sum, (h * w) as i64));
        }
    }
    out
}

fn gate_lut(seed: u64) -> (Lut, i32) {
    let in_scale = 0.02 + (seed % 100) as f64 * 0.001;
    let q = LutQuant {
        input_scale: in_scale,
        input_zero_point: (seed % 7) as i32 - 3,
        output_scale: 1.0 / 256.0,
        output_zero_point: -128,
    };
    (Lut::sigmoid(&q).unwrap(), 128) // gate offset = -zp = 128
}

fn rq(seed: &mut Data, lo: i64, hi: i64) -> Requant {
    Requant::new(seed.range(1 << 30, i64::from(i32::MAX)) as i32, seed.range(lo, hi) as i32).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn eca_matches_composition(
        n in 1usize..=2, h in 1usize..=6, w in 1usize..=6, c in 1usize..=12,
        k in prop_oneof![Just(1usize), Just(3), Just(5)], in_zp in -20i32..=20,
        with_bias in any::<bool>(), seed in any::<u64>(),
    ) {
        let s = [n, h, w, c];
        let mut d = Data::new(seed);
        let x = d.i8s(n * h * w * c);
        let filter = d.i8s(k);
        let bias = with_bias.then(|| d.range(-2000, 2000) as i32);
        let conv_requant = rq(&mut d, -9, -5);
        let conv_out_zp = d.range(-10, 10) as i32;
        let (lut, gate_offset) = gate_lut(seed);
        let scale = MulParams { input1_offset: -in_zp, input2_offset: gate_offset, output: rq(&mut d, -9, -7), output_offset: in_zp, activation: Activation::NONE };
        let p = EcaParams { input_offset: -in_zp, filter: &filter, bias, conv_requant, conv_output_offset: conv_out_zp, gate: &lut, scale };
        let shape = Shape::new(n, h, w, c);
        let mut scratch = vec![0i8; EcaParams::scratch_len(shape)];
        let mut out = sentinel(x.len());
        eca(Tensor::new(shape, &x).unwrap(), &p, &mut scratch, TensorMut::new(shape, &mut out).unwrap()).unwrap();

        let pooled = gap(&x, s);
        let pad = (k - 1) / 2;
        for b in 0..n {
            let gates: Vec<i8> = (0..c).map(|ch| {
                let mut acc = i64::from(bias.unwrap_or(0));
                for (t, &f) in filter.iter().enumerate() {
                    if let Some(src) = (ch + t).checked_sub(pad).filter(|&i| i < c) {
                        acc += (pooled[b * c + src] - i64::from(in_zp)) * i64::from(f);
                    }
                }
                lut.lookup(finish(acc, conv_requant.multiplier(), conv_requant.shift(), conv_out_zp, -128, 127))
            }).collect();
            for y in 0..h { for xx in 0..w { for ch in 0..c {
                let i = at(s, b, y, xx, ch);
                let prod = (i64::from(x[i]) - i64::from(in_zp)) * (i64::from(gates[ch]) + i64::from(gate_offset));
                prop_assert_eq!(out[i], finish(prod, scale.output.multiplier(), scale.output.shift(), in_zp, -128, 127));
            }}}
        }
    }

    #[test]
    fn scse_matches_composition(
        n in 1usize..=2, h in 1usize..=5, w in 1usize..=5, c in 1usize..=10, r in 1usize..=4,
        in_zp in -20i32..=20, seed in any::<u64>(),
    ) {
        let s = [n, h, w, c];
        let cr = c.div_ceil(r);
        let mut d = Data::new(seed);
        let x = d.i8s(n * h * w * c);
        let (w1, b1, w2, b2, ws) = (d.i8s(cr * c), d.i32s(cr, -500, 500), d.i8s(c * cr), d.i32s(c, -500, 500), d.i8s(c));
        let (r1, r2, rs) = (rq(&mut d, -9, -6), rq(&mut d, -9, -6), rq(&mut d, -10, -7));
        let (lut_c, goff) = gate_lut(seed);
        let (lut_s, _) = gate_lut(seed / 3);
        let (z1, z2, zs) = (d.range(-128, -100) as i32, d.range(-5, 5) as i32, d.range(-5, 5) as i32);
        let mul = |out: Requant| MulParams { input1_offset: -in_zp, input2_offset: goff, output: out, output_offset: 0, activation: Activation::NONE };
        let (mc, ms) = (mul(rq(&mut d, -9, -8)), mul(rq(&mut d, -9, -8)));
        let combine = AddParams {
            input1_offset: 0, input1: rq(&mut d, 0, 0), input2_offset: 0, input2: rq(&mut d, 0, 0),
            left_shift: 20, output: rq(&mut d, -20, -20), output_offset: in_zp, activation: Activation::NONE,
        };
        let p = ScseParams {
            squeeze: ConvWeights { filter: Tensor::new(Shape::new(cr, 1, 1, c), &w1).unwrap(), bias: Some(&b1), requant: Requantization::PerTensor(r1) },
            squeeze_params: FullyConnectedParams { input_offset: -in_zp, filter_offset: 0, output_offset: z1, activation: Activation::relu(z1).unwrap() },
            excite: ConvWeights { filter: Tensor::new(Shape::new(c, 1, 1, cr), &w2).unwrap(), bias: Some(&b2), requant: Requantization::PerTensor(r2) },
            excite_params: FullyConnectedParams { input_offset: -z1, filter_offset: 0, output_offset: z2, activation: Activation::NONE },
            channel_gate: &lut_c,
            channel_scale: mc,
            spatial: ConvWeights { filter: Tensor::new(Shape::new(1, 1, 1, c), &ws).unwrap(), bias: None, requant: Requantization::PerTensor(rs) },
            spatial_params: ConvParams::new(Geometry::UNIT, -in_zp, zs),
            spatial_gate: &lut_s,
            spatial_scale: ms,
            combine,
        };
        let shape = Shape::new(n, h, w, c);
        let mut scratch = vec![0i8; p.scratch_len(shape)];
        let mut out = sentinel(x.len());
        scse(Tensor::new(shape, &x).unwrap(), &p, &mut scratch, TensorMut::new(shape, &mut out).unwrap()).unwrap();
        // The optimised kernel: the same bytes.
        let mut fast = sentinel(x.len());
        optimized::scse(Tensor::new(shape, &x).unwrap(), &p, &mut scratch, TensorMut::new(shape, &mut fast).unwrap()).unwrap();
        prop_assert_eq!(&fast, &out);

        let f = |acc: i64, r: Requant, off: i32, lo: i32| finish(acc, r.multiplier(), r.shift(), off, lo, 127);
        let pooled = gap(&x, s);
        for b in 0..n {
            let squeezed: Vec<i8> = (0..cr).map(|o| {
                let acc = i64::from(b1[o]) + (0..c).map(|i| (pooled[b * c + i] - i64::from(in_zp)) * i64::from(w1[o * c + i])).sum::<i64>();
                f(acc, r1, z1, z1)
            }).collect();
            let cgate: Vec<i8> = (0..c).map(|o| {
                let acc = i64::from(b2[o]) + (0..cr).map(|i| (i64::from(squeezed[i]) - i64::from(z1)) * i64::from(w2[o * cr + i])).sum::<i64>();
                lut_c.lookup(f(acc, r2, z2, -128))
            }).collect();
            for y in 0..h { for xx in 0..w {
                let px: Vec<i64> = (0..c).map(|k| i64::from(x[at(s, b, y, xx, k)]) - i64::from(in_zp)).collect();
                let sacc: i64 = px.iter().zip(&ws).map(|(v, &wv)| v * i64::from(wv)).sum();
                let sgate = lut_s.lookup(f(sacc, rs, zs, -128));
                for k in 0..c {
                    let xc = f(px[k] * (i64::from(cgate[k]) + i64::from(goff)), mc.output, 0, -128);
                    let xs = f(px[k] * (i64::from(sgate) + i64::from(goff)), ms.output, 0, -128);
                    let a = common::requant(i64::from(xc) << 20, combine.input1.multiplier(), 0);
                    let bb = common::requant(i64::from(xs) << 20, combine.input2.multiplier(), 0);
                    prop_assert_eq!(out[at(s, b, y, xx, k)], f(a + bb, combine.output, in_zp, -128), "at {:?}", (b, y, xx, k));
                }
            }}
        }
    }
}

#[test]
fn attention_scratch_and_kernel_errors() {
    let x = [0i8; 2 * 2 * 4];
    let shape = Shape::new(1, 2, 2, 4);
    let (lut, _) = gate_lut(1);
    let scale = MulParams {
        input1_offset: 0,
        input2_offset: 128,
        output: Requant::IDENTITY,
        output_offset: 0,
        activation: Activation::NONE,
    };
    let even = [1i8, 2];
    let p = EcaParams {
        input_offset: 0,
        filter: &even,
        bias: None,
        conv_requant: Requant::IDENTITY,
        conv_output_offset: 0,
        gate: &lut,
        scale,
    };
    let mut out = sentinel(x.len());
    let mut scratch = vec![0i8; EcaParams::scratch_len(shape)];
    let t = Tensor::new(shape, &x).unwrap();
    assert_eq!(eca(t, &p, &mut scratch, TensorMut::new(shape, &mut out).unwrap()), Err(KernelError::BadWindow));
    let odd = [1i8, 2, 3];
    let p = EcaParams { filter: &odd, ..p };
    let mut small = vec![0i8; EcaParams::scratch_len(shape) - 1];
    assert_eq!(eca(t, &p, &mut small, TensorMut::new(shape, &mut out).unwrap()), Err(KernelError::ScratchTooSmall));
    let bad = EcaParams { scale: MulParams { output_offset: 300, ..scale }, ..p };
    assert_eq!(eca(t, &bad, &mut scratch, TensorMut::new(shape, &mut out).unwrap()), Err(KernelError::BadOffset));
    assert!(out.iter().all(|&v| v == 0x5a), "output written before an error");
}

/// Each way an scSE call can be wrong gives the optimised kernel the
/// reference's error, with `output` untouched by both.
#[test]
fn optimized_scse_fails_as_the_reference_does() {
    let shape = Shape::new(1, 3, 2, 4);
    let x: Vec<i8> = (0..24).map(|i| (i * 37 % 251) as i8).collect();
    let (squeeze, excite, spatial) = ([3i8; 8], [-2i8; 8], [5i8; 4]);
    let (lut, goff) = gate_lut(7);
    let r = Requant::new(1 << 30, -6).unwrap();
    let plain =
        FullyConnectedParams { input_offset: 3, filter_offset: 0, output_offset: -2, activation: Activation::NONE };
    let mul =
        MulParams { input1_offset: 3, input2_offset: goff, output: r, output_offset: 1, activation: Activation::NONE };
    let p = ScseParams {
        squeeze: ConvWeights {
            filter: Tensor::new(Shape::new(2, 1, 1, 4), &squeeze).unwrap(),
            bias: None,
            requant: Requantization::PerTensor(r),
        },
        squeeze_params: plain,
        excite: ConvWeights {
            filter: Tensor::new(Shape::new(4, 1, 1, 2), &excite).unwrap(),
            bias: None,
            requant: Requantization::PerTensor(r),
        },
        excite_params: plain,
        channel_gate: &lut,
        channel_scale: mul,
        spatial: ConvWeights {
            filter: Tensor::new(Shape::new(1, 1, 1, 4), &spatial).unwrap(),
            bias: None,
            requant: Requantization::PerTensor(r),
        },
        spatial_params: ConvParams::new(Geometry::UNIT, 3, 0),
        spatial_gate: &lut,
        spatial_scale: mul,
        combine: AddParams {
            input1_offset: -1,
            input1: r,
            input2_offset: -1,
            input2: r,
            left_shift: 20,
            output: r,
            output_offset: 0,
            activation: Activation::NONE,
        },
    };
    let bad_offset = MulParams { output_offset: 300, ..mul };
    let wide = [5i8; 8];
    let cases = [
        ("valid", p, shape, 0),
        ("scratch", p, shape, 1),
        ("channel scale", ScseParams { channel_scale: bad_offset, ..p }, shape, 0),
        ("spatial scale", ScseParams { spatial_scale: bad_offset, ..p }, shape, 0),
        // Two faults: the first the reference meets decides the error.
        ("channel scale and output shape", ScseParams { channel_scale: bad_offset, ..p }, Shape::new(1, 2, 3, 4), 0),
        (
            "spatial filter and combine",
            ScseParams {
                spatial: ConvWeights { filter: Tensor::new(Shape::new(2, 1, 1, 4), &wide).unwrap(), ..p.spatial },
                combine: AddParams { left_shift: 30, ..p.combine },
                ..p
            },
            shape,
            0,
        ),
        ("combine", ScseParams { combine: AddParams { left_shift: 30, ..p.combine }, ..p }, shape, 0),
        ("output shape", p, Shape::new(1, 2, 3, 4), 0),
        (
            "spatial filter",
            ScseParams {
                spatial: ConvWeights { filter: Tensor::new(Shape::new(2, 1, 1, 4), &wide).unwrap(), ..p.spatial },
                ..p
            },
            shape,
            0,
        ),
    ];
    for (name, params, out_shape, short) in cases {
        let mut results = Vec::new();
        for kernel in [scse, optimized::scse] {
            let mut scratch = vec![0i8; p.scratch_len(shape) - short];
            let mut out = sentinel(x.len());
            let r = kernel(
                Tensor::new(shape, &x).unwrap(),
                &params,
                &mut scratch,
                TensorMut::new(out_shape, &mut out).unwrap(),
            );
            if r.is_err() {
                assert!(out.iter().all(|&v| v == 0x5a), "{name}: output written before an error");
            }
            results.push((r, out));
        }
        assert_eq!(results[0], results[1], "{name}");
        assert_eq!(results[0].0.is_ok(), name == "valid", "{name}: {:?}", results[0].0);
    }
}
