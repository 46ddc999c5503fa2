//! `orbpose tm decode` on files of telemetry packets encoded by core, one
//! of them corrupted: every good packet printed, the bad one named by its
//! offset, the walk resynchronised, the exit status 1; a clean stream (raw
//! or hex) exits 0.

use std::path::{Path, PathBuf};
use std::process::Command;

use orbpose_core::telemetry::{
    BlobCheck, FixedPose, Mode, OnboardTime, PoseTelemetry, SequenceCount, StageCycles, StatusFlags, Telemetry,
    TelemetryPacket, TmHeader, WeightsCheckTelemetry, encode_telemetry,
};

fn orbpose(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_orbpose")).args(args).output().expect("run orbpose");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn path(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("tm");
    std::fs::create_dir_all(&d).expect("mkdir");
    d.join(name)
}

fn pose(frame: u32) -> TelemetryPacket {
    TelemetryPacket {
        header: TmHeader {
            sequence_count: SequenceCount::wrapping(frame as u16),
            time: OnboardTime { seconds: 100 + frame, fraction: 0x8000 },
        },
        telemetry: Telemetry::Pose(PoseTelemetry {
            frame,
            mode: Mode::Estimate,
            flags: if frame == 3 { StatusFlags::VOSPI_CRC } else { StatusFlags::OK },
            pose: FixedPose { position_mm: [10, -20, 5_000 + frame as i32], euler_urad: [1, 2, 3] },
            confidence: 65_535,
            cycles: StageCycles { capture: 1, decode: 2, fusion: 3, pose: 4 },
        }),
    }
}

fn weights_check() -> TelemetryPacket {
    let checks = [
        BlobCheck { blob: 0, expected_crc32: 0xAABB_CCDD, computed_crc32: 0xAABB_CCDD },
        BlobCheck { blob: 1, expected_crc32: 1, computed_crc32: 2 },
    ];
    TelemetryPacket {
        header: TmHeader { sequence_count: SequenceCount::wrapping(9), time: OnboardTime::default() },
        telemetry: Telemetry::WeightsCheck(WeightsCheckTelemetry::new(&checks).unwrap()),
    }
}

/// The packets' bytes back to back and where each starts.
fn stream(packets: &[TelemetryPacket]) -> (Vec<u8>, Vec<usize>) {
    let mut bytes = Vec::new();
    let mut starts = Vec::new();
    for p in packets {
        starts.push(bytes.len());
        let mut buf = [0u8; 128];
        let n = encode_telemetry(p, &mut buf).unwrap();
        bytes.extend_from_slice(&buf[..n]);
    }
    (bytes, starts)
}

/// Four packets, the second with one bit flipped in its data field.
fn corrupted() -> (PathBuf, Vec<usize>) {
    let (mut bytes, starts) = stream(&[pose(1), pose(2), pose(3), weights_check()]);
    bytes[starts[1] + 40] ^= 0x04;
    let file = path("corrupted.bin");
    std::fs::write(&file, &bytes).unwrap();
    (file, starts)
}

