//! Ground truth for the implicit-pose family: the object models, the
//! per-pixel maps (mask, model coordinates, surface regions), boxes and
//! visibility, multi-object scenes, and that none of it changes the
//! single-object images.
//!
//! The maps are checked through the files `write_dataset` writes and the
//! camera and encodings the manifest states, as a user would read them.

use std::collections::BTreeMap;
use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::Command;

use orbpose_core::pose::{Euler, Pose};
use orbpose_host::render::dataset::scene_poses;
use orbpose_host::render::objects::{ROCKET_BODY_ID, SPACECRAFT_ID};
use orbpose_host::render::{
    Condition, DatasetSpec, Grey16Image, ObjectModel, OutputOptions, PairKey, RenderSettings, Renderer, Rgb16Image,
    Split, Symmetry, catalogue, default_spacecraft, sample_scene, write_dataset,
};
use sha2::{Digest, Sha256};

type TestResult = Result<(), Box<dyn Error>>;

fn scratch_dir(name: &str) -> Result<PathBuf, Box<dyn Error>> {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

fn small(width: u32, height: u32) -> RenderSettings {
    RenderSettings { width, height, ..RenderSettings::default() }
}

fn sha256_hex(dir: &Path, names: &[&str]) -> Result<String, Box<dyn Error>> {
    let mut h = Sha256::new();
    for name in names {
        h.update(std::fs::read(dir.join(name))?);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

const IMAGES: [&str; 6] = [
    "visible/000000.png",
    "visible/000001.png",
    "visible/000002.png",
    "infrared/000000.png",
    "infrared/000001.png",
    "infrared/000002.png",
];

/// Every file of a folder tree, by relative path.
fn read_tree(dir: &Path) -> Result<BTreeMap<String, Vec<u8>>, Box<dyn Error>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d)? {
            let path = entry?.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let name = path.strip_prefix(dir)?.to_string_lossy().into_owned();
                files.insert(name, std::fs::read(&path)?);
            }
        }
    }
    Ok(files)
}

#[test]
fn single_object_output_is_byte_identical_to_the_renderer_before_ground_truth() -> TestResult {
    // The digests were computed BEFORE any ground-truth or multi-object
    // code existed: this same render (160×128, seed 11, test split, normal,
    // 3 pairs, one thread, downscale 1 and 2) was run on the unmodified
    // renderer and the SHA-256 of the concatenated files printed. A change
    // here means existing data sets (and the accuracy regression's figures)
    // no longer reproduce.
    let expected = [
        (
            1,
            "1611f886ab65cb554ad2101394ec8d73150b522d9a3f1bc56833b2fbac46a54a",
            "2fbefb2eb0bd6938efc62d813ad50353b2c9b508d057493fc4472415a167352e",
            "116373039b2abf9bcb32f8beb5213b76cc8abe639a0278360740370fd009ad21",
        ),
        (
            2,
            "4f449557b116234a6725fa904fb1b7cf72d4798b419e18202ce6e656c1d23280",
            "2fbefb2eb0bd6938efc62d813ad50353b2c9b508d057493fc4472415a167352e",
            "eccafa8a7b4d3b683a2fe82ea7a6dd53428d8b1a78e8b6a1d4daa7f4cef74fc8",
        ),
    ];
    let dir = scratch_dir("gt-byte-identical")?;
    let renderer = Renderer::new(default_spacecraft(), small(160, 128))?;
    let spec = DatasetSpec { seed: 11, split: Split::Test, condition: Condition::Normal, count: 3 };
    for (factor, images, labels, manifest) in expected {
        let out = dir.join(format!("x{factor}"));
        let output = OutputOptions { downscale: factor, threads: Some(1), ..OutputOptions::default() };
        write_dataset(&renderer, &spec, &out, &output)?;
        assert_eq!(sha256_hex(&out, &IMAGES)?, images, "images at downscale {factor}");
        assert_eq!(sha256_hex(&out, &["labels.csv"])?, labels, "labels at downscale {factor}");
        assert_eq!(sha256_hex(&out, &["manifest.json"])?, manifest, "manifest at downscale {factor}");
        assert!(!out.join("mask").exists() && !out.join("objects.csv").exists());

        // With ground truth (through the multi-object constructor, one
        // object) the images and labels are still the same bytes.
        let object = ObjectModel::new(SPACECRAFT_ID, "spacecraft", default_spacecraft(), Symmetry::None, 64)?;
        let with_truth = Renderer::with_objects(vec![object], small(160, 128))?;
        let out_gt = dir.join(format!("gt{factor}"));
        write_dataset(&with_truth, &spec, &out_gt, &OutputOptions { ground_truth: true, ..output })?;
        assert_eq!(sha256_hex(&out_gt, &IMAGES)?, images, "images with ground truth at downscale {factor}");
        assert_eq!(sha256_hex(&out_gt, &["labels.csv"])?, labels);
        let mask = Grey16Image::from_png(&std::fs::read(out_gt.join("mask/000000.png"))?)?;
        assert_eq!((mask.width, mask.height), (160 / factor, 128 / factor));
    }
    Ok(())
}

