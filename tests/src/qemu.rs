//! Build a firmware bin for a QEMU board, run it, and read its report.
//!
//! The firmware prints the lines of `orbpose_firmware::report`
//! (`checksum=0x...`, `instructions=N`, `vipe.*=...`, ...) and exits with
//! status 0 only on success. QEMU runs with `-icount shift=0`, which makes instruction counts
//! exact, and always under `timeout` (a semihosting call with semihosting off,
//! or a firmware hang, would otherwise block forever).
//!
//! The nested `cargo build` uses its own target directory,
//! `<workspace>/target/qemu`, so it never waits on the build lock that the
//! outer `cargo test` holds.

use std::ffi::OsStr;
use std::io::ErrorKind;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Seconds a QEMU run may take before it is killed. A run with the VIPE
/// fixture executes about 2.1 G instructions on either board (validation and
/// one estimate), about 2 s of QEMU time on an idle x86-64 core and several
/// times that on a loaded one: the limit leaves a wide margin.
pub const RUN_TIMEOUT_S: u32 = 120;

/// The environment variable that makes a firmware build embed a VIPE fixture
/// (see `firmware/build.rs` and [`crate::fixture`]).
pub const FIXTURE_ENV: &str = "ORBPOSE_VIPE_FIXTURE";

/// One QEMU board and how to build and run its firmware.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Board {
    /// Name the firmware prints on its `board=` line.
    pub name: &'static str,
    /// The firmware bin, which is also the cargo feature that enables it.
    pub bin: &'static str,
    /// Rust target triple.
    pub target: &'static str,
    /// QEMU system emulator.
    pub qemu: &'static str,
    /// QEMU arguments before `-kernel <elf>`.
    pub qemu_args: &'static [&'static str],
}

/// QEMU `mps2-an500`: Cortex-M7, semihosting output and exit, SysTick count.
pub const MPS2_AN500: Board = Board {
    name: "mps2-an500",
    bin: "qemu-m7",
    target: "thumbv7em-none-eabihf",
    qemu: "qemu-system-arm",
    qemu_args: &[
        "-machine",
        "mps2-an500",
        "-cpu",
        "cortex-m7",
        "-nographic",
        "-monitor",
        "none",
        "-serial",
        "none",
        "-semihosting-config",
        "enable=on,target=native",
        "-icount",
        "shift=0",
    ],
};

/// QEMU `virt` (RV32): UART output, SiFive test device exit, `minstret` count.
pub const VIRT_RV32: Board = Board {
    name: "virt-rv32",
    bin: "qemu-rv32",
    target: "riscv32imac-unknown-none-elf",
    qemu: "qemu-system-riscv32",
    qemu_args: &["-machine", "virt", "-bios", "none", "-nographic", "-monitor", "none", "-icount", "shift=0"],
};

/// Every QEMU board.
pub const BOARDS: [Board; 2] = [MPS2_AN500, VIRT_RV32];

/// What a firmware's report said.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Report {
    /// The `board=` line.
    pub board: String,
    /// The `output=` line: the smoke network's int8 outputs.
    pub output: Vec<i8>,
    /// The `checksum=0x...` line.
    pub checksum: u32,
    /// The `instructions=` line: instructions of the `smoke::run` call.
    pub instructions: u64,
    /// The flight program's lines; `None` after `vipe=absent` (a build
    /// without a camera fixture).
    pub flight: Option<FlightLines>,
    /// The implicit-pose network's lines; `None` after `implicit=absent`.
    pub implicit: Option<ImplicitLines>,
    /// The `stack_bytes_max=` line: the stack's high-water mark, measured
    /// by painting (`orbpose_firmware::stack`).
    pub stack_bytes_max: Option<u64>,
}

/// The implicit-pose network's lines of a report
/// (`orbpose_firmware::report::write_implicit`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ImplicitLines {
    /// The `implicit=` result line, trimmed: the raw outputs and both
    /// poses, nothing that depends on timing.
    pub result: String,
    /// `implicit.instructions=`: detector, crop, maps, DP-PnP head,
    /// decode, EPnP, the other averaging crops.
    pub instructions: [u64; 7],
    /// `implicit.validate_instructions=`, when the report has it (the
    /// host's run has not).
    pub validate_instructions: Option<u64>,
    /// `implicit.layers=`: the first crop's network, one count per layer.
    pub layers: Vec<u64>,
    /// `implicit.detector_layers=`: the detector's, one count per layer
    /// (empty without a detector).
    pub detector_layers: Vec<u64>,
}

