//! `orbpose tm decode FILE [--hex] [--json]`: the ground side of the
//! board's telemetry.
//!
//! FILE is telemetry packets back to back, as a board downlinks them: raw
//! bytes, or with `--hex` a text file of hex lines (whitespace inside a line
//! is ignored, blank lines and lines starting with `#` are skipped; the
//! bytes of all lines form one stream; in a board's console log, which has
//! `tm=<hex>` lines among others, only those are read). The walk is core's
//! [`TelemetryStream`], the same code the `telemetry` fuzz target runs:
//!
//! - every valid packet prints one line on stdout: `offset=O len=L` and the
//!   packet's `key=value` fields (or, with `--json`, one JSON object per
//!   line);
//! - where no valid packet starts, one line on stderr names the offset and
//!   why (`offset 172: bad packet: CRC-16 mismatch; skipped 80 bytes,
//!   resynchronised at offset 252`); with `--json` the same also goes to
//!   stdout as `{"offset":…,"len":…,"error":…}` so that the JSON lines
//!   account for every byte. Resynchronisation: the next offset at which a
//!   whole valid packet starts (right header, APID, length and CRC);
//! - in text mode the last stdout line is `N packets, M bad`.
//!
//! Exits 1 if any bytes were bad (or the file cannot be read), 0 otherwise.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use orbpose_core::telemetry::{
    StreamItem, Telemetry, TelemetryPacket, TelemetryStream, confidence_unit, tm::StageCycles,
};
use serde_json::{Value, json};

/// Options of `orbpose tm`.
#[derive(Debug, Clone, clap::Args)]
pub struct TmArgs {
    /// What to do with telemetry.
    #[command(subcommand)]
    pub command: TmCommand,
}

/// `orbpose tm` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum TmCommand {
    /// Decode a file of telemetry packets (CCSDS/PUS-C, as the board sends
    /// them): one line per packet, one error line per bad span; exits 1 if
    /// any bytes were bad.
    Decode(DecodeArgs),
}

/// Options of `orbpose tm decode`.
#[derive(Debug, Clone, clap::Args)]
pub struct DecodeArgs {
    /// Packets back to back: raw bytes, or hex lines with `--hex`.
    pub file: PathBuf,
    /// FILE is text: lines of hex digits.
    #[arg(long)]
    pub hex: bool,
    /// Print one JSON object per line instead of `key=value` text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `orbpose tm`.
pub fn run(args: &TmArgs) -> Result<(), String> {
    match &args.command {
        TmCommand::Decode(decode_args) => decode(decode_args),
    }
}

/// Runs `orbpose tm decode`.
pub fn decode(args: &DecodeArgs) -> Result<(), String> {
    let bytes = read_stream(&args.file, args.hex)?;
    let mut stdout = std::io::stdout().lock();
    let (mut packets, mut bad) = (0usize, 0usize);
    for item in TelemetryStream::new(&bytes) {
        let line = match item {
            StreamItem::Packet { offset, len, packet } => {
                packets += 1;
                if args.json {
                    packet_json(offset, len, &packet).to_string()
                } else {
                    format!("offset={offset} len={len} {packet}")
                }
            }
            StreamItem::Garbage { offset, len, error } => {
                bad += 1;
                let end = offset + len;
                let resumed =
                    if end < bytes.len() { format!("resynchronised at offset {end}") } else { "to the end".to_owned() };
                eprintln!("orbpose tm decode: offset {offset}: bad packet: {error}; skipped {len} bytes, {resumed}");
                if !args.json {
                    continue;
                }
                json!({ "offset": offset, "len": len, "error": error.to_string() }).to_string()
            }
        };
        writeln!(stdout, "{line}").map_err(|e| format!("stdout: {e}"))?;
    }
    if !args.json {
        writeln!(stdout, "{packets} packets, {bad} bad").map_err(|e| format!("stdout: {e}"))?;
    }
    if bad == 0 { Ok(()) } else { Err(format!("decode {}: {bad} bad span(s), {packets} packets", args.file.display())) }
}

/// The file's bytes, or its hex lines decoded.
fn read_stream(path: &Path, hex: bool) -> Result<Vec<u8>, String> {
    if !hex {
        return std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()));
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    // A board's console log (the QEMU bins print `tm=<hex>` among their
    // other lines): its `tm=` lines only.
    let board_log = text.lines().any(|l| l.trim_start().starts_with("tm="));
    let mut bytes = Vec::new();
    for (number, line) in text.lines().enumerate() {
        let line = line.trim_start();
        let line = match line.strip_prefix("tm=") {
            Some(hex) => hex,
            None if board_log => continue,
            None => line,
        };
        let digits: Vec<u8> = line.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
        if digits.is_empty() || digits.first() == Some(&b'#') {
            continue;
        }
        let bad_line = || format!("{} line {}: not an even number of hex digits", path.display(), number + 1);
        if !digits.len().is_multiple_of(2) {
            return Err(bad_line());
        }
        for pair in digits.chunks_exact(2) {
            let pair = std::str::from_utf8(pair).map_err(|_| bad_line())?;
            bytes.push(u8::from_str_radix(pair, 16).map_err(|_| bad_line())?);
        }
    }
    Ok(bytes)
}

fn cycles_json(c: &StageCycles) -> Value {
    json!({ "capture": c.capture, "decode": c.decode, "fusion": c.fusion, "pose": c.pose })
}

/// One packet as a JSON object: `offset`, `len`, the header fields, `type`
/// and the report's fields, in the packet's units (plus `time_s` and
/// `confidence` as plain fractions).
fn packet_json(offset: usize, len: usize, packet: &TelemetryPacket) -> Value {
    let time = packet.header.time;
    let mut object = json!({
        "offset": offset,
        "len": len,
        "sequence_count": packet.header.sequence_count.value(),
        "time": { "seconds": time.seconds, "fraction": time.fraction },
        "time_s": f64::from(time.seconds) + f64::from(time.fraction) / 65536.0,
        "type": packet.telemetry.kind(),
        "subtype": packet.telemetry.subtype(),
    });
    let fields = match &packet.telemetry {
        Telemetry::Pose(p) => json!({
            "frame": p.frame,
            "mode": p.mode.name(),
            "status": p.flags.names().collect::<Vec<_>>(),
            "status_bits": p.flags.bits(),
            "position_mm": p.pose.position_mm,
            "euler_urad": p.pose.euler_urad,
            "confidence": confidence_unit(p.confidence),
            "confidence_raw": p.confidence,
            "cycles": cycles_json(&p.cycles),
        }),
        Telemetry::Diagnostics(d) => json!({
            "frame": d.frame,
            "visible_crc32": d.visible_crc32,
            "infrared_crc32": d.infrared_crc32,
            "fused_crc32": d.fused_crc32,
            "logits_crc32": d.logits_crc32,
            "pmf_crc32": d.pmf_crc32,
            "raw_xy": d.raw_xy,
            "raw_z": d.raw_z,
            "cycles": cycles_json(&d.cycles),
        }),
        Telemetry::WeightsCheck(w) => json!({
            "passed": w.all_passed(),
            "blobs": w.checks().iter().map(|c| json!({
                "blob": c.blob,
                "expected_crc32": c.expected_crc32,
                "computed_crc32": c.computed_crc32,
                "passed": c.passed(),
            })).collect::<Vec<_>>(),
        }),
    };
    if let (Some(object), Value::Object(fields)) = (object.as_object_mut(), fields) {
        object.extend(fields);
    }
    object
}