/// One data set as a user reads it: manifest, objects.csv rows, maps.
struct ReadBack {
    camera: [f64; 4],
    scale_m: f64,
    keypoints: BTreeMap<u16, Vec<[f64; 3]>>,
    rows: Vec<BTreeMap<String, String>>,
    dir: PathBuf,
}

fn read_back(dir: &Path) -> Result<ReadBack, Box<dyn Error>> {
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("manifest.json"))?)?;
    let c = &manifest["camera"];
    let num = |v: &serde_json::Value| v.as_f64().ok_or("not a number");
    let camera = [num(&c["fx"])?, num(&c["fy"])?, num(&c["cx"])?, num(&c["cy"])?];
    let xyz = &manifest["ground_truth"]["xyz"];
    assert_eq!(xyz["offset_code"], 32768);
    let scale_m = num(&xyz["scale_m"])?;
    let mut keypoints = BTreeMap::new();
    for o in manifest["objects"].as_array().ok_or("no objects")? {
        let id = o["id"].as_u64().ok_or("no id")? as u16;
        let points: Vec<[f64; 3]> = serde_json::from_value(o["srm_keypoints_m"].clone())?;
        keypoints.insert(id, points);
    }
    let text = std::fs::read_to_string(dir.join("objects.csv"))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or("empty objects.csv")?.split(',').collect();
    let rows = lines
        .map(|l| header.iter().zip(l.split(',')).map(|(h, v)| ((*h).to_owned(), v.to_owned())).collect())
        .collect();
    Ok(ReadBack { camera, scale_m, keypoints, rows, dir: dir.to_owned() })
}

fn field(row: &BTreeMap<String, String>, name: &str) -> Result<f64, Box<dyn Error>> {
    Ok(row.get(name).ok_or(format!("no column {name}"))?.parse()?)
}

fn maps(data: &ReadBack, index: u64) -> Result<(Grey16Image, Rgb16Image, Grey16Image), Box<dyn Error>> {
    let name = format!("{index:06}.png");
    let read = |sub: &str| std::fs::read(data.dir.join(sub).join(&name));
    Ok((
        Grey16Image::from_png(&read("mask")?)?,
        Rgb16Image::from_png(&read("xyz")?)?,
        Grey16Image::from_png(&read("srm")?)?,
    ))
}

fn multi_renderer(width: u32, height: u32) -> Result<Renderer, Box<dyn Error>> {
    Ok(Renderer::with_objects(catalogue(64)?, small(width, height))?)
}

