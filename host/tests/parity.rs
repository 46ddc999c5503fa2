//! Parity of the int8 core with the float reference, for the VIPE fusion
//! and pose networks with seeded, properly initialised random weights whose
//! batch-norm statistics and activation ranges are calibrated on synthetic
//! images. Figures are printed (`--nocapture`); the thresholds are the
//! model issue's.

use orbpose_core::model::Arch;
use orbpose_core::model::vipe::{FUSION, ORIENTATION_OUTPUT, POSE, XY_OUTPUT, Z_OUTPUT};
use orbpose_host::float::FloatNet;
use orbpose_host::parity::{self, AlignedBlob, psnr_db, softmax, total_variation};
use orbpose_host::quantize::{SeededExport, export_seeded};

const CALIBRATION_IMAGES: usize = 8;
const TEST_IMAGES: usize = 3;

/// XY and Z: largest |int8 − float| as a share of the output's calibrated
/// range. Random weights through 33 layers accumulate noise (final-layer
/// SQNR about 16 dB); trained weights are held to tighter figures.
const XY_Z_TOLERANCE: f32 = 0.10;
/// Orientation: total-variation distance between the softmax PMFs.
const PMF_TV_TOLERANCE: f64 = 0.10;

/// A float net with seeded weights, settled batch norms and calibrated
/// ranges, and its int8 blob.
fn build(arch: &Arch, seed: u64) -> (FloatNet, AlignedBlob) {
    let opts = SeededExport { seed, images: CALIBRATION_IMAGES, ..SeededExport::default() };
    let (net, blob) = export_seeded(arch, &opts).expect("export");
    (net, AlignedBlob::new(&blob))
}

fn print_layers(arch: &Arch, cmp: &parity::Comparison) {
    for (i, l) in arch.layers().iter().enumerate() {
        println!("  layer {i:2} {:?} -> {:?}: SQNR {:5.1} dB", l.op, arch.shape(l.output), cmp.layer_sqnr_db(i));
    }
}

#[test]
fn fusion_int8_matches_float() {
    let (net, blob) = build(&FUSION, 11);
    let s = FUSION.shape(FUSION.input());
    let pixels = parity::synthetic_images(TEST_IMAGES, s.h, s.w, s.c, 99);
    let cmp = parity::compare(&net, blob.bytes(), &pixels, TEST_IMAGES).expect("compare");
    println!("fusion ({} layers):", FUSION.layer_count());
    print_layers(&FUSION, &cmp);
    for k in 0..TEST_IMAGES {
        let out = cmp.output(&FUSION, 0, k);
        let f: Vec<f32> = out.float.iter().map(|v| v * 255.0).collect();
        let q: Vec<f32> = out.int8.iter().map(|v| v * 255.0).collect();
        let psnr = psnr_db(&f, &q, 255.0);
        println!("  fused image {k}: PSNR int8 vs float {psnr:.1} dB");
        assert!(psnr >= 30.0, "fused PSNR {psnr:.1} dB < 30 dB");
    }
}

#[test]
fn pose_int8_matches_float() {
    let (net, blob) = build(&POSE, 21);
    let s = POSE.shape(POSE.input());
    let pixels = parity::synthetic_images(TEST_IMAGES, s.h, s.w, s.c, 22);
    let cmp = parity::compare(&net, blob.bytes(), &pixels, TEST_IMAGES).expect("compare");
    println!("pose ({} layers):", POSE.layer_count());
    print_layers(&POSE, &cmp);
    for k in 0..TEST_IMAGES {
        let xy = cmp.output(&POSE, XY_OUTPUT, k);
        let z = cmp.output(&POSE, Z_OUTPUT, k);
        let ori = cmp.output(&POSE, ORIENTATION_OUTPUT, k);
        let tv = total_variation(&softmax(&ori.float), &softmax(&ori.int8));
        let (exy, ez) = (xy.max_abs_error() / xy.range, z.max_abs_error() / z.range);
        println!(
            "  input {k}: XY float {:?} int8 {:?}; Z float {:?} int8 {:?}; error/range XY {exy:.3} Z {ez:.3}; PMF TV {tv:.4}",
            xy.float, xy.int8, z.float, z.int8
        );
        assert!(exy <= XY_Z_TOLERANCE, "XY error {exy:.3} of its range > {XY_Z_TOLERANCE}");
        assert!(ez <= XY_Z_TOLERANCE, "Z error {ez:.3} of its range > {XY_Z_TOLERANCE}");
        assert!(tv <= PMF_TV_TOLERANCE, "orientation PMF total variation {tv:.4} > {PMF_TV_TOLERANCE}");
    }
}

