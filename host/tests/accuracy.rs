//! Accuracy regression of the shipped int8 weights: on the 16 committed
//! sample pairs and on a 64-pair render with a fixed seed, the errors must
//! not exceed the figures measured when the weights were shipped
//! (`weights/blobs/vipe-eval-*.json`) by more than a stated margin. The
//! int8 pipeline is deterministic, so any drift is a real change.
//!
//! On the same render, the int8 pipeline's errors must stay within 10 % of
//! those of the float checkpoints it was quantised from
//! (`weights/checkpoints/`), the bound on what quantisation may
//! cost.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use orbpose_core::model::vipe::{GRID_HEIGHT, GRID_WIDTH};
use orbpose_host::commands::eval::evaluate;
use orbpose_host::eval::pipeline::{Fuser, PipelineArgs, Precision, load_float};
use orbpose_host::parity::AlignedBlob;
use orbpose_host::train::data::Dataset;

/// Allowed growth of each error over its recorded value: 2 % plus a floor.
const RELATIVE_MARGIN: f64 = 0.02;
const POS_FLOOR_MM: f64 = 1.0;
const ORI_FLOOR_DEG: f64 = 0.05;

fn recorded(name: &str) -> serde_json::Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/blobs").join(name);
    serde_json::from_str(&std::fs::read_to_string(&path).expect("recorded figures")).expect("JSON")
}

fn check(data: &Dataset, record: &serde_json::Value, what: &str) {
    let shipped = PipelineArgs::shipped().build().expect("the shipped weights");
    let now = evaluate(data, &shipped).expect("evaluate the shipped weights").report;
    for (key, floor) in [("e_pos_mm", POS_FLOOR_MM), ("e_ori_deg", ORI_FLOOR_DEG)] {
        let (was, is) = (record[key].as_f64().expect("recorded"), now[key].as_f64().expect("measured"));
        println!("{what}: {key} recorded {was:.3}, now {is:.3}");
        assert!(is <= was * (1.0 + RELATIVE_MARGIN) + floor, "{what}: {key} {is:.3} exceeds recorded {was:.3}");
    }
    println!("{what}: ESA score {:.4}", now["esa_score"].as_f64().unwrap_or(f64::NAN));
}

#[test]
fn shipped_weights_hold_their_accuracy_on_the_sample() {
    let data = orbpose_host::samples::dataset().expect("sample");
    check(&data, &recorded("vipe-eval-samples.json"), "16 sample pairs");
}

/// The 64-pair render (test split, seed 3), made once for this file's tests.
fn render64() -> &'static Dataset {
    static DATA: OnceLock<Dataset> = OnceLock::new();
    DATA.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("accuracy-render");
        let _ = std::fs::remove_dir_all(&dir);
        let status = Command::new(env!("CARGO_BIN_EXE_orbpose"))
            .args(["render", "--out", dir.to_str().unwrap(), "--split", "test", "--seed", "3", "--count", "64"])
            .args(["--downscale", "4", "--quiet"])
            .status()
            .expect("run orbpose render");
        assert!(status.success());
        Dataset::load(&dir, GRID_WIDTH, GRID_HEIGHT, None).expect("rendered pairs")
    })
}

#[test]
fn shipped_weights_hold_their_accuracy_on_a_fixed_render() {
    check(render64(), &recorded("vipe-eval-render64.json"), "64 rendered pairs (seed 3)");
}

/// Most the int8 errors may differ from the float ones, relative.
const INT8_VS_FLOAT: f64 = 0.10;

fn checkpoint(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/checkpoints").join(name)
}

#[test]
fn int8_errors_are_within_ten_percent_of_float() {
    let data = render64();
    let int8 = evaluate(data, &PipelineArgs::shipped().build().expect("blobs")).expect("int8").report;
    let float = PipelineArgs {
        precision: Precision::Float,
        fusion_checkpoint: Some(checkpoint("vipe-fusion.safetensors")),
        pose_checkpoint: Some(checkpoint("vipe-pose.safetensors")),
        ..PipelineArgs::shipped()
    };
    let float = evaluate(data, &float.build().expect("checkpoints")).expect("float").report;
    assert_eq!(float["precision"], "float");
    for key in ["e_pos_mm", "e_ori_deg"] {
        let (q, f) = (int8[key].as_f64().expect("int8"), float[key].as_f64().expect("float"));
        println!("64 rendered pairs: {key} int8 {q:.3}, float {f:.3} ({:+.1} %)", 100.0 * (q - f) / f);
        assert!((q - f).abs() <= INT8_VS_FLOAT * f, "{key}: int8 {q:.3} is not within 10 % of float {f:.3}");
    }
}

/// `--fusion-blob` (training, calibrating or re-centring a pose network on
/// the images it sees on board) fuses exactly as the int8 pipeline does
/// before its pose network, and not as the float fusion network does.
#[test]
fn int8_fused_images_are_the_ones_the_pipeline_feeds_its_pose_network() {
    let data = orbpose_host::samples::dataset().expect("sample");
    let blob = AlignedBlob::new(orbpose_weights::find("vipe-fusion.blob").expect("shipped fusion blob").bytes);
    let int8 = Fuser::Int8(blob).images(&data).expect("int8 fusion");
    let mut seen = Vec::new();
    PipelineArgs::shipped()
        .build()
        .expect("blobs")
        .each(data.samples.iter().map(|s| (s.visible.clone(), s.infrared.clone())), |_, _, rgb, _| {
            seen.push(rgb.to_vec());
        })
        .expect("int8 pipeline");
    assert_eq!(int8.len(), data.samples.len());
    assert!(int8 == seen, "the int8 fused images differ from the pipeline's pose input");
    let net = load_float("vipe-fusion", &checkpoint("vipe-fusion.safetensors")).expect("fusion checkpoint");
    let float = Fuser::Float(Box::new(net)).images(&data).expect("float fusion");
    let differing = int8.iter().zip(&float).filter(|(a, b)| a != b).count();
    println!("16 sample pairs: {differing} int8-fused images differ from the float-fused ones");
    assert_eq!(differing, data.samples.len(), "every pair's int8 fusion should differ somewhere from the float one");
}
