//! Host-vs-QEMU parity: the smoke network and the whole flight program —
//! camera frames over the simulated DMA, decode, registration, weights
//! checks, the VIPE int8 pipeline with the shipped weights — on both boards.
//!
//! The camera fixture (two rendered scenes as RGB565 visible frames and
//! VoSPI IR segments) is generated once for this test binary, in
//! `target/qemu/vipe-fixture/`. Each board's firmware is built with it
//! embedded (release, its own target directory) and run under QEMU with
//! exact instruction counting. Its smoke output and checksum must equal
//! `orbpose_firmware::smoke::run()` here on the host, and its `frame.N=`
//! lines — per frame the CRC of the fused V image, raw XY and Z, the CRCs
//! of the orientation logits and PMF, the decoded pose and confidence, or
//! the frame's error — must equal those of `orbpose_firmware::flight::run`
//! on the same bytes here: the pipeline is bit-exact across x86-64,
//! Cortex-M7 and RV32, and the scripted faults (a visible frame killed
//! mid-transfer, a corrupted VoSPI packet, a stalled visible DMA, an IR bus
//! fault) each cost exactly their frame on every target. Instruction counts
//! and QEMU wall times are printed (`--nocapture`).
//!
//! A missing QEMU fails the test with a pointer to `scripts/setup.sh`: a
//! parity check that silently skips is no check.

use std::sync::OnceLock;
use std::time::Instant;

use orbpose_core::telemetry::{OnboardTime, StageCycles, Telemetry, TelemetryPacket, decode_telemetry};
use orbpose_firmware::smoke;
use orbpose_tests::fixture::{CameraFixture, camera_fixture};
use orbpose_tests::qemu::{self, Board, FlightLines, ImplicitLines};

fn fixture() -> &'static CameraFixture {
    static TIMED: OnceLock<()> = OnceLock::new();
    let started = Instant::now();
    let fixture = match camera_fixture() {
        Ok(fixture) => fixture,
        Err(e) => panic!("cannot create the camera fixture: {e}"),
    };
    TIMED.get_or_init(|| {
        println!("camera fixture in {} ({:.1} s)", fixture.dir.display(), started.elapsed().as_secs_f64())
    });
    fixture
}

/// The flight lines of the host's run on the fixture, computed once.
fn host_flight() -> &'static FlightLines {
    static HOST: OnceLock<FlightLines> = OnceLock::new();
    HOST.get_or_init(|| {
        let started = Instant::now();
        let (text, pass) = fixture().run_on_host();
        assert!(pass, "the flight program failed on the host:\n{text}");
        let lines = match qemu::parse_flight_lines(&text) {
            Ok(lines) => lines,
            Err(e) => panic!("host flight report: {e}\n{text}"),
        };
        println!("host (x86-64) flight ({:.1} s):\n  {}", started.elapsed().as_secs_f64(), lines.frames.join("\n  "));
        lines
    })
}

/// The downlink's packets, decoded, with time and stage costs zeroed.
fn untimed(lines: &[String]) -> Vec<TelemetryPacket> {
    lines
        .iter()
        .map(|hex| {
            let bytes: Vec<u8> = (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(hex.get(i..i + 2).unwrap_or("zz"), 16).expect("hex telemetry"))
                .collect();
            let (mut packet, n) = decode_telemetry(&bytes).expect("a telemetry packet");
            assert_eq!(n, bytes.len(), "trailing bytes after a packet");
            packet.header.time = OnboardTime::default();
            match &mut packet.telemetry {
                Telemetry::Pose(p) => p.cycles = StageCycles::default(),
                Telemetry::Diagnostics(d) => d.cycles = StageCycles::default(),
                Telemetry::WeightsCheck(_) => {}
            }
            packet
        })
        .collect()
}

/// The implicit-pose lines of the host's run on the fixture's scene,
/// computed once, with the poses' errors against the truth printed.
fn host_implicit() -> &'static ImplicitLines {
    static HOST: OnceLock<ImplicitLines> = OnceLock::new();
    HOST.get_or_init(|| {
        let implicit = &fixture().implicit;
        let (text, result) = match implicit.run_on_host() {
            Ok(run) => run,
            Err(e) => panic!("the implicit-pose run failed on the host: {e}"),
        };
        let lines = match qemu::parse_implicit_lines(&text) {
            Ok(Some(lines)) => lines,
            other => panic!("host implicit-pose report: {other:?}\n{text}"),
        };
        println!(
            "host (x86-64) implicit-pose on the {} ({}):\n  {}",
            implicit.object,
            implicit.describe(&result),
            lines.result
        );
        lines
    })
}