#[test]
fn the_maps_reproject_boxes_hold_the_mask_and_regions_are_compact() -> TestResult {
    // 320×256 renders stored at 160×128: the maps are on the stored grid.
    let dir = scratch_dir("gt-multi-maps")?;
    let renderer = multi_renderer(320, 256)?;
    let spec = DatasetSpec { seed: 4, split: Split::Train, condition: Condition::Normal, count: 4 };
    write_dataset(&renderer, &spec, &dir, &OutputOptions { downscale: 2, ..OutputOptions::default() })?;
    let data = read_back(&dir)?;
    let [fx, fy, cx, cy] = data.camera;
    let radius: BTreeMap<u16, f64> =
        renderer.objects().iter().map(|o| (o.id(), o.region_radius() + o.mesh().bounding_radius() / 40.0)).collect();
    let mut checked = 0;
    for index in 0..spec.count {
        let (mask, xyz, srm) = maps(&data, index)?;
        assert_eq!((mask.width, mask.height, xyz.width, srm.height), (160, 128, 160, 128));
        let rows: Vec<_> = data.rows.iter().filter(|r| r["index"] == index.to_string()).collect();
        assert_eq!(rows.len(), 3, "pair {index}: every object placed");
        for row in rows {
            let id = field(row, "object_id")? as u16;
            let r: Vec<f64> = ["r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33"]
                .iter()
                .map(|k| field(row, k))
                .collect::<Result<_, _>>()?;
            let t = [field(row, "x_mm")? / 1000.0, field(row, "y_mm")? / 1000.0, field(row, "z_mm")? / 1000.0];
            let keypoints = &data.keypoints[&id];
            let (mut count, mut lo, mut hi) = (0u64, [u32::MAX; 2], [0u32; 2]);
            for (i, &m) in mask.data.iter().enumerate() {
                if m != id {
                    continue;
                }
                let (x, y) = ((i % 160) as u32, (i / 160) as u32);
                count += 1;
                lo = [lo[0].min(x), lo[1].min(y)];
                hi = [hi[0].max(x + 1), hi[1].max(y + 1)];
                let p: Vec<f64> = (0..3).map(|c| (f64::from(xyz.data[3 * i + c]) - 32768.0) * data.scale_m).collect();
                // Reprojection: R·xyz + t lands on the pixel centre.
                let q: Vec<f64> =
                    (0..3).map(|k| r[3 * k] * p[0] + r[3 * k + 1] * p[1] + r[3 * k + 2] * p[2] + t[k]).collect();
                let (u, v) = (fx * q[0] / q[2] + cx, fy * q[1] / q[2] + cy);
                let err = ((u - f64::from(x) - 0.5).powi(2) + (v - f64::from(y) - 0.5).powi(2)).sqrt();
                assert!(err < 1.0, "pair {index} object {id} pixel ({x}, {y}): reprojects {err} px away");
                // The pixel centre is inside the amodal box.
                let amodal =
                    ["amodal_x0", "amodal_y0", "amodal_x1", "amodal_y1"].map(|k| field(row, k).unwrap_or(f64::NAN));
                let (pu, pv) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
                assert!(
                    pu >= amodal[0] - 0.01
                        && pu <= amodal[2] + 0.01
                        && pv >= amodal[1] - 0.01
                        && pv <= amodal[3] + 0.01
                );
                // The region is the nearest keypoint's and lies near it.
                let k = usize::from(srm.data[i]);
                assert!((1..=keypoints.len()).contains(&k), "region {k}");
                let dist =
                    |kp: &[f64; 3]| ((kp[0] - p[0]).powi(2) + (kp[1] - p[1]).powi(2) + (kp[2] - p[2]).powi(2)).sqrt();
                let own = dist(&keypoints[k - 1]);
                let best = keypoints.iter().map(dist).fold(f64::INFINITY, f64::min);
                assert!(own <= best + 2.0 * data.scale_m + 2e-6, "region {k} is not the nearest ({own} vs {best})");
                assert!(own <= radius[&id] + 1e-3, "object {id} region {k}: a point {own} m from its keypoint");
                checked += 1;
            }
            assert_eq!(count, field(row, "visible_px")? as u64);
            if count > 0 {
                // The visible box is the mask's, tight.
                let b = ["vis_x0", "vis_y0", "vis_x1", "vis_y1"].map(|k| field(row, k).unwrap_or(f64::NAN) as u32);
                assert_eq!(b, [lo[0], lo[1], hi[0], hi[1]], "pair {index} object {id}");
            }
            let fraction = field(row, "visible_fraction")?;
            assert!((0.0..=1.0).contains(&fraction));
        }
        // Background: no region, no coordinates.
        for (i, &m) in mask.data.iter().enumerate() {
            if m == 0 {
                assert_eq!((srm.data[i], &xyz.data[3 * i..3 * i + 3]), (0, &[0u16, 0, 0][..]));
            }
        }
    }
    assert!(checked > 1000, "only {checked} pixels checked");
    Ok(())
}