#[test]
fn whole_pipeline_int8_matches_float() {
    use orbpose_core::color;
    use orbpose_core::model::pipeline::{PoseScaling, Vipe, Workspace};
    use orbpose_core::orientation::OrientationGrid;

    let (fusion_net, fusion_blob) = build(&FUSION, 31);
    let (pose_net, pose_blob) = build(&POSE, 41);
    let s = POSE.shape(POSE.input());
    let n = s.h * s.w;
    let visible = parity::synthetic_images(1, s.h, s.w, 3, 51);
    let infrared = parity::synthetic_images(1, s.h, s.w, 1, 52);

    // int8, on the core.
    let arena_len =
        orbpose_core::model::Plan::new(&FUSION).arena_len().max(orbpose_core::model::Plan::new(&POSE).arena_len());
    let mut arena = vec![0i8; arena_len];
    let vipe = Vipe::new(
        Some((&FUSION, fusion_blob.bytes())),
        (&POSE, pose_blob.bytes()),
        OrientationGrid::VIPE,
        PoseScaling::DEFAULT,
        &mut arena,
    )
    .expect("pipeline");
    let (mut fused_value, mut fused_rgb, mut scratch) = (vec![0u8; n], vec![0u8; 3 * n], vec![0f32; 729]);
    let mut ws = Workspace {
        arena: &mut arena,
        fused_value: &mut fused_value,
        fused_rgb: &mut fused_rgb,
        orientation: &mut scratch,
    };
    let estimate = vipe.estimate(&visible, &infrared, &mut ws).expect("estimate");
    let raw = vipe.raw_outputs(ws.arena).expect("outputs");
    let (xy_raw, z_raw, logits_raw) = (raw.xy.to_vec(), raw.z.to_vec(), raw.logits.to_vec());
    let fused_int8 = ws.fused_value.to_vec();
    let pose_model = vipe.pose_model();

    // float, on candle, with the same colour arithmetic in between.
    let device = candle_core::Device::Cpu;
    let mut value = vec![0u8; n];
    color::rgb_to_value(&visible, &mut value).unwrap();
    let pair: Vec<u8> = value.iter().zip(&infrared).flat_map(|(&v, &i)| [v, i]).collect();
    let x = parity::images_to_nchw(&pair, 1, s.h, s.w, 2, &device).unwrap();
    let fused = fusion_net.forward(&x, false).unwrap();
    let fused_float = parity::nhwc_item(&fused.tensors[usize::from(FUSION.outputs()[0])], 0).unwrap();
    let fused_float_u8: Vec<u8> = fused_float.iter().map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect();
    let psnr = psnr_db(
        &fused_float_u8.iter().map(|&v| f32::from(v)).collect::<Vec<_>>(),
        &fused_int8.iter().map(|&v| f32::from(v)).collect::<Vec<_>>(),
        255.0,
    );
    let mut rgb = visible.clone();
    color::replace_value(&mut rgb, &fused_float_u8).unwrap();
    let y = pose_net.forward(&parity::images_to_nchw(&rgb, 1, s.h, s.w, 3, &device).unwrap(), false).unwrap();
    let out = |o: usize| parity::nhwc_item(&y.tensors[usize::from(POSE.outputs()[o])], 0).unwrap();
    let deq = |o: usize, q: &[i8]| parity::dequantize(q, pose_model.output_quant(o));
    let (xy_f, z_f, logits_f) = (out(XY_OUTPUT), out(Z_OUTPUT), out(ORIENTATION_OUTPUT));
    let (xy_q, z_q, logits_q) = (deq(XY_OUTPUT, &xy_raw), deq(Z_OUTPUT, &z_raw), deq(ORIENTATION_OUTPUT, &logits_raw));
    let range = |o: usize| 255.0 * pose_model.output_quant(o).scale;
    let err = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
    let (exy, ez) = (err(&xy_f, &xy_q) / range(XY_OUTPUT), err(&z_f, &z_q) / range(Z_OUTPUT));
    let tv = total_variation(&softmax(&logits_f), &softmax(&logits_q));
    println!(
        "pipeline: fused V PSNR int8 vs float {psnr:.1} dB; XY {xy_f:?} vs {xy_q:?}; Z {z_f:?} vs {z_q:?}; \
         error/range XY {exy:.3} Z {ez:.3}; PMF TV {tv:.4}; estimate {estimate:?}"
    );
    assert!(psnr >= 30.0, "fused V PSNR {psnr:.1} dB");
    assert!(exy <= XY_Z_TOLERANCE && ez <= XY_Z_TOLERANCE, "XY {exy:.3}, Z {ez:.3} of range");
    assert!(tv <= PMF_TV_TOLERANCE, "PMF TV {tv:.4}");
    // The estimate is the decoded raw outputs: translation from the scaled heads.
    let t = estimate.pose.translation;
    assert!((t[0] - xy_q[0]).abs() < 1e-6 && (t[2] - (3.0 + z_q[0])).abs() < 1e-6, "{t:?}");
    assert!((0.0..=1.0).contains(&estimate.confidence));
}