fn check_board(board: &Board) {
    let host = match smoke::run() {
        Ok(host) => host,
        Err(e) => panic!("smoke::run failed on the host: {e}"),
    };
    let host_flight = host_flight();
    let run = match qemu::run_board(board, &fixture().env()) {
        Ok(run) => run,
        Err(e) => panic!("{} ({}): {e}", board.name, board.target),
    };
    let report = &run.report;
    let Some(flight) = &report.flight else {
        panic!("{}: firmware says vipe=absent although it was built with the fixture", board.name)
    };
    let estimates = flight.estimate_instructions();
    println!(
        "{}: smoke instructions={} checksum={:#010x} (host {:#010x}); validating both blobs {} instructions; \
         networks per frame {:?}; per-frame (weights check, capture, decode, fusion, pose) {:?}; QEMU wall {:.2} s",
        board.name,
        report.instructions,
        report.checksum,
        host.checksum,
        flight.validate_instructions,
        estimates,
        flight.instructions,
        run.wall.as_secs_f64()
    );
    println!("{} {}", board.name, flight.summary);
    assert_eq!(report.output, host.output, "{}: smoke output differs from the host's", board.name);
    assert_eq!(report.checksum, host.checksum, "{}: smoke checksum differs from the host's", board.name);
    assert!(report.instructions > 0, "{}: no smoke instructions counted", board.name);
    assert_eq!(flight.frames, host_flight.frames, "{}: frame results differ from the host's", board.name);
    assert_eq!(flight.summary, host_flight.summary, "{}: flight summary differs from the host's", board.name);
    assert_eq!(flight.telecommands, host_flight.telecommands, "{}: telecommands handled differently", board.name);
    // The downlink: the same packets but for the on-board time and the
    // stage costs, which count instructions on a board and calls here.
    let (board_tm, host_tm) = (untimed(&flight.telemetry), untimed(&host_flight.telemetry));
    assert_eq!(board_tm.len(), 11, "{}: {} telemetry packets", board.name, board_tm.len());
    assert_eq!(board_tm, host_tm, "{}: telemetry differs from the host's", board.name);
    assert!(estimates.len() == 3 && estimates.iter().all(|&n| n > 0), "{}: estimates {estimates:?}", board.name);
    assert!(flight.validate_instructions > 0, "{}: no validation instructions counted", board.name);
    // The two VIPE networks once more after validation, layer by layer: a
    // count for each layer, none 0, and in all within the first pose
    // frame's fusion and pose stages, which also convert the images (1.3 %
    // and 0.4 % of them on the M7 when this was written; 5 % at most).
    let first = flight.frames.iter().zip(&flight.instructions).find(|(line, _)| line.contains("=pose "));
    let stages = first.map_or([0; 5], |(_, &counts)| counts);
    for (name, layers, host_layers, stage) in [
        ("fusion", &flight.fusion_layers, &host_flight.fusion_layers, stages[3]),
        ("pose", &flight.pose_layers, &host_flight.pose_layers, stages[4]),
    ] {
        let in_layers: u64 = layers.iter().sum();
        println!("{} vipe {name} network: {in_layers} instructions in its layers, {stage} in its stage", board.name);
        assert_eq!(layers.len(), host_layers.len(), "{}: {name} layers {layers:?}", board.name);
        assert!(!layers.is_empty() && layers.iter().all(|&n| n > 0), "{}: {name} layers {layers:?}", board.name);
        assert!(
            in_layers <= stage && stage - in_layers <= stage / 20,
            "{}: {name} layers {in_layers}, its stage {stage}",
            board.name
        );
    }

    // The implicit-pose network, DP-PnP and the EPnP baseline on the
    // fixture's scene: the same outputs and poses, bit for bit.
    let Some(implicit) = &report.implicit else {
        panic!("{}: firmware says implicit=absent although it was built with the scene", board.name)
    };
    let [detect, crop, maps, dp_pnp, decode, epnp, averaging] = implicit.instructions;
    println!(
        "{} implicit-pose: validating {:?} instructions; detector {detect}, crop {crop}, maps {maps}, DP-PnP head {dp_pnp}, \
         decode {decode} (network pose {} in all), EPnP + RANSAC {epnp}, the other averaging crops {averaging} \
         instructions",
        board.name,
        implicit.validate_instructions,
        crop + maps + dp_pnp + decode,
    );
    assert_eq!(implicit.result, host_implicit().result, "{}: implicit-pose results differ from the host's", board.name);
    // Every stage but the detector's, which runs only with a shipped blob.
    let detector = orbpose_weights::find(orbpose_firmware::implicit::DETECTOR_BLOB).is_some();
    assert_eq!(detect > 0, detector, "{}: detector instructions {detect}", board.name);
    assert_eq!(implicit.result.contains("roi=scene"), !detector, "{}: {}", board.name, implicit.result);
    assert!(implicit.instructions[1..].iter().all(|&n| n > 0), "{}: {:?}", board.name, implicit.instructions);
    assert!(implicit.validate_instructions.is_some_and(|n| n > 0), "{}: no implicit validation count", board.name);
    // The per-layer counts of the first crop's network: one for each
    // layer, the maps' stage the sum of a prefix of them, the head's the
    // rest and the return from the run (0.1 % of it at most).
    let layers = &implicit.layers;
    assert_eq!(layers.len(), host_implicit().layers.len(), "{}: {layers:?}", board.name);
    assert!(!layers.is_empty() && layers.iter().all(|&n| n > 0), "{}: {layers:?}", board.name);
    let prefix: Vec<u64> = layers
        .iter()
        .scan(0, |sum, &n| {
            *sum += n;
            Some(*sum)
        })
        .collect();
    assert!(prefix.contains(&maps), "{}: maps {maps} is no prefix of {layers:?}", board.name);
    let head = prefix.last().copied().unwrap_or(0) - maps;
    assert!(head <= dp_pnp && dp_pnp - head <= dp_pnp / 1_000, "{}: head {dp_pnp}, its layers {head}", board.name);
    let detector_layers = &implicit.detector_layers;
    assert_eq!(!detector_layers.is_empty(), detector, "{}: {detector_layers:?}", board.name);
    let in_layers: u64 = detector_layers.iter().sum();
    assert!(in_layers <= detect && detector_layers.iter().all(|&n| n > 0), "{}: {detector_layers:?}", board.name);
}