/// Parses the implicit-pose lines of a report (or of the host's run);
/// other lines are ignored. `Ok(None)` after `implicit=absent`; fails on
/// an `error=` line or a missing line.
pub fn parse_implicit_lines(text: &str) -> Result<Option<ImplicitLines>, String> {
    let mut lines = ImplicitLines::default();
    let (mut counts, mut layers, mut detector_layers) = (None, None, None);
    let list = count_list;
    for line in text.lines().map(str::trim) {
        let Some((key, value)) = line.split_once('=') else { continue };
        match key {
            "implicit" if value == "absent" => return Ok(None),
            "implicit" => lines.result = line.to_owned(),
            "implicit.validate_instructions" => lines.validate_instructions = Some(parse_count(line, value)?),
            "implicit.instructions" => {
                counts = match list(line, value)?[..] {
                    [a, b, c, d, e, f, g] => Some([a, b, c, d, e, f, g]),
                    _ => return Err(format!("bad line {line:?}")),
                };
            }
            "implicit.layers" => layers = Some(list(line, value)?),
            "implicit.detector_layers" => detector_layers = Some(list(line, value)?),
            "error" => return Err(format!("firmware reported an error: {value}")),
            _ => {}
        }
    }
    if lines.result.is_empty() {
        return Err("no implicit= line".to_owned());
    }
    lines.instructions = counts.ok_or("no implicit.instructions= line")?;
    lines.layers = layers.ok_or("no implicit.layers= line")?;
    lines.detector_layers = detector_layers.ok_or("no implicit.detector_layers= line")?;
    Ok(Some(lines))
}

/// The comma-separated counts of `line`'s `value` (none when it is empty).
fn count_list(line: &str, value: &str) -> Result<Vec<u64>, String> {
    if value.is_empty() {
        return Ok(Vec::new());
    }
    value.split(',').map(str::parse).collect::<Result<_, _>>().map_err(|e| format!("bad line {line:?}: {e}"))
}

/// The flight program's lines of a report (`orbpose_firmware::flight::run`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FlightLines {
    /// The `frame.N=` result lines, trimmed, in order: the pose outputs
    /// (CRCs, raw heads, decoded pose) or the error of each frame, nothing
    /// that depends on timing, so two runs agree bit for bit exactly when
    /// these are equal.
    pub frames: Vec<String>,
    /// Per frame: instructions of the weights check, capture, decode and
    /// registration, fusion stage, pose stage.
    pub instructions: Vec<[u64; 5]>,
    /// The `tc.N=` lines: what each telecommand did.
    pub telecommands: Vec<String>,
    /// The `tm=` lines: the downlink, one CCSDS packet each, in hex.
    pub telemetry: Vec<String>,
    /// `flight.validate_instructions=`: validating both blobs at boot.
    pub validate_instructions: u64,
    /// `vipe.fusion_layers=`: the fusion network run once after validation,
    /// one count per layer (empty without a fusion network).
    pub fusion_layers: Vec<u64>,
    /// `vipe.pose_layers=`: the pose network the same way.
    pub pose_layers: Vec<u64>,
    /// The `flight.frames=` summary line.
    pub summary: String,
}

impl FlightLines {
    /// Instructions of the estimate on frames that produced a pose.
    #[must_use]
    pub fn estimate_instructions(&self) -> Vec<u64> {
        self.frames
            .iter()
            .zip(&self.instructions)
            .filter(|(line, _)| line.contains("=pose "))
            .map(|(_, i)| i[3] + i[4])
            .collect()
    }
}

/// A finished board run.
#[derive(Debug, Clone)]
pub struct BoardRun {
    /// The board that ran.
    pub board: Board,
    /// The firmware ELF that ran.
    pub elf: PathBuf,
    /// The parsed report.
    pub report: Report,
    /// Everything QEMU printed on stdout.
    pub stdout: String,
    /// Everything QEMU printed on stderr.
    pub stderr: String,
    /// Wall time of the QEMU run.
    pub wall: Duration,
}

/// The workspace root (the parent of this crate).
#[must_use]
pub fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

/// The target directory of the nested firmware builds.
#[must_use]
pub fn target_dir() -> PathBuf {
    workspace_root().join("target").join("qemu")
}