#[test]
fn a_bad_packet_is_named_by_offset_and_the_rest_is_decoded() {
    let (file, starts) = corrupted();
    let (ok, out, err) = orbpose(&["tm", "decode", file.to_str().unwrap()]);
    assert!(!ok, "a bad packet must fail the run\n{out}\n{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 4, "{out}");
    assert!(
        lines[0].starts_with("offset=0 len=86 seq=1 time=101.500000 pose frame=1 mode=estimate status=ok "),
        "{out}"
    );
    assert!(lines[1].starts_with(&format!("offset={} len=86 seq=3 ", starts[2])), "{out}");
    assert!(lines[1].contains("status=vospi-crc position_mm=10,-20,5003"), "{out}");
    assert!(
        lines[2].starts_with(&format!("offset={} len=40 seq=9 time=0.000000 weights-check FAIL blobs=2", starts[3]))
    );
    assert!(lines[2].ends_with("[blob=1 expected=0x00000001 computed=0x00000002 FAIL]"), "{out}");
    assert_eq!(lines[3], "3 packets, 1 bad");
    let expected = format!(
        "orbpose tm decode: offset {}: bad packet: CRC-16 mismatch; skipped 86 bytes, resynchronised at offset {}",
        starts[1], starts[2]
    );
    assert!(err.lines().any(|l| l == expected), "{err}");
    assert!(err.lines().last().unwrap().starts_with("orbpose tm: decode "), "{err}");
}

#[test]
fn json_lines_account_for_every_byte() {
    let (file, starts) = corrupted();
    let (ok, out, _) = orbpose(&["tm", "decode", file.to_str().unwrap(), "--json"]);
    assert!(!ok);
    let items: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect();
    assert_eq!(items.len(), 4, "{out}");
    let mut next = 0;
    for item in &items {
        assert_eq!(item["offset"].as_u64(), Some(next), "{item}");
        next += item["len"].as_u64().unwrap();
    }
    assert_eq!(next as usize, std::fs::metadata(&file).unwrap().len() as usize);
    assert_eq!(items[1]["offset"].as_u64(), Some(starts[1] as u64));
    assert_eq!(items[1]["error"], "CRC-16 mismatch");
    let first = &items[0];
    assert_eq!(first["type"], "pose");
    assert_eq!(first["frame"], 1);
    assert_eq!(first["mode"], "estimate");
    assert_eq!(first["status"], serde_json::json!([]));
    assert_eq!(first["position_mm"], serde_json::json!([10, -20, 5001]));
    assert_eq!(first["time_s"], 101.5);
    assert_eq!(first["confidence"], 1.0);
    assert_eq!(first["cycles"]["pose"], 4);
    assert_eq!(items[2]["status"], serde_json::json!(["vospi-crc"]));
    assert_eq!(items[3]["type"], "weights-check");
    assert_eq!(items[3]["passed"], false);
    assert_eq!(items[3]["blobs"][0]["passed"], true);
}

#[test]
fn a_clean_hex_stream_exits_zero() {
    let (bytes, starts) = stream(&[pose(7), weights_check(), pose(8)]);
    let mut text = String::from("# three packets, one per line\n\n");
    for (k, &start) in starts.iter().enumerate() {
        let end = starts.get(k + 1).copied().unwrap_or(bytes.len());
        let hex: Vec<String> = bytes[start..end].iter().map(|b| format!("{b:02x}")).collect();
        text.push_str(&hex.join(" "));
        text.push('\n');
    }
    let file = path("clean.hex");
    std::fs::write(&file, text).unwrap();
    let (ok, out, err) = orbpose(&["tm", "decode", "--hex", file.to_str().unwrap()]);
    assert!(ok, "{out}\n{err}");
    assert_eq!(out.lines().last(), Some("3 packets, 0 bad"), "{out}");
    assert!(err.is_empty(), "{err}");

    std::fs::write(&file, "0950 0\n").unwrap();
    let (ok, _, err) = orbpose(&["tm", "decode", "--hex", file.to_str().unwrap()]);
    assert!(!ok && err.contains("line 1: not an even number of hex digits"), "{err}");
    let (ok, _, err) = orbpose(&["tm", "decode", path("missing.bin").to_str().unwrap()]);
    assert!(!ok && err.contains("cannot read"), "{err}");
}

#[test]
fn a_board_console_log_is_read_by_its_tm_lines() {
    let (bytes, starts) = stream(&[pose(3), pose(4)]);
    let mut text = String::from("board=mps2-an500\nframe.3=pose fused_crc=0x00000001\n");
    for (k, &start) in starts.iter().enumerate() {
        let end = starts.get(k + 1).copied().unwrap_or(bytes.len());
        let hex: String = bytes[start..end].iter().map(|b| format!("{b:02x}")).collect();
        text.push_str(&format!("tm={hex}\nframe.{k}.expected=yes instructions=1,2,3,4,5\n"));
    }
    text.push_str("result=pass\n");
    let file = path("console.log");
    std::fs::write(&file, text).unwrap();
    let (ok, out, err) = orbpose(&["tm", "decode", "--hex", file.to_str().unwrap()]);
    assert!(ok, "{out}\n{err}");
    assert_eq!(out.lines().last(), Some("2 packets, 0 bad"), "{out}");
}
