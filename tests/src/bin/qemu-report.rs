//! `qemu-report`: builds a QEMU board's flight firmware with the camera
//! fixture, runs it, and reports what it computed and what it cost.
//!
//! ```text
//! cargo run -p orbpose-tests --release --bin qemu-report -- --target m7|rv32 [--json]
//! ```
//!
//! The JSON has `target`, `frames` (every scripted frame: its outcome, its
//! pose when it has one, and its instructions by stage), `pose` (the poses,
//! in frame order), `instructions_per_frame` (mean over the frames with a
//! pose, all stages), `text_bytes`, `rodata_bytes`, `data_bytes`,
//! `bss_bytes` (from the ELF's section headers), `stack_bytes_max` (the
//! stack's high-water mark, measured by painting) and `static_ram_bytes`
//! (`.data` + `.bss` + stack), and `implicit_pose`: the implicit-pose
//! network on the fixture's scene, its instructions by stage (detector,
//! crop, maps, DP-PnP head, decode, EPnP + RANSAC) and the totals of its two ways to a
//! pose, and its two networks layer by layer: `implicit_pose.layers` and
//! `implicit_pose.detector_layers` (each layer's operator, output shape,
//! MACs, instructions and instructions per MAC; the first crop's run of
//! the pose network) and `implicit_pose.by_op` and
//! `implicit_pose.detector_by_op` (the same summed per operator, most
//! instructions first); `vipe_layers` the same for the VIPE fusion and pose
//! networks (`fusion`, `fusion_by_op`, `pose`, `pose_by_op`: each run once
//! after validation). `--layers` prints those tables as text. Exits 1
//! with a one-line error when the build or the run fails.

use std::path::Path;
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use object::{Object, ObjectSection};
use orbpose_tests::fixture::camera_fixture;
use orbpose_tests::qemu::{self, Board, BoardRun};
use serde_json::{Value, json};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Target {
    /// QEMU mps2-an500 (Cortex-M7).
    M7,
    /// QEMU virt (RV32IMAC).
    Rv32,
}

/// Runs a QEMU board's flight firmware and reports its results and costs.
#[derive(Debug, Parser)]
#[command(name = "qemu-report")]
struct Args {
    /// The board.
    #[arg(long, value_enum)]
    target: Target,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Print the networks' costs layer by layer and per operator (text):
    /// VIPE's fusion and pose networks, the implicit pose network and
    /// detector.
    #[arg(long, conflicts_with = "json")]
    layers: bool,
}

/// The layers of `blob` (as `orbpose inspect` describes them) with the
/// instructions each took, and the same summed per operator: `(layers,
/// by_op)`; both empty without counts (a network that did not run).
fn layer_profile(blob: &[u8], counts: &[u64]) -> Result<(Value, Value), String> {
    if counts.is_empty() {
        return Ok((json!([]), json!([])));
    }
    let described = orbpose_host::inspect::inspect(blob)?;
    let layers = described["layers"].as_array().ok_or("inspect gave no layers")?;
    if layers.len() != counts.len() {
        return Err(format!("{} layers counted, the blob has {}", counts.len(), layers.len()));
    }
    let per_mac = |instructions: u64, macs: u64| (macs > 0).then(|| instructions as f64 / macs as f64);
    let mut by_op: Vec<(String, u64, u64, u64)> = Vec::new();
    let mut rows = Vec::new();
    for (layer, &instructions) in layers.iter().zip(counts) {
        let op = layer["op"].as_str().unwrap_or("?").to_owned();
        let macs = layer["macs"].as_u64().unwrap_or(0);
        rows.push(json!({
            "index": layer["index"], "op": op, "shape": layer["shape"], "macs": macs,
            "instructions": instructions, "instructions_per_mac": per_mac(instructions, macs),
        }));
        match by_op.iter_mut().find(|(name, ..)| *name == op) {
            Some((_, n, m, i)) => (*n, *m, *i) = (*n + 1, *m + macs, *i + instructions),
            None => by_op.push((op, 1, macs, instructions)),
        }
    }
    by_op.sort_by_key(|&(_, _, _, instructions)| std::cmp::Reverse(instructions));
    let total: u64 = counts.iter().sum();
    let by_op = by_op
        .into_iter()
        .map(|(op, layers, macs, instructions)| {
            json!({
                "op": op, "layers": layers, "macs": macs, "instructions": instructions,
                "instructions_per_mac": per_mac(instructions, macs),
                "share": instructions as f64 / total.max(1) as f64,
            })
        })
        .collect();
    Ok((Value::Array(rows), Value::Array(by_op)))
}

