//! `orbpose quantize` + `orbpose inspect --json` on the default embedded
//! configuration (the budgets of the model issue, measured from real
//! blobs), `orbpose run` / `eval` / `demo` on those blobs, and `orbpose
//! refit-heads` on the shipped checkpoint.

use std::path::{Path, PathBuf};
use std::process::Command;

fn orbpose(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_orbpose")).args(args).output().expect("run orbpose");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("inspect");
    std::fs::create_dir_all(&d).expect("mkdir");
    d
}

fn quantize_and_inspect(model: &str, seed: &str) -> serde_json::Value {
    let blob = dir().join(format!("{model}.blob"));
    let (ok, _, err) = orbpose(&["quantize", "--model", model, "--init-seed", seed, "--out", blob.to_str().unwrap()]);
    assert!(ok, "quantize {model}: {err}");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(blob.with_extension("json")).expect("manifest")).expect("JSON");
    assert_eq!(manifest["model"], model);
    assert_eq!(manifest["bytes"].as_u64(), Some(std::fs::metadata(&blob).unwrap().len()));
    let sum = Command::new("sha256sum").arg(&blob).output().expect("sha256sum (coreutils)");
    let sum = String::from_utf8_lossy(&sum.stdout);
    assert_eq!(manifest["sha256"].as_str(), sum.split_whitespace().next());
    assert!(manifest["command"].as_str().unwrap().contains(&format!("--init-seed {seed}")));
    let (ok, out, err) = orbpose(&["inspect", blob.to_str().unwrap(), "--json"]);
    assert!(ok, "inspect {model}: {err}");
    let report: serde_json::Value = serde_json::from_str(&out).expect("inspect prints JSON");
    assert_eq!(report["arch_hash"], manifest["arch_hash"]);
    report
}

/// The default fusion and pose blobs (seeded), quantised and inspected once.
fn defaults() -> &'static (serde_json::Value, serde_json::Value) {
    static DEFAULTS: std::sync::OnceLock<(serde_json::Value, serde_json::Value)> = std::sync::OnceLock::new();
    DEFAULTS.get_or_init(|| (quantize_and_inspect("vipe-fusion", "7"), quantize_and_inspect("vipe-pose", "8")))
}