#[test]
fn mps2_an500_matches_host() {
    check_board(&qemu::MPS2_AN500);
}

#[test]
fn virt_rv32_matches_host() {
    check_board(&qemu::VIRT_RV32);
}

/// The boards' implicit-pose code takes each pose variant the host trains
/// (bilinear pyramid, plain RT head, deeper backbone), found by the
/// description hash its blob records, and runs it on the fixture's scene
/// (seeded weights: this checks the dispatch and the run, not accuracy);
/// a blob of another network is refused by name.
#[test]
fn every_pose_variant_runs_through_the_boards_code() {
    use orbpose_core::model::ModelError;
    use orbpose_firmware::implicit::{ImplicitError, POSE_VARIANTS};
    use orbpose_host::parity::AlignedBlob;
    use orbpose_host::quantize::{SeededExport, export_seeded};

    let opts = SeededExport { images: 2, bn_passes: 2, ..SeededExport::default() };
    let implicit = &fixture().implicit;
    let mut results = Vec::new();
    for arch in POSE_VARIANTS {
        let (_, bytes) = export_seeded(arch, &opts).expect("seeded export");
        let blob = AlignedBlob::new(&bytes);
        let (text, result) = implicit.run_blob_on_host(blob.bytes(), None).expect("the variant validates");
        let report = result.unwrap_or_else(|e| panic!("{text}: {e}"));
        // Fused wherever some crop's network pose decoded (the first's
        // may not, with seeded weights).
        assert_eq!(report.fused.is_some(), report.averaged.is_some(), "{text}");
        assert!(report.network.is_err() || report.averaged.is_some(), "{text}");
        assert!(text.starts_with("implicit=pose roi=scene") && text.contains(" fused="), "{text}");
        results.push(text);
    }
    // Five different networks, five different results (a head variant
    // shares its maps with the DP-PnP one of the same seed, not its pose).
    results.sort_unstable();
    results.dedup();
    assert_eq!(results.len(), POSE_VARIANTS.len());
    let (_, detector) = export_seeded(&orbpose_core::model::implicit::DETECTOR, &opts).expect("seeded export");
    let mut arena = vec![0i8; orbpose_firmware::implicit::ARENA_LEN];
    let detector = AlignedBlob::new(&detector);
    let refused = orbpose_firmware::implicit::validate(detector.bytes(), &mut arena);
    assert_eq!(refused.err(), Some(ImplicitError::Model(ModelError::ArchHash)));
}