/// The bytes of the shipped blob called `name`.
fn shipped_blob(name: &str) -> Result<Vec<u8>, String> {
    orbpose_weights::find(name).map(|e| e.bytes.to_vec()).ok_or_else(|| format!("no shipped {name}"))
}

/// `--layers`' text: one line per layer, then one per operator.
fn print_layers(title: &str, layers: &Value, by_op: &Value) {
    let ratio = |v: &Value| v.as_f64().map_or_else(|| "-".to_owned(), |r| format!("{r:.2}"));
    println!("{title}: layer, operator, output shape, MACs, instructions, instructions per MAC");
    for l in layers.as_array().into_iter().flatten() {
        println!(
            "  {:>3} {:<28} {:<18} {:>11} {:>12} {:>6}",
            l["index"],
            l["op"].as_str().unwrap_or("?"),
            l["shape"].to_string(),
            l["macs"],
            l["instructions"],
            ratio(&l["instructions_per_mac"])
        );
    }
    println!("{title} per operator: layers, MACs, instructions, share, instructions per MAC");
    for o in by_op.as_array().into_iter().flatten() {
        println!(
            "  {:<28} {:>3} {:>11} {:>12} {:>5.1} % {:>6}",
            o["op"].as_str().unwrap_or("?"),
            o["layers"],
            o["macs"],
            o["instructions"],
            o["share"].as_f64().unwrap_or(0.0) * 100.0,
            ratio(&o["instructions_per_mac"])
        );
    }
}

/// Bytes of the ELF sections whose names start with each prefix.
fn section_sizes(elf: &Path) -> Result<[u64; 4], String> {
    let bytes = std::fs::read(elf).map_err(|e| format!("cannot read {}: {e}", elf.display()))?;
    let file = object::File::parse(&*bytes).map_err(|e| format!("{}: {e}", elf.display()))?;
    let mut sizes = [0u64; 4];
    for section in file.sections() {
        let name = section.name().unwrap_or("");
        let slot = match name {
            n if n.starts_with(".text") || n == ".vector_table" || n == ".init" || n == ".trap" => 0,
            n if n.starts_with(".rodata") || n.starts_with(".srodata") => 1,
            n if n.starts_with(".data") || n.starts_with(".sdata") => 2,
            n if n.starts_with(".bss") || n.starts_with(".sbss") || n == ".uninit" => 3,
            _ => continue,
        };
        sizes[slot] += section.size();
    }
    Ok(sizes)
}

/// `x,y,z,rx,ry,rz` of a `frame.N=pose ... pose=...` line.
fn pose_of(line: &str) -> Option<Vec<f64>> {
    let values = line.split_whitespace().find_map(|field| field.strip_prefix("pose="))?;
    values.split(',').map(|v| v.parse().ok()).collect()
}