/// Per-channel mean of `int8 − float` over the inputs of a graph output,
/// in output steps (scale units).
fn mean_error_steps(cmp: &parity::Comparison, arch: &Arch, o: usize, n: usize, scale: f32) -> Vec<f32> {
    let c = cmp.output(arch, o, 0).float.len();
    (0..c)
        .map(|ch| {
            (0..n).map(|k| cmp.output(arch, o, k)).map(|p| p.int8[ch] - p.float[ch]).sum::<f32>() / (n as f32 * scale)
        })
        .collect()
}

#[test]
fn bias_correction_removes_the_mean_int8_error() {
    use orbpose_core::model::vipe::{PoseConfig, pose};
    use orbpose_host::quantize::{Calibration, IMAGE_INPUT, RangeMethod, export, export_bias_corrected};

    // A deep network small enough to run many times: the pose network at
    // 32×40 with seeded weights and settled batch norms.
    let arch = pose(PoseConfig { height: 32, width: 40, ..PoseConfig::DEFAULT });
    let (net, _) = export_seeded(&arch, &SeededExport { seed: 61, images: 16, ..SeededExport::default() }).unwrap();
    let s = arch.shape(arch.input());
    let n = 16;
    let pixels = parity::synthetic_images(n, s.h, s.w, s.c, 62);
    let x = parity::images_to_nchw(&pixels, n, s.h, s.w, s.c, &candle_core::Device::Cpu).unwrap();
    let calib = Calibration::measure(&net, &[x], RangeMethod::Percentile(99.99)).unwrap();
    let plain = AlignedBlob::new(&export(&net, &calib, IMAGE_INPUT).unwrap());
    let (corrected, shifts) = export_bias_corrected(&net, &calib, &pixels, n).unwrap();
    let corrected = AlignedBlob::new(&corrected);
    // Only dense layers carry a shift, one per output channel.
    for (l, shift) in arch.layers().iter().zip(&shifts) {
        let dense =
            matches!(l.op, orbpose_core::model::Op::Conv2d { .. } | orbpose_core::model::Op::FullyConnected { .. });
        assert_eq!(shift.len(), if dense { arch.shape(l.output).c } else { 0 }, "{:?}", l.op);
    }
    // On the images it was measured on, the heads' mean error goes from
    // about an output step to a small part of one (what is left is the
    // rounding of the last layer's output). The real figure is the pose
    // error on the test split, in the weights manifest.
    let before = parity::compare(&net, plain.bytes(), &pixels, n).unwrap();
    let after = parity::compare(&net, corrected.bytes(), &pixels, n).unwrap();
    let mut arena = vec![0i8; orbpose_core::model::Plan::new(&arch).arena_len()];
    let model = orbpose_core::model::ValidatedModel::new(&arch, plain.bytes(), &mut arena).unwrap();
    let mut largest_before = 0f32;
    for o in [XY_OUTPUT, Z_OUTPUT] {
        let scale = model.output_quant(o).scale;
        let (b, a) = (mean_error_steps(&before, &arch, o, n, scale), mean_error_steps(&after, &arch, o, n, scale));
        println!("output {o}: mean int8 error before {b:?}, after {a:?} output steps");
        largest_before = b.iter().fold(largest_before, |m, v| m.max(v.abs()));
        assert!(a.iter().all(|v| v.abs() <= 0.25), "output {o}: mean error {a:?} steps after correction");
    }
    assert!(largest_before >= 0.4, "nothing to correct: the test network needs a larger mean error");
}