fn blob_args() -> Vec<String> {
    defaults();
    let d = dir();
    [
        "--fusion-blob",
        d.join("vipe-fusion.blob").to_str().unwrap(),
        "--pose-blob",
        d.join("vipe-pose.blob").to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

#[test]
fn default_configuration_is_inside_the_budgets() {
    let (fusion, pose) = defaults();
    for (r, name) in [(fusion, "vipe-fusion"), (pose, "vipe-pose")] {
        assert_eq!(r["model"], name);
        for key in ["arch_hash", "macs", "arena_bytes", "weights_bytes", "layers"] {
            assert!(!r[key].is_null(), "{name}: no `{key}`");
        }
        println!(
            "{name}: {} MACs, arena {} B, weights {} B, blob {} B, {} layers",
            r["macs"],
            r["arena_bytes"],
            r["weights_bytes"],
            r["blob_bytes"],
            r["layers"].as_array().unwrap().len()
        );
    }
    let get = |r: &serde_json::Value, k: &str| r[k].as_u64().unwrap();
    // The two networks run one after the other in one arena.
    let arena = get(fusion, "arena_bytes").max(get(pose, "arena_bytes"));
    let weights = get(fusion, "weights_bytes") + get(pose, "weights_bytes");
    let macs = get(fusion, "macs") + get(pose, "macs");
    println!(
        "combined: arena {arena} B (budget 458752), weights {weights} B (budget 1048576), {macs} MACs (budget 100000000)"
    );
    assert!(arena <= 448 * 1024);
    assert!(weights <= 1 << 20);
    assert!(macs <= 100_000_000);
    let layer_macs: u64 = pose["layers"].as_array().unwrap().iter().map(|l| l["macs"].as_u64().unwrap()).sum();
    assert_eq!(layer_macs, get(pose, "macs"));
}

#[test]
fn inspect_refuses_corrupt_blobs_and_unknown_models() {
    let blob = dir().join("corrupt.blob");
    let (ok, _, _) =
        orbpose(&["quantize", "--model", "vipe-fusion", "--init-seed", "3", "--out", blob.to_str().unwrap()]);
    assert!(ok);
    let mut bytes = std::fs::read(&blob).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x10;
    std::fs::write(&blob, &bytes).unwrap();
    let (ok, _, err) = orbpose(&["inspect", blob.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("CRC"), "{err}");
    let (ok, _, err) = orbpose(&["quantize", "--model", "resnet", "--init-seed", "1", "--out", "/dev/null"]);
    assert!(!ok && err.contains("unknown model"), "{err}");
}

fn samples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/samples")
}

#[test]
fn run_and_eval_estimate_poses_and_report_metrics() {
    let s = samples();
    let (vis, ir) = (s.join("visible/000003.png"), s.join("infrared/000003.png"));
    let mut args = vec!["run".to_string(), "--visible".into(), vis.to_str().unwrap().into()];
    args.extend(["--infrared".to_string(), ir.to_str().unwrap().into(), "--json".into()]);
    args.extend(blob_args());
    let (ok, out, err) = orbpose(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{err}");
    let pose: serde_json::Value = serde_json::from_str(&out).expect("run --json prints JSON");
    for key in ["x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg", "confidence"] {
        assert!(pose[key].as_f64().is_some_and(f64::is_finite), "{key}: {pose}");
    }

    let mut args = vec!["eval".to_string(), "--data".into(), s.to_str().unwrap().into(), "--json".into()];
    args.extend(blob_args());
    let (ok, out, err) = orbpose(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{err}");
    let report: serde_json::Value = serde_json::from_str(&out).expect("eval --json prints JSON");
    for key in ["pairs", "e_pos_mm", "e_ori_deg", "esa_score", "per_axis", "precision", "input"] {
        assert!(!report[key].is_null(), "eval JSON lacks `{key}`");
    }
    assert_eq!(report["pairs"], 16);
    assert_eq!(report["precision"], "int8");

    // The demo on the same blobs over the built-in sample gives the same figures.
    let mut args = vec!["demo".to_string()];
    args.extend(blob_args());
    let (ok, out, err) = orbpose(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{err}");
    let last = out.lines().last().unwrap_or("");
    assert!(last.starts_with("16 pairs: E_pos"), "{last}");
    assert!(last.contains(&format!("E_pos {:.1} mm", report["e_pos_mm"].as_f64().unwrap())), "{last}");
}

#[test]
fn run_reports_bad_input_in_one_line() {
    let s = samples();
    let vis = s.join("visible/000000.png");
    let cases: [(Vec<String>, &str); 3] = [
        (
            vec!["--visible".into(), "/nonexistent.png".into(), "--infrared".into(), vis.to_str().unwrap().into()],
            "cannot read",
        ),
        // A colour image where the IR belongs.
        (
            vec!["--visible".into(), vis.to_str().unwrap().into(), "--infrared".into(), vis.to_str().unwrap().into()],
            "grey PNG",
        ),
        (
            vec![
                "--visible".into(),
                vis.to_str().unwrap().into(),
                "--infrared".into(),
                Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml").to_str().unwrap().into(),
            ],
            "",
        ),
    ];
    for (case, expect) in cases {
        let mut args = vec!["run".to_string()];
        args.extend(case);
        args.extend(blob_args());
        let (ok, _, err) = orbpose(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(!ok, "{args:?} was accepted");
        assert_eq!(err.lines().count(), 1, "not one line: {err}");
        assert!(err.starts_with("orbpose run: ") && err.contains(expect), "{err}");
    }
}

/// Width and height of a PNG file.
fn png_size(path: &Path) -> (u32, u32) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).expect("PNG written")));
    let reader = decoder.read_info().expect("a PNG");
    (reader.info().width, reader.info().height)
}

#[test]
fn eval_plots_and_run_overlay_write_pictures() {
    let s = samples();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("eval-plots");
    let _ = std::fs::remove_dir_all(&dir);
    let mut args = vec!["eval".to_string(), "--data".into(), s.to_str().unwrap().into()];
    args.extend(["--plots".to_string(), dir.to_str().unwrap().into()]);
    args.extend(blob_args());
    let (ok, _, err) = orbpose(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{err}");
    for name in ["errors.png", "polar.png", "fusion-grid.png", "overlay-00.png", "overlay-03.png"] {
        let (w, h) = png_size(&dir.join(name));
        assert!(w >= 160 && h >= 128, "{name}: {w}x{h}");
        assert!(err.contains(name), "eval does not say it wrote {name}: {err}");
    }

    // The overlay is drawn on the visible image at its own size, and differs
    // from it.
    let (vis, ir) = (s.join("visible/000005.png"), s.join("infrared/000005.png"));
    let out = dir.join("run-overlay.png");
    let mut args = vec!["run".to_string(), "--visible".into(), vis.to_str().unwrap().into()];
    args.extend(["--infrared".to_string(), ir.to_str().unwrap().into()]);
    args.extend(["--overlay".to_string(), out.to_str().unwrap().into()]);
    args.extend(blob_args());
    let (ok, _, err) = orbpose(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{err}");
    assert_eq!(png_size(&out), png_size(&vis));
    assert_ne!(std::fs::read(&out).unwrap(), std::fs::read(&vis).unwrap());
}

#[test]
fn pipeline_options_are_checked() {
    let s = samples();
    let data = ["--data".to_string(), s.to_str().unwrap().into()];
    // The float pipeline needs its checkpoints, and says which.
    let mut args = vec!["eval".to_string()];
    args.extend(data.clone());
    args.extend(["--precision".to_string(), "float".into()]);
    let (ok, _, err) = orbpose(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!ok && err.contains("--fusion-checkpoint"), "{err}");
    // An unknown input kind is refused by the parser.
    let mut args = vec!["eval".to_string()];
    args.extend(data.clone());
    args.extend(["--input".to_string(), "radar".into()]);
    let (ok, _, err) = orbpose(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!ok && err.contains("radar"), "{err}");
    // A single-sensor input runs the pose network alone and reports it (the
    // shipped pose blob was trained on fused images, so only the plumbing is
    // checked here, not the accuracy).
    let mut args = vec!["eval".to_string()];
    args.extend(data);
    args.extend(["--input".to_string(), "infrared".into(), "--json".into()]);
    args.extend(blob_args());
    let (ok, out, err) = orbpose(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{err}");
    let report: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    assert_eq!(report["input"], "infrared");
    assert!(report["fusion"].is_null(), "no fusion metrics without a fusion network: {report}");
}

/// `refit-heads` through the command line, on the images the shipped int8
/// fusion blob makes: the checkpoint it writes has its XY and Z heads
/// centred on the pairs it was given (re-centring that checkpoint again
/// finds no bias left), its sidecar keeps the training record and adds the
/// refit's, and a checkpoint that is not there is refused in one line
/// without writing anything.
#[test]
fn refit_heads_writes_a_checkpoint_centred_on_its_pairs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let shipped = root.join("weights/checkpoints/vipe-pose.safetensors");
    let fusion = root.join("weights/blobs/vipe-fusion.blob");
    let s = samples();
    let refit_with = |from: &Path, out: &Path, extra: &[&str]| -> Result<serde_json::Value, String> {
        let mut args = vec![
            "refit-heads",
            "--checkpoint",
            from.to_str().unwrap(),
            "--fusion-blob",
            fusion.to_str().unwrap(),
            "--data",
            s.to_str().unwrap(),
            "--pairs",
            "16",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        let (ok, _, err) = orbpose(&args);
        if !ok {
            return Err(err);
        }
        let text = std::fs::read_to_string(out.with_extension("json")).expect("refit sidecar");
        Ok(serde_json::from_str(&text).expect("sidecar JSON"))
    };
    let refit = |from: &Path, out: &Path| refit_with(from, out, &[]);
    let axes = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array().expect("three axes").iter().map(|a| a.as_f64().expect("metres")).collect()
    };

    let once = dir().join("refit-once.safetensors");
    let first = refit(&shipped, &once).expect("refit the shipped checkpoint");
    let r = &first["refit_heads"];
    assert_eq!(r["pairs"], 16);
    let (before, after) = (axes(&r["mean_error_m"]["before"]), axes(&r["mean_error_m"]["after"]));
    // The shipped heads were centred on 4,096 training pairs, not on these.
    assert!(before.iter().any(|m| m.abs() > 1e-3), "the samples' mean error is already under 1 mm: {before:?}");
    assert!(after.iter().all(|m| m.abs() < 1e-4), "not centred: {after:?}");
    for (b, a) in axes(&r["rms_m"]["before"]).iter().zip(axes(&r["rms_m"]["after"])) {
        assert!(a <= b + 1e-9, "re-centring raised an rms: {b} -> {a}");
    }
    let trained: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(shipped.with_extension("json")).expect("shipped sidecar"))
            .expect("JSON");
    assert_eq!(first["losses"], trained["losses"], "the training record was not carried over");

    // What it wrote is what it reported: the written heads find no bias.
    let second = refit(&once, &dir().join("refit-twice.safetensors")).expect("refit the refitted checkpoint");
    let left = axes(&second["refit_heads"]["mean_error_m"]["before"]);
    assert!(left.iter().all(|m| m.abs() < 1e-4), "the written checkpoint's heads are not centred: {left:?}");

    // With --precise-bn the batch norms are measured on the same pairs
    // first and the heads centred on the result: refitting that again
    // finds no bias, and the statistics are no longer the shipped ones.
    let bn = dir().join("refit-bn.safetensors");
    let measured = refit_with(&shipped, &bn, &["--precise-bn"]).expect("refit with precise BN");
    assert_eq!(measured["refit_heads"]["precise_bn_pairs"], 16);
    assert!(first["refit_heads"]["precise_bn_pairs"].is_null());
    let again = refit(&bn, &dir().join("refit-bn-twice.safetensors")).expect("refit the precise-BN checkpoint");
    let left = axes(&again["refit_heads"]["mean_error_m"]["before"]);
    assert!(left.iter().all(|m| m.abs() < 1e-4), "heads not centred after the batch norms changed: {left:?}");
    let stats = |p: &Path| {
        let t = candle_core::safetensors::load(p, &candle_core::Device::Cpu).expect("checkpoint");
        t["l0.bn.running_mean"].to_vec1::<f32>().expect("l0 statistics")
    };
    assert_ne!(stats(&bn), stats(&shipped));
    assert_eq!(stats(&once), stats(&shipped));

    let missing = dir().join("refit-missing.safetensors");
    let out = dir().join("refit-never.safetensors");
    let err = refit(&missing, &out).expect_err("a missing checkpoint is refused");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("refit-missing"), "{err}");
    assert!(!out.exists(), "a refused refit wrote {}", out.display());
}

#[test]
fn a_blob_manifest_and_a_training_record_never_overwrite_each_other() {
    let d = dir().join("collide");
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let p = |name: &str| d.join(name).to_str().unwrap().to_owned();
    // A checkpoint's training record where quantize would put its manifest.
    let record = r#"{"stage": "pose", "epochs": 1, "losses": [27.5]}"#;
    std::fs::write(d.join("pose.json"), record).unwrap();
    let _ = std::fs::remove_file(d.join("pose.blob"));
    let (ok, _, err) = orbpose(&["quantize", "--model", "test-net", "--init-seed", "7", "--out", &p("pose.blob")]);
    assert!(!ok && err.trim().lines().count() == 1 && err.contains("training record"), "{err}");
    assert_eq!(std::fs::read_to_string(d.join("pose.json")).unwrap(), record);
    assert!(!d.join("pose.blob").exists());
    // A blob's manifest where train, average or refit-heads would put a
    // checkpoint's record: refused before any training or loading.
    let (ok, _, err) = orbpose(&["quantize", "--model", "test-net", "--init-seed", "7", "--out", &p("net.blob")]);
    assert!(ok, "{err}");
    let manifest = std::fs::read_to_string(d.join("net.json")).unwrap();
    let samples = samples();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/checkpoints/vipe-pose.safetensors");
    let shipped = shipped.to_str().unwrap();
    let attempts: [Vec<String>; 3] = [
        [
            "train",
            "--stage",
            "fusion",
            "--data",
            samples.to_str().unwrap(),
            "--epochs",
            "1",
            "--out",
            &p("net.safetensors"),
        ]
        .map(String::from)
        .to_vec(),
        ["average", shipped, shipped, "--out", &p("net.safetensors")].map(String::from).to_vec(),
        ["refit-heads", "--data", samples.to_str().unwrap(), "--checkpoint", shipped, "--out", &p("net.safetensors")]
            .map(String::from)
            .to_vec(),
    ];
    for args in attempts {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, _, err) = orbpose(&args);
        assert!(!ok && err.trim().lines().count() == 1 && err.contains("blob's manifest"), "{args:?}: {err}");
        assert_eq!(std::fs::read_to_string(d.join("net.json")).unwrap(), manifest);
        assert!(!d.join("net.safetensors").exists(), "{args:?}");
    }
}