fn report(board: &Board, run: &BoardRun) -> Result<Value, String> {
    let flight = run.report.flight.as_ref().ok_or("the firmware ran without the camera fixture")?;
    let [text, rodata, data, bss] = section_sizes(&run.elf)?;
    let stack = run.report.stack_bytes_max.ok_or("no stack_bytes_max= line")?;
    let mut frames = Vec::new();
    let mut poses = Vec::new();
    let mut totals = Vec::new();
    for (line, cost) in flight.frames.iter().zip(&flight.instructions) {
        let (key, outcome) = line.split_once('=').unwrap_or((line, ""));
        let pose = pose_of(line);
        if let Some(p) = &pose {
            poses.push(json!({
                "x_m": p[0], "y_m": p[1], "z_m": p[2], "rx_rad": p[3], "ry_rad": p[4], "rz_rad": p[5]
            }));
            totals.push(cost.iter().sum::<u64>());
        }
        let [weights_check, capture, decode, fusion, pose_stage] = *cost;
        frames.push(json!({
            "frame": key.trim_start_matches("frame."),
            "outcome": if pose.is_some() { "pose".to_owned() } else { outcome.trim_start_matches("error ").to_owned() },
            "instructions": {
                "weights_check": weights_check, "capture": capture, "decode": decode,
                "fusion": fusion, "pose": pose_stage,
            },
        }));
    }
    let per_frame = if totals.is_empty() { 0 } else { totals.iter().sum::<u64>() / totals.len() as u64 };
    let implicit = run.report.implicit.as_ref().map(|i| -> Result<Value, String> {
        let [detect, crop, maps, dp_pnp, decode, epnp, averaging] = i.instructions;
        let (layers, by_op) = layer_profile(&shipped_blob(orbpose_firmware::implicit::BLOB)?, &i.layers)?;
        let detector = match orbpose_weights::find(orbpose_firmware::implicit::DETECTOR_BLOB) {
            Some(_) => layer_profile(&shipped_blob(orbpose_firmware::implicit::DETECTOR_BLOB)?, &i.detector_layers)?,
            None => (json!([]), json!([])),
        };
        Ok(json!({
            "validate_instructions": i.validate_instructions,
            "crops": orbpose_core::model::implicit::CROPS,
            "instructions": {
                "detector": detect, "crop": crop, "maps": maps, "dp_pnp_head": dp_pnp, "decode": decode,
                "epnp_ransac": epnp, "averaging_crops": averaging,
            },
            "network_pose_instructions": crop + maps + dp_pnp + decode,
            "epnp_pose_instructions": crop + maps + epnp,
            "fused_pose_instructions": crop + maps + dp_pnp + decode + epnp,
            "averaged_fused_pose_instructions": crop + maps + dp_pnp + decode + epnp + averaging,
            "layers": layers,
            "by_op": by_op,
            "detector_layers": detector.0,
            "detector_by_op": detector.1,
            "result": i.result,
        }))
    });
    let implicit = implicit.transpose()?;
    let (fusion_layers, fusion_by_op) = layer_profile(&shipped_blob("vipe-fusion.blob")?, &flight.fusion_layers)?;
    let (pose_layers, pose_by_op) = layer_profile(&shipped_blob("vipe-pose.blob")?, &flight.pose_layers)?;
    Ok(json!({
        "target": board.target,
        "board": board.name,
        "frames": frames,
        "pose": poses,
        "instructions_per_frame": per_frame,
        "validate_instructions": flight.validate_instructions,
        "text_bytes": text,
        "rodata_bytes": rodata,
        "data_bytes": data,
        "bss_bytes": bss,
        "stack_bytes_max": stack,
        "static_ram_bytes": data + bss + stack,
        "flash_bytes": text + rodata + data,
        "summary": flight.summary,
        "vipe_layers": {
            "fusion": fusion_layers, "fusion_by_op": fusion_by_op, "pose": pose_layers, "pose_by_op": pose_by_op,
        },
        "implicit_pose": implicit,
    }))
}

fn main() -> ExitCode {
    let args = Args::parse();
    let board = match args.target {
        Target::M7 => qemu::MPS2_AN500,
        Target::Rv32 => qemu::VIRT_RV32,
    };
    let result = camera_fixture()
        .and_then(|fixture| qemu::run_board(&board, &fixture.env()))
        .and_then(|run| report(&board, &run));
    match result {
        Ok(value) if args.json => {
            println!("{value}");
            ExitCode::SUCCESS
        }
        Ok(value) if args.layers => {
            let v = &value["vipe_layers"];
            print_layers(&format!("{} VIPE fusion network", board.name), &v["fusion"], &v["fusion_by_op"]);
            print_layers(&format!("{} VIPE pose network", board.name), &v["pose"], &v["pose_by_op"]);
            let i = &value["implicit_pose"];
            print_layers(&format!("{} pose network", board.name), &i["layers"], &i["by_op"]);
            print_layers(&format!("{} detector", board.name), &i["detector_layers"], &i["detector_by_op"]);
            ExitCode::SUCCESS
        }
        Ok(value) => {
            println!(
                "{} ({}): {} poses, {} instructions a frame; text {} B, rodata {} B, data {} B, bss {} B, stack {} B \
                 (static RAM {} B); implicit-pose {}",
                board.name,
                board.target,
                value["pose"].as_array().map_or(0, Vec::len),
                value["instructions_per_frame"],
                value["text_bytes"],
                value["rodata_bytes"],
                value["data_bytes"],
                value["bss_bytes"],
                value["stack_bytes_max"],
                value["static_ram_bytes"],
                value["implicit_pose"]["instructions"]
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("qemu-report: {}", e.lines().next().unwrap_or(""));
            ExitCode::FAILURE
        }
    }
}
