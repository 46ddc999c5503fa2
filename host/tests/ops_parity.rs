//! The operators of the implicit-pose family (max pool, scSE, the implicit
//! query, bilinear resize) and the test network that holds every operator:
//! the int8 core against the float definition in candle, each op behind a
//! convolution so that its input is a calibrated activation rather than the
//! image. Seeded He-initialised weights, batch norms settled and ranges
//! calibrated on synthetic images (as the VIPE parity tests). A wrong
//! channel order, neighbour or code in either implementation drops the
//! figure far below the floor; the kernels' own exactness is tested in
//! core.

use orbpose_core::layout::Shape;
use orbpose_core::model::testnet::TEST_NET;
use orbpose_core::model::{Arch, Fused};
use orbpose_host::parity::{self, AlignedBlob};
use orbpose_host::quantize::{SeededExport, export_seeded};

const TEST_IMAGES: usize = 3;

/// SQNR floor (dB) of an operator's output. Its input, a calibrated
/// convolution output, is 32–42 dB itself; a broken operator gives under
/// 10 dB.
const MIN_OP_SQNR_DB: f64 = 25.0;
/// Most SQNR an operator may lose against its input (dB): scSE, with six
/// requantised steps inside, loses the most.
const MAX_OP_LOSS_DB: f64 = 6.0;

/// `arch` with seeded weights, run both ways on synthetic images.
fn compare_seeded(arch: &Arch, seed: u64) -> parity::Comparison {
    let opts = SeededExport { seed, images: 8, ..SeededExport::default() };
    let (net, blob) = export_seeded(arch, &opts).expect("export");
    let blob = AlignedBlob::new(&blob);
    let s = arch.shape(arch.input());
    let pixels = parity::synthetic_images(TEST_IMAGES, s.h, s.w, s.c, seed + 100);
    parity::compare(&net, blob.bytes(), &pixels, TEST_IMAGES).expect("compare")
}

/// Runs `arch` both ways on synthetic images and returns each layer's SQNR.
fn layer_sqnr(arch: &Arch, seed: u64) -> Vec<f64> {
    let cmp = compare_seeded(arch, seed);
    let sqnr: Vec<f64> = (0..arch.layer_count()).map(|i| cmp.layer_sqnr_db(i)).collect();
    for (i, l) in arch.layers().iter().enumerate() {
        println!("{} layer {i} {:?} -> {:?}: SQNR {:.1} dB", arch.name(), l.op, arch.shape(l.output), sqnr[i]);
    }
    sqnr
}

/// A conv to 8 channels at `stride`, then `op` on it.
fn behind_conv(name: &'static str, stride: u8, op: impl Fn(&mut Arch, u8) -> u8) -> Arch {
    let mut a = Arch::new(name, Shape::new(1, 12, 16, 3));
    let x = a.input();
    let c = a.conv(x, 8, 3, stride, 1, Fused::Relu, true);
    let y = op(&mut a, c);
    a.output(y);
    assert_eq!(a.check(), Ok(()), "{name} is malformed");
    a
}

fn assert_op(arch: &Arch, seed: u64) {
    let sqnr = layer_sqnr(arch, seed);
    let [.., input, last] = sqnr[..] else { panic!("{}: fewer than two layers", arch.name()) };
    assert!(last >= MIN_OP_SQNR_DB, "{}: output SQNR {last:.1} dB < {MIN_OP_SQNR_DB} dB", arch.name());
    assert!(
        last >= input - MAX_OP_LOSS_DB,
        "{}: output SQNR {last:.1} dB, more than {MAX_OP_LOSS_DB} dB below its input's {input:.1} dB",
        arch.name()
    );
}

#[test]
fn max_pool_int8_matches_float() {
    assert_op(&behind_conv("max-pool", 1, |a, c| a.max_pool(c, 2, 2)), 31);
}

#[test]
fn scse_int8_matches_float() {
    assert_op(&behind_conv("scse", 1, |a, c| a.scse(c, 2)), 32);
}

#[test]
fn implicit_query_int8_matches_float() {
    assert_op(&behind_conv("implicit-query", 2, |a, c| a.implicit_query(c, 2, 3)), 33);
}

#[test]
fn implicit_query_decoded_by_a_1x1_mlp_matches_float() {
    let arch = behind_conv("implicit-mlp", 2, |a, c| {
        let q = a.implicit_query(c, 2, 2);
        let h = a.conv(q, 16, 1, 1, 1, Fused::Relu, false);
        a.conv(h, 8, 1, 1, 1, Fused::None, false)
    });
    assert_op(&arch, 34);
}