#[test]
fn an_occluded_object_shows_fewer_pixels_than_alone() -> TestResult {
    let renderer = multi_renderer(160, 128)?;
    let spacecraft = Pose { translation: [0.0, 0.0, 3.7], euler: Euler { rx: 0.2, ry: -0.3, rz: 0.1 } };
    // The rocket body 1.7 m in front, lying across the line of sight.
    let rocket = Pose { translation: [0.05, 0.0, 2.0], euler: Euler { rx: 0.0, ry: 1.4, rz: 0.3 } };
    let together = renderer.ground_truth(&[Some(spacecraft), Some(rocket), None], 1);
    let alone = renderer.ground_truth(&[Some(spacecraft)], 1);
    let (sc, rb) = (&together.objects[0], &together.objects[1]);
    assert_eq!((sc.id, rb.id, together.objects.len()), (SPACECRAFT_ID, ROCKET_BODY_ID, 2));
    let sc_alone = &alone.objects[0];
    assert_eq!(sc_alone.visible_pixels, sc_alone.amodal_pixels, "nothing hides a lone object");
    assert_eq!(sc.amodal_pixels, sc_alone.visible_pixels, "amodal is the object drawn alone");
    assert!(sc.visible_pixels < sc_alone.visible_pixels, "{} vs {}", sc.visible_pixels, sc_alone.visible_pixels);
    assert!(sc.visible_fraction() < 0.9, "{}", sc.visible_fraction());
    assert_eq!(rb.visible_fraction(), 1.0, "the nearer object is not hidden");
    // The hidden pixels are exactly those the rocket body took over.
    let taken =
        alone.mask.iter().zip(&together.mask).filter(|&(&a, &b)| a == SPACECRAFT_ID && b == ROCKET_BODY_ID).count();
    assert_eq!(taken as u64, sc_alone.visible_pixels - sc.visible_pixels);
    // The amodal box does not shrink with occlusion; the visible one may.
    assert_eq!(sc.amodal_box, sc_alone.amodal_box);
    Ok(())
}

#[test]
fn multi_object_data_sets_repeat_by_seed_on_any_thread_count() -> TestResult {
    let dir = scratch_dir("gt-multi-seed")?;
    let renderer = multi_renderer(160, 128)?;
    let spec = DatasetSpec { seed: 21, split: Split::Test, condition: Condition::Normal, count: 3 };
    let mut trees = Vec::new();
    for (name, seed, threads) in [("a", 21, 1), ("b", 21, 2), ("c", 22, 2)] {
        let out = dir.join(name);
        let output = OutputOptions { threads: Some(threads), ..OutputOptions::default() };
        write_dataset(&renderer, &DatasetSpec { seed, ..spec }, &out, &output)?;
        trees.push(read_tree(&out)?);
    }
    assert!(trees[0].contains_key("models/obj_000002.ply") && trees[0].contains_key("xyz/000002.png"));
    assert_eq!(trees[0], trees[1], "same seed, other thread count");
    for name in ["objects.csv", "mask/000000.png", "visible/000000.png"] {
        assert_ne!(trees[0].get(name), trees[2].get(name), "{name} did not change with the seed");
    }
    // The target's pose (labels.csv) is the single-object data set's.
    let single = dir.join("single");
    write_dataset(&Renderer::new(default_spacecraft(), small(160, 128))?, &spec, &single, &OutputOptions::default())?;
    assert_eq!(trees[0].get("labels.csv"), read_tree(&single)?.get("labels.csv"));
    Ok(())
}