/// The cargo to build with: the one running us, else the one that built us.
fn cargo() -> PathBuf {
    std::env::var_os("CARGO").map_or_else(|| PathBuf::from(env!("CARGO")), PathBuf::from)
}

/// Checks that `program` can be started, with a hint to install it if not.
fn check_tool(program: &str) -> Result<(), String> {
    match Command::new(program).arg("--version").stdout(Stdio::null()).stderr(Stdio::null()).status() {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == ErrorKind::NotFound => {
            Err(format!("{program} is not installed (or not on PATH): run scripts/setup.sh"))
        }
        Err(e) => Err(format!("cannot run {program}: {e}")),
    }
}

/// Builds `board`'s firmware (release) with the extra environment `env`
/// and returns the ELF's path. [`FIXTURE_ENV`] is never inherited: the
/// build embeds a VIPE fixture only if `env` sets it. Nor is a workspace
/// wrapper (`scripts/linted.sh` runs the tests under `clippy-driver`):
/// clippy's driver compiles with MIR optimisations off, which made the
/// firmware the tests ran another binary than the one flashed, with 1 to
/// 14 % more instructions per stage; built by plain `rustc`, the tests
/// run and count the flight binary, as `qemu-report` does.
pub fn build(board: &Board, env: &[(&str, &OsStr)]) -> Result<PathBuf, String> {
    let target_dir = target_dir();
    let output = Command::new(cargo())
        .current_dir(workspace_root())
        .env("CARGO_TARGET_DIR", &target_dir)
        .env_remove(FIXTURE_ENV)
        .env_remove("RUSTC_WORKSPACE_WRAPPER")
        .env_remove("CLIPPY_ARGS")
        .envs(env.iter().copied())
        .args(["build", "--release", "-p", "orbpose-firmware", "--bin", board.bin, "--features", board.bin])
        .args(["--target", board.target])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run cargo: {e}"))?;
    if !output.status.success() {
        return Err(format!(
            "building {} for {} failed ({}):\n{}",
            board.bin,
            board.target,
            output.status,
            String::from_utf8_lossy(&output.stderr)
        ));
    }
    let elf = target_dir.join(board.target).join("release").join(board.bin);
    if !elf.is_file() {
        return Err(format!("cargo built {} but {} is missing", board.bin, elf.display()));
    }
    Ok(elf)
}

/// Parses a decimal count.
fn parse_count(line: &str, value: &str) -> Result<u64, String> {
    value.parse().map_err(|e| format!("bad count line {line:?}: {e}"))
}

/// Parses the flight lines of a report (or of the host's
/// `orbpose_firmware::flight::run`); other lines are ignored. Fails on an
/// `error=` line, a frame whose outcome was not the expected one, or a
/// missing count.
pub fn parse_flight_lines(text: &str) -> Result<FlightLines, String> {
    let mut lines = FlightLines::default();
    let (mut validate, mut fusion_layers, mut pose_layers) = (None, None, None);
    for line in text.lines().map(str::trim) {
        let Some((key, value)) = line.split_once('=') else { continue };
        match key {
            "flight.validate_instructions" => validate = Some(parse_count(line, value)?),
            "vipe.fusion_layers" => fusion_layers = Some(count_list(line, value)?),
            "vipe.pose_layers" => pose_layers = Some(count_list(line, value)?),
            "flight.frames" => lines.summary = line.to_owned(),
            "error" => return Err(format!("firmware reported an error: {value}")),
            k if k.starts_with("frame.") && k.ends_with(".expected") => {
                let (expected, counts) =
                    value.split_once(" instructions=").ok_or_else(|| format!("bad line {line:?}"))?;
                if expected != "yes" {
                    return Err(format!("frame outcome not as scripted: {line}"));
                }
                let counts: Result<Vec<u64>, _> = counts.split(',').map(str::parse).collect();
                match counts.map_err(|e| format!("bad line {line:?}: {e}"))?[..] {
                    [a, b, c, d, e] => lines.instructions.push([a, b, c, d, e]),
                    _ => return Err(format!("bad line {line:?}")),
                }
            }
            "tm" => lines.telemetry.push(value.to_owned()),
            k if k.starts_with("tc.") => lines.telecommands.push(line.to_owned()),
            k if k.starts_with("frame.") => lines.frames.push(line.to_owned()),
            _ => {}
        }
    }
    lines.validate_instructions = validate.ok_or("no flight.validate_instructions= line")?;
    lines.fusion_layers = fusion_layers.ok_or("no vipe.fusion_layers= line")?;
    lines.pose_layers = pose_layers.ok_or("no vipe.pose_layers= line")?;
    if lines.frames.is_empty() || lines.frames.len() != lines.instructions.len() {
        return Err(format!("{} frame lines, {} cost lines", lines.frames.len(), lines.instructions.len()));
    }
    if lines.summary.is_empty() {
        return Err("no flight.frames= summary".to_owned());
    }
    Ok(lines)
}