#[test]
fn resize_bilinear_int8_matches_float() {
    assert_op(&behind_conv("resize", 2, |a, c| a.resize_bilinear(c, 2)), 35);
}

#[test]
fn test_net_with_every_operator_matches_float() {
    let sqnr = layer_sqnr(&TEST_NET, 36);
    // A network this small and random accumulates less than the VIPE ones;
    // every layer stays well above the noise of a broken operator (< 10 dB).
    for (i, s) in sqnr.iter().enumerate() {
        assert!(*s >= 20.0, "test-net layer {i}: SQNR {s:.1} dB < 20 dB");
    }
}

/// Share of pixels whose argmax over channels agrees between the two
/// (NHWC, `c` channels).
fn argmax_agreement(a: &[f32], b: &[f32], c: usize) -> f64 {
    let argmax = |v: &[f32]| v.iter().enumerate().max_by(|x, y| x.1.total_cmp(y.1)).map_or(0, |m| m.0);
    let pixels = a.len() / c;
    let same = a.chunks_exact(c).zip(b.chunks_exact(c)).filter(|(x, y)| argmax(x) == argmax(y)).count();
    same as f64 / pixels as f64
}

/// The implicit-pose networks with seeded weights: every output's SQNR
/// over the test images, and the SRM's region classes on nearly every
/// pixel; every layer printed.
#[test]
fn implicit_pose_networks_int8_match_float() {
    use orbpose_core::model::implicit::{
        BOX_OUTPUT, DETECTOR, HEATMAP_OUTPUT, MASK_OUTPUT, POSE, POSE_BILINEAR, POSE_DEEP, POSE_PLAIN_RT, RT_OUTPUT,
        SRM_OUTPUT, XYZ_OUTPUT,
    };
    // Random weights through up to 51 layers: the SQNR falls from 41 dB
    // after the first layer to about 13 dB at the last (printed; VIPE's
    // 33-layer pose net ends near 16 dB). A wrong operator, neighbour or
    // channel order gives under 5 dB.
    const MIN_OUTPUT_SQNR_DB: f64 = 10.0;
    const MIN_SRM_AGREEMENT: f64 = 0.8;
    // The shipped network (deep) too: its DP-PnP head's 32-channel 32×32
    // convolutions are the shape candle 0.9.2 got wrong (float/conv.rs).
    for (arch, seed) in [(&POSE, 41), (&POSE_BILINEAR, 42), (&POSE_PLAIN_RT, 43), (&POSE_DEEP, 45), (&DETECTOR, 44)] {
        let cmp = compare_seeded(arch, seed);
        println!("{} ({} layers):", arch.name(), arch.layer_count());
        for (i, l) in arch.layers().iter().enumerate() {
            println!("  layer {i:2} {:?} -> {:?}: SQNR {:.1} dB", l.op, arch.shape(l.output), cmp.layer_sqnr_db(i));
        }
        let detector = arch.name() == "implicit-detect";
        let outputs: &[usize] =
            if detector { &[HEATMAP_OUTPUT, BOX_OUTPUT] } else { &[MASK_OUTPUT, SRM_OUTPUT, XYZ_OUTPUT, RT_OUTPUT] };
        for &o in outputs {
            let pairs: Vec<_> = (0..TEST_IMAGES).map(|k| cmp.output(arch, o, k)).collect();
            let float: Vec<f32> = pairs.iter().flat_map(|p| p.float.iter().copied()).collect();
            let int8: Vec<f32> = pairs.iter().flat_map(|p| p.int8.iter().copied()).collect();
            let sqnr = parity::sqnr_db(&float, &int8);
            let worst = pairs.iter().map(|p| p.max_abs_error() / p.range).fold(0f32, f32::max);
            println!("  output {o}: SQNR {sqnr:.1} dB, largest error {worst:.3} of the range");
            assert!(sqnr >= MIN_OUTPUT_SQNR_DB, "{} output {o}: SQNR {sqnr:.1} dB", arch.name());
        }
        if !detector {
            for k in 0..TEST_IMAGES {
                let srm = cmp.output(arch, SRM_OUTPUT, k);
                let agree = argmax_agreement(&srm.float, &srm.int8, arch.shape(arch.outputs()[SRM_OUTPUT]).c);
                println!("  input {k}: SRM region agreement {:.1} %", 100.0 * agree);
                assert!(agree >= MIN_SRM_AGREEMENT, "{}: SRM agrees on {:.1} %", arch.name(), 100.0 * agree);
            }
        }
    }
}