#[test]
fn multi_object_scenes_are_often_occluded() -> TestResult {
    // Ground truth only (no shading), at the 160×128 network grid.
    let renderer = multi_renderer(160, 128)?;
    let camera = renderer.settings().camera();
    let (n, mut placed, mut occluded20, mut any) = (200u64, 0, 0, 0);
    let mut worst = Vec::new();
    for index in 0..n {
        let key = PairKey { seed: 0, split: Split::Train, index };
        let scene = sample_scene(key, &camera, renderer.radius(), true);
        let poses = scene_poses(&renderer, &scene);
        let truth = renderer.ground_truth(&poses, 1);
        placed += truth.objects.len();
        let hidden = truth.objects.iter().map(|o| 1.0 - o.visible_fraction()).fold(0.0, f64::max);
        occluded20 += u32::from(hidden >= 0.2);
        any += u32::from(hidden > 0.0);
        worst.push(hidden);
    }
    worst.sort_by(f64::total_cmp);
    let q = |p: f64| worst[((worst.len() - 1) as f64 * p) as usize];
    println!(
        "{n} multi scenes: {placed} objects placed; some object hidden in {any}, >= 20 % hidden in {occluded20}; \
         worst-hidden share quartiles {:.2} {:.2} {:.2}, max {:.2}",
        q(0.25),
        q(0.5),
        q(0.75),
        q(1.0)
    );
    assert!(placed as u64 >= 3 * n - 3, "{placed} objects placed in {n} scenes");
    assert!(occluded20 as f64 >= 0.3 * n as f64, "only {occluded20} of {n} scenes have an object 20 % hidden");
    assert!((any as f64) < n as f64, "every scene occluded: placement is not varied");
    Ok(())
}

fn orbpose_render(args: &[&str]) -> Result<(bool, String, String), Box<dyn Error>> {
    let out = Command::new(env!("CARGO_BIN_EXE_orbpose")).arg("render").args(args).output()?;
    Ok((out.status.success(), String::from_utf8(out.stdout)?, String::from_utf8(out.stderr)?))
}

#[test]
fn the_cli_writes_multi_object_ground_truth_and_rejects_bad_options_in_one_line() -> TestResult {
    let dir = scratch_dir("gt-cli")?;
    let out = dir.join("multi");
    let out_s = out.to_string_lossy().into_owned();
    let (ok, stdout, stderr) = orbpose_render(&[
        "--out",
        &out_s,
        "--objects",
        "multi",
        "--count",
        "2",
        "--size",
        "160x128",
        "--regions",
        "16",
        "--quiet",
    ])?;
    assert!(ok, "{stderr}");
    assert!(stdout.contains("rendered 2"), "{stdout}");
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("manifest.json"))?)?;
    assert_eq!(manifest["objects_mode"], "multi");
    assert_eq!(manifest["ground_truth"]["srm"]["regions"], 16);
    assert_eq!(manifest["objects"][1]["symmetry"]["kind"], "revolution");
    assert_eq!(manifest["objects"][1]["symmetry"]["axis"], serde_json::json!([0.0, 0.0, 1.0]));
    for f in ["mask/000001.png", "srm/000001.png", "xyz/000001.png", "objects.csv", "models/obj_000003.ply"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    for (args, needle) in [
        (vec!["--objects", "several"], "--objects"),
        (vec!["--regions", "8"], "--regions"),
        (vec!["--ground-truth", "--regions", "0"], "--regions"),
        (vec!["--objects", "multi", "--regions", "100000"], "--regions"),
    ] {
        let mut all = vec!["--out", &out_s, "--count", "1", "--size", "160x128", "--quiet"];
        all.extend(args.iter().copied());
        let (ok, _, stderr) = orbpose_render(&all)?;
        assert!(!ok, "{args:?} accepted");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(needle) && !stderr.contains("panicked"), "{stderr}");
    }
    Ok(())
}