#[test]
fn weights_on_dead_units_do_not_coarsen_a_channels_scale() {
    use candle_core::{Device, Tensor};
    use orbpose_core::model::vipe::{PoseConfig, pose};
    use orbpose_host::quantize::{Calibration, IMAGE_INPUT, RangeMethod, export};

    // The small pose network with seeded weights and settled batch norms;
    // then hidden unit 0 is killed (its bias far below any input) and the
    // Y head given a weight on it 50 times its largest, as training leaves
    // a dead ReLU unit with whatever weight it had.
    let arch = pose(PoseConfig { height: 32, width: 40, ..PoseConfig::DEFAULT });
    let device = Device::Cpu;
    let varmap = candle_nn::VarMap::new();
    let net = FloatNet::new(&arch, &varmap, 71, &device).unwrap();
    let s = arch.shape(arch.input());
    let n = 16;
    let pixels = parity::synthetic_images(n, s.h, s.w, s.c, 72);
    let x = parity::images_to_nchw(&pixels, n, s.h, s.w, s.c, &device).unwrap();
    for _ in 0..40 {
        net.forward(&x, true).unwrap();
    }
    let (hidden, head) = (arch.layer_count() - 4, arch.layer_count() - 3);
    assert_eq!(arch.layers()[head].output, arch.outputs()[XY_OUTPUT]);
    let head_y = {
        let vars = varmap.data().lock().unwrap();
        let bias = &vars[&format!("l{hidden}.bias")];
        let mut b = bias.as_tensor().to_vec1::<f32>().unwrap();
        b[0] = -1e4;
        bias.set(&Tensor::new(b, &device).unwrap()).unwrap();
        let weight = &vars[&format!("l{head}.weight")];
        let mut w = weight.as_tensor().to_vec2::<f32>().unwrap();
        let largest = w[1].iter().fold(0f32, |m, v| m.max(v.abs()));
        w[1][0] = 50.0 * largest;
        weight.set(&Tensor::new(w.clone(), &device).unwrap()).unwrap();
        let b = vars[&format!("l{head}.bias")].as_tensor().to_vec1::<f32>().unwrap();
        (w.swap_remove(1), b[1])
    };
    let calib = Calibration::measure(&net, &[x], RangeMethod::Percentile(99.99)).unwrap();
    let hidden_tensor = usize::from(arch.layers()[hidden].output);
    assert!(calib.silent_channels(hidden_tensor)[0], "the killed unit was not found silent");
    // An input plane that is 0 throughout (blue at pixel 128) is data, not
    // a dead unit: never zeroed.
    let mut blue_off = pixels.clone();
    blue_off.iter_mut().skip(2).step_by(3).for_each(|p| *p = 128);
    let blue_off = parity::images_to_nchw(&blue_off, n, s.h, s.w, s.c, &device).unwrap();
    let blue_off = Calibration::measure(&net, &[blue_off], RangeMethod::Percentile(99.99)).unwrap();
    assert!(!blue_off.silent_channels(usize::from(arch.input()))[2], "an input plane counted as a dead unit");
    assert!(calib.silent_dense_inputs(&arch) >= 1);
    let kept = Calibration { silent: Vec::new(), ..calib.clone() };
    // The Y head's own error: its int8 output against the float head on
    // the int8 hidden layer (the random network's hidden layer is too
    // noisy for the end-to-end error to show one layer's rounding).
    let y_rms = |c: &Calibration| {
        let blob = AlignedBlob::new(&export(&net, c, IMAGE_INPUT).unwrap());
        let cmp = parity::compare(&net, blob.bytes(), &pixels, n).unwrap();
        let sq: f32 = (0..n)
            .map(|k| {
                let h = &cmp.layers[hidden][k].int8;
                let float_head = head_y.1 + head_y.0.iter().zip(h).map(|(w, h)| w * h).sum::<f32>();
                (cmp.output(&arch, XY_OUTPUT, k).int8[1] - float_head).powi(2)
            })
            .sum();
        (sq / n as f32).sqrt()
    };
    let (zeroed, plain) = (y_rms(&calib), y_rms(&kept));
    println!("Y head's own int8 RMS error: {plain:.5} with the dead unit's weight, {zeroed:.5} without");
    assert!(zeroed * 4.0 < plain, "zeroing the dead input's weight should cut the Y error: {zeroed} against {plain}");
}

/// The fusion stage on its own refuses buffers of the wrong size, and
/// leaves them as they were.
#[test]
fn the_fusion_stage_refuses_mismatched_buffers() {
    use orbpose_core::model::Plan;
    use orbpose_core::model::exec::ValidatedModel;
    use orbpose_core::model::pipeline::{PipelineError, fuse_in_place};

    let (_, blob) = build(&FUSION, 31);
    let mut arena = vec![0i8; Plan::new(&FUSION).arena_len()];
    let fusion = ValidatedModel::new(&FUSION, blob.bytes(), &mut arena).expect("fusion blob");
    let s = FUSION.shape(FUSION.input());
    let n = s.h * s.w;
    for (ir, value, rgb) in [(n - 1, n, 3 * n), (n, n + 1, 3 * n), (n, n, 3 * n - 3)] {
        let (infrared, mut v, mut c) = (vec![7u8; ir], vec![9u8; value], vec![11u8; rgb]);
        let r = fuse_in_place(&fusion, &infrared, &mut arena, &mut v, &mut c);
        assert!(matches!(r, Err(PipelineError::Shape)), "{ir}, {value}, {rgb}: {r:?}");
        assert!(v.iter().all(|&x| x == 9) && c.iter().all(|&x| x == 11), "buffers touched");
    }
    let (infrared, mut v, mut c) = (vec![7u8; n], vec![0u8; n], vec![11u8; 3 * n]);
    fuse_in_place(&fusion, &infrared, &mut arena, &mut v, &mut c).expect("the right sizes fuse");
}
