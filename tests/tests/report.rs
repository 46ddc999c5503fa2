//! The parser of a board's report (`orbpose_tests::qemu::parse_report`) on
//! hand-written reports: both line endings, the flight and implicit-pose
//! lines, and every way a report can be incomplete or carry an error.
//!
//! These run with the QEMU test (`scripts/test-all.sh` names both targets)
//! rather than as unit tests of the crate's library, so the QEMU stage
//! builds nothing the workspace test stage has not already built.

use orbpose_tests::qemu::{FlightLines, ImplicitLines, Report, parse_report};

const SMOKE: &str = "board=b\r\noutput=1,-2\r\nchecksum=0x0000abcd\r\ninstructions=42\r\n";

#[test]
fn parses_both_line_endings() {
    let text = format!("{SMOKE}vipe=absent\r\nimplicit=absent\r\nresult=pass\r\n");
    assert_eq!(parse_report(&format!("{text}stack_bytes_max=96\r\n")).unwrap().stack_bytes_max, Some(96));
    let report = parse_report(&text).unwrap();
    let expected = Report {
        board: "b".into(),
        output: vec![1, -2],
        checksum: 0xabcd,
        instructions: 42,
        flight: None,
        implicit: None,
        stack_bytes_max: None,
    };
    assert_eq!(report, expected);
    assert_eq!(parse_report(&text.replace("\r\n", "\n")).unwrap(), report);
}

const FLIGHT: &str = "flight.validate_instructions=7\r\nvipe.fusion_layers=3,4\r\nvipe.pose_layers=5\r\n\
                      frame.0=pose fused_crc=0x00000001 xy=1,-1\r\n\
                      frame.0.expected=yes instructions=1,2,3,4,5\r\ntm=0a0b\r\ntc.1=mode diagnostic\r\n\
                      frame.1=error visible: truncated\r\nframe.1.expected=yes instructions=0,6,0,0,0\r\n\
                      flight.frames=2 poses=1 expected=yes\r\n";

const IMPLICIT: &str = "implicit.validate_instructions=9\r\nimplicit=pose maps_crc=0x00000002 rt=1,2\r\n\
                        implicit.instructions=0,1,2,3,4,5,6\r\nimplicit.layers=7,8,9\r\n\
                        implicit.detector_layers=\r\n";

#[test]
fn parses_flight_lines() {
    let report = parse_report(&format!("{SMOKE}{FLIGHT}{IMPLICIT}result=pass\r\n")).unwrap();
    let implicit = ImplicitLines {
        result: "implicit=pose maps_crc=0x00000002 rt=1,2".into(),
        instructions: [0, 1, 2, 3, 4, 5, 6],
        validate_instructions: Some(9),
        layers: vec![7, 8, 9],
        detector_layers: vec![],
    };
    assert_eq!(report.implicit, Some(implicit));
    let expected = FlightLines {
        frames: vec!["frame.0=pose fused_crc=0x00000001 xy=1,-1".into(), "frame.1=error visible: truncated".into()],
        instructions: vec![[1, 2, 3, 4, 5], [0, 6, 0, 0, 0]],
        telecommands: vec!["tc.1=mode diagnostic".into()],
        telemetry: vec!["0a0b".into()],
        validate_instructions: 7,
        fusion_layers: vec![3, 4],
        pose_layers: vec![5],
        summary: "flight.frames=2 poses=1 expected=yes".into(),
    };
    assert_eq!(report.flight.as_ref(), Some(&expected));
    assert_eq!(expected.estimate_instructions(), vec![9]);
}

#[test]
fn rejects_errors_and_missing_lines() {
    assert!(parse_report("board=b\nerror=bad stride\ninstructions=1\n").unwrap_err().contains("bad stride"));
    assert!(parse_report("board=b\noutput=1\ninstructions=1\n").unwrap_err().contains("checksum"));
    assert!(parse_report("checksum=12\n").is_err());
    let no_flight = parse_report(SMOKE).unwrap_err();
    assert!(no_flight.contains("flight"), "{no_flight}");
    let flight_error = parse_report(&format!("{SMOKE}error=flight: weights refused\n")).unwrap_err();
    assert!(flight_error.contains("weights refused"), "{flight_error}");
    let no_implicit = parse_report(&format!("{SMOKE}{FLIGHT}result=pass\n")).unwrap_err();
    assert!(no_implicit.contains("implicit"), "{no_implicit}");
    for key in ["vipe.fusion_layers=3,4", "vipe.pose_layers=5"] {
        let name = key.split('=').next().unwrap_or(key);
        let without = parse_report(&FLIGHT.replace(key, "")).unwrap_err();
        assert!(parse_report(&format!("{SMOKE}{}", FLIGHT.replace(key, ""))).unwrap_err().contains(name), "{without}");
    }
    let no_counts = IMPLICIT.replace("implicit.instructions=0,1,2,3,4,5,6", "");
    assert!(parse_report(&format!("{SMOKE}{FLIGHT}{no_counts}")).unwrap_err().contains("implicit.instructions"));
    // The six counts of a firmware from before the averaging crops: refused.
    let six = IMPLICIT.replace("implicit.instructions=0,1,2,3,4,5,6", "implicit.instructions=0,1,2,3,4,5");
    assert!(parse_report(&format!("{SMOKE}{FLIGHT}{six}")).unwrap_err().contains("implicit.instructions"));
    // A firmware from before the per-layer counts: refused.
    let no_layers = IMPLICIT.replace("implicit.layers=7,8,9", "");
    assert!(parse_report(&format!("{SMOKE}{FLIGHT}{no_layers}")).unwrap_err().contains("implicit.layers"));
    let bad_layers = IMPLICIT.replace("implicit.detector_layers=", "implicit.detector_layers=1,,2");
    assert!(parse_report(&format!("{SMOKE}{FLIGHT}{bad_layers}")).unwrap_err().contains("detector_layers"));
    let failed = parse_report(&format!("{SMOKE}{FLIGHT}error=implicit: model: bad blob\n")).unwrap_err();
    assert!(failed.contains("bad blob"), "{failed}");
    let unexpected = FLIGHT.replace("frame.1.expected=yes", "frame.1.expected=no");
    assert!(parse_report(&format!("{SMOKE}{unexpected}")).unwrap_err().contains("not as scripted"));
}
