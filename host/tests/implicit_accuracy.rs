//! The shipped implicit-pose blob (`weights/blobs/implicit-pose.blob`)
//! against the float checkpoint it was quantised from
//! (`weights/checkpoints/implicit-pose.safetensors`) and against the
//! figures recorded when it shipped, on a fixed render: 40 multi-object
//! scenes (test split, seed 4), ROIs from the ground-truth boxes, the
//! shipped fusion checkpoint's fused images (what `orbpose eval-implicit`
//! does).
//!
//! - **int8 vs float**, the bound VIPE's weights are held to: the int8 mean
//!   ADD(-S) error of the network's pose, of EPnP on its maps and of the
//!   two fused within 10 % of the float model's, the mask IoU within 0.01
//!   and the XYZ error within 5 %.
//! - **Regression**: the int8 figures no worse than
//!   `weights/blobs/implicit-eval-render40.json` (written by
//!   `orbpose eval-implicit --blob ... --json` on the same render) by more
//!   than a stated margin. The int8 core is deterministic, so any drift is
//!   a real change.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use orbpose_core::model::Arch;
use orbpose_core::model::implicit::CROPS;
use orbpose_core::pose::RigidPose;
use orbpose_host::eval::add;
use orbpose_host::eval::pipeline::{blob_arch, load_float};
use orbpose_host::implicit::data::GtSet;
use orbpose_host::implicit::eval::{InstanceResult, Predictor, evaluate, report};
use orbpose_host::parity::AlignedBlob;

fn weights(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights").join(path)
}

/// The render and its fused images, made once for this file's tests.
fn render() -> &'static (GtSet, Vec<Vec<u8>>) {
    static DATA: OnceLock<(GtSet, Vec<Vec<u8>>)> = OnceLock::new();
    DATA.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("implicit-accuracy-render");
        let _ = std::fs::remove_dir_all(&dir);
        let status = Command::new(env!("CARGO_BIN_EXE_orbpose"))
            .args(["render", "--out", dir.to_str().unwrap(), "--split", "test", "--seed", "4", "--count", "40"])
            .args(["--objects", "multi", "--regions", "16", "--downscale", "4", "--quiet"])
            .status()
            .expect("run orbpose render");
        assert!(status.success());
        let set = GtSet::load(&dir, None).expect("rendered scenes");
        let fusion = load_float("vipe-fusion", &weights("checkpoints/vipe-fusion.safetensors")).expect("fusion");
        let images = orbpose_host::train::fused_images(&fusion, &set.images).expect("fused images");
        (set, images)
    })
}

/// The default minimum visible fraction of `eval-implicit`.
const MIN_VISIBLE: f32 = 0.1;

fn shipped_blob() -> AlignedBlob {
    AlignedBlob::new(&std::fs::read(weights("blobs/implicit-pose.blob")).expect("the shipped blob"))
}

/// The pose variant `blob` was exported for (the shipped checkpoint is of
/// the same).
fn arch_of(blob: &AlignedBlob) -> &'static Arch {
    blob_arch(blob, "implicit-pose").expect("a known description")
}

fn int8_results() -> &'static Vec<InstanceResult> {
    static RESULTS: OnceLock<Vec<InstanceResult>> = OnceLock::new();
    RESULTS.get_or_init(|| {
        let (set, images) = render();
        let blob = shipped_blob();
        let arch = arch_of(&blob);
        evaluate(set, images, &Predictor::Int8 { arch, blob: &blob }, MIN_VISIBLE, None, CROPS)
            .expect("int8 evaluation")
    })
}

/// Mean ADD(-S) error in mm of the estimates `pick` gives, over the
/// instances where both precisions produced one (`other` the other
/// precision's results, in the same order).
fn mean_add_mm(
    set: &GtSet,
    mine: &[InstanceResult],
    other: &[InstanceResult],
    pick: fn(&InstanceResult) -> Option<RigidPose>,
) -> f64 {
    let errors: Vec<f64> = mine
        .iter()
        .zip(other)
        .filter_map(|(r, o)| {
            pick(o)?;
            let model = &set.objects[set.instances[r.instance].object];
            let error = if model.symmetric { add::add_s } else { add::add };
            error(&model.points, &pick(r)?, &r.truth)
        })
        .collect();
    assert!(errors.len() >= 50, "only {} instances have both estimates", errors.len());
    1000.0 * errors.iter().sum::<f64>() / errors.len() as f64
}

/// The shipped checkpoint loaded as another description: the error names
/// the one it is; `eval-implicit` refuses weights of another family
/// before it reads any scene.
#[test]
fn a_checkpoint_loaded_as_another_model_names_its_own() {
    let path = weights("checkpoints/implicit-pose.safetensors");
    let name = orbpose_host::inspect::name_of(arch_of(&shipped_blob())).expect("a named description");
    assert_eq!(orbpose_host::eval::pipeline::models_of_checkpoint(&path), [name]);
    let other = if name == "implicit-pose" { "implicit-pose-deep" } else { "implicit-pose" };
    let error = load_float(other, &path).map(|_| ()).expect_err("a checkpoint of another description");
    assert!(error.contains(&format!("it holds `{name}`: pass --model {name}")), "{error}");

    let fusion = weights("checkpoints/vipe-fusion.safetensors");
    let detector = weights("blobs/implicit-detect.blob");
    let shipped = path.to_str().unwrap();
    for (args, wanted) in [
        (vec!["--checkpoint", fusion.to_str().unwrap()], "is no checkpoint of `implicit-pose`"),
        (vec!["--checkpoint", shipped, "--model", "vipe-fusion"], "`vipe-fusion` is not `implicit-pose`"),
        (vec!["--blob", detector.to_str().unwrap()], "holds `implicit-detect`, not `implicit-pose`"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_orbpose"))
            .args(["eval-implicit", "--data", "/nonexistent"])
            .args(&args)
            .output()
            .expect("run orbpose eval-implicit");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(wanted), "{args:?}: {stderr}");
    }
}