/// Parses a firmware report. Lines may end in `\r\n` (the RISC-V UART);
/// unknown lines are ignored.
pub fn parse_report(text: &str) -> Result<Report, String> {
    let mut board = None;
    let mut output = None;
    let mut checksum = None;
    let mut instructions = None;
    let mut vipe_absent = false;
    let mut stack_bytes_max = None;
    for line in text.lines().map(str::trim) {
        let Some((key, value)) = line.split_once('=') else { continue };
        match key {
            "board" => board = Some(value.to_owned()),
            "output" => {
                let values: Result<Vec<i8>, _> = value.split(',').map(str::parse).collect();
                output = Some(values.map_err(|e| format!("bad output line {line:?}: {e}"))?);
            }
            "checksum" => {
                let hex = value.strip_prefix("0x").ok_or_else(|| format!("bad checksum line {line:?}"))?;
                checksum = Some(u32::from_str_radix(hex, 16).map_err(|e| format!("bad checksum line {line:?}: {e}"))?);
            }
            "instructions" => instructions = Some(parse_count(line, value)?),
            "vipe" if value == "absent" => vipe_absent = true,
            "stack_bytes_max" => stack_bytes_max = Some(parse_count(line, value)?),
            "error" => return Err(format!("firmware reported an error: {value}")),
            _ => {}
        }
    }
    let missing = |what: &str| format!("no {what}= line in the firmware's output");
    let board = board.ok_or_else(|| missing("board"))?;
    let output = output.ok_or_else(|| missing("output"))?;
    let checksum = checksum.ok_or_else(|| missing("checksum"))?;
    let instructions = instructions.ok_or_else(|| missing("instructions"))?;
    let flight = if vipe_absent { None } else { Some(parse_flight_lines(text)?) };
    let implicit = parse_implicit_lines(text)?;
    Ok(Report { board, output, checksum, instructions, flight, implicit, stack_bytes_max })
}

/// Runs an already built firmware ELF on `board` under
/// `timeout RUN_TIMEOUT_S` and parses its report. Fails on a nonzero exit
/// status, a timeout, or a report without the expected lines.
pub fn run_elf(board: &Board, elf: &Path) -> Result<BoardRun, String> {
    check_tool("timeout")?;
    check_tool(board.qemu)?;
    let started = Instant::now();
    let output = Command::new("timeout")
        .args(["--kill-after=5", &RUN_TIMEOUT_S.to_string(), board.qemu])
        .args(board.qemu_args)
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run {}: {e}", board.qemu))?;
    let wall = started.elapsed();
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    let context = || format!("--- stdout ---\n{stdout}--- stderr ---\n{stderr}");
    match output.status.code() {
        Some(0) => {}
        Some(124 | 137) => {
            return Err(format!("{} did not exit within {RUN_TIMEOUT_S} s\n{}", board.name, context()));
        }
        _ => return Err(format!("{} exited with {}\n{}", board.name, output.status, context())),
    }
    let report = parse_report(&stdout).map_err(|e| format!("{}: {e}\n{}", board.name, context()))?;
    if report.board != board.name {
        return Err(format!("expected board={}, firmware says board={}", board.name, report.board));
    }
    Ok(BoardRun { board: *board, elf: elf.to_path_buf(), report, stdout, stderr, wall })
}

/// Builds `board`'s firmware with the extra environment `env` and runs it:
/// [`build`] then [`run_elf`].
pub fn run_board(board: &Board, env: &[(&str, &OsStr)]) -> Result<BoardRun, String> {
    // Check QEMU first: a missing emulator should say so before a build.
    check_tool(board.qemu)?;
    let elf = build(board, env)?;
    run_elf(board, &elf)
}