/// `train --objects` or `--half-turn` naming an object the folder does not
/// hold: an error that names it and the folder's objects, before any
/// training, and no checkpoint written.
#[test]
fn training_on_an_unknown_object_names_the_folders_objects() {
    let (set, _) = render();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("implicit-accuracy-render");
    let out_dir = tempfile::Builder::new().prefix("orbpose-train-objects-").tempdir().unwrap();
    let out = out_dir.path().join("pose.safetensors");
    let fusion = weights("checkpoints/vipe-fusion.safetensors");
    let known = set.objects.first().expect("an object").name.clone();
    for flag in ["--objects", "--half-turn"] {
        let run = Command::new(env!("CARGO_BIN_EXE_orbpose"))
            .args(["train", "--stage", "implicit-pose", "--epochs", "1", "--data", dir.to_str().unwrap()])
            .args(["--fusion", fusion.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .args([flag, &format!("{known},debris-42")])
            .output()
            .expect("run orbpose train");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{flag}: {stderr}");
        assert!(stderr.contains(&format!("{flag}: no object `debris-42` in the folder")), "{flag}: {stderr}");
        for o in &set.objects {
            assert!(stderr.contains(&o.name), "{flag}: {} not named: {stderr}", o.name);
        }
        assert!(!stderr.contains("epoch"), "{flag}: it trained: {stderr}");
        assert!(std::fs::read_dir(out_dir.path()).unwrap().next().is_none(), "{flag}: it wrote a file");
    }
}

#[test]
fn int8_tracks_its_float_checkpoint() {
    let (set, images) = render();
    let name = orbpose_host::inspect::name_of(arch_of(&shipped_blob())).expect("a named description");
    let net = load_float(name, &weights("checkpoints/implicit-pose.safetensors")).expect("checkpoint");
    let float = evaluate(set, images, &Predictor::Float(&net), MIN_VISIBLE, None, CROPS).expect("float evaluation");
    let int8 = int8_results();
    assert_eq!(float.len(), int8.len());
    let (rf, ri) = (report(set, &float, "float"), report(set, int8, "int8"));
    for (what, pick) in [
        ("network", (|r: &InstanceResult| r.network) as fn(&InstanceResult) -> Option<RigidPose>),
        ("epnp", |r: &InstanceResult| r.epnp),
        ("fused", |r: &InstanceResult| r.fused),
    ] {
        let (f, i) = (mean_add_mm(set, &float, int8, pick), mean_add_mm(set, int8, &float, pick));
        println!(
            "{what}: mean ADD(-S) error float {f:.1} mm, int8 {i:.1} mm; recall float {:.3}, int8 {:.3}",
            rf[what]["recall"], ri[what]["recall"]
        );
        assert!((i - f).abs() <= 0.10 * f, "{what}: int8 {i:.1} mm vs float {f:.1} mm");
    }
    let key = |r: &serde_json::Value, k: &str| r[k].as_f64().expect(k);
    let (iou_f, iou_i) = (key(&rf, "mean_mask_iou"), key(&ri, "mean_mask_iou"));
    let (xyz_f, xyz_i) = (key(&rf, "mean_xyz_error_mm"), key(&ri, "mean_xyz_error_mm"));
    println!(
        "{} instances: mask IoU float {iou_f:.4}, int8 {iou_i:.4}; XYZ error {xyz_f:.1} / {xyz_i:.1} mm",
        float.len()
    );
    assert!((iou_i - iou_f).abs() <= 0.01, "mask IoU {iou_i} vs {iou_f}");
    assert!((xyz_i - xyz_f).abs() <= 0.05 * xyz_f, "XYZ error {xyz_i} vs {xyz_f}");
}

/// Allowed loss of recall (absolute) and growth of the map errors
/// (relative) against the recorded figures.
const RECALL_MARGIN: f64 = 0.01;
const RELATIVE_MARGIN: f64 = 0.02;

#[test]
fn int8_holds_its_recorded_accuracy() {
    let (set, _) = render();
    let now = report(set, int8_results(), "int8");
    let path = weights("blobs/implicit-eval-render40.json");
    let was: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("recorded figures")).expect("JSON");
    assert_eq!(now["instances"], was["instances"], "the render changed");
    for what in ["network", "epnp", "fused"] {
        let (w, n) = (was[what]["recall"].as_f64().unwrap(), now[what]["recall"].as_f64().unwrap());
        println!("{what}: ADD(-S) recall recorded {w:.3}, now {n:.3}");
        assert!(n >= w - RECALL_MARGIN, "{what}: recall {n:.3} below recorded {w:.3}");
    }
    let (w, n) = (was["mean_xyz_error_mm"].as_f64().unwrap(), now["mean_xyz_error_mm"].as_f64().unwrap());
    println!("XYZ error recorded {w:.2} mm, now {n:.2} mm");
    assert!(n <= w * (1.0 + RELATIVE_MARGIN), "XYZ error {n:.2} mm exceeds recorded {w:.2} mm");
    let (w, n) = (was["mean_mask_iou"].as_f64().unwrap(), now["mean_mask_iou"].as_f64().unwrap());
    assert!(n >= w - 0.005, "mask IoU {n:.4} below recorded {w:.4}");
}
