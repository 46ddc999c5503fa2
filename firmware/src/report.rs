//! The text a board prints after its runs.
//!
//! The QEMU tests (`orbpose-tests`) parse these lines, so their form is an
//! interface. A board prints the smoke lines ([`write_smoke`]), then the
//! VIPE lines ([`write_vipe`], or `vipe=absent` from [`write_vipe_absent`]
//! when the build embedded no fixture), then the result ([`write_result`]):
//!
//! ```text
//! board=<name>
//! output=<o0>,<o1>,...,<o9>
//! checksum=0x<crc32, 8 lower-case hex digits>
//! instructions=<decimal count of the smoke::run call>
//! vipe.fused_crc=0x<crc32 of the fused V image>
//! vipe.xy=<raw int8 x>,<raw int8 y>
//! vipe.z=<raw int8 z>
//! vipe.logits_crc=0x<crc32 of the raw orientation logits>
//! vipe.pmf_crc=0x<crc32 of the orientation PMF, f32 little-endian>
//! vipe.pose=<x>,<y>,<z>,<rx>,<ry>,<rz>
//! vipe.confidence=<confidence>
//! vipe.validate_instructions=<decimal count of validating both blobs>
//! vipe.instructions=<decimal count of the estimate on the frame pair>
//! result=pass
//! ```
//!
//! Pose and confidence are `f32` in Rust's `{}` form, the shortest text that
//! reads back as the same value, so equal text means equal bits on every
//! target. A failed run replaces its value lines by `error=<message>` (the
//! smoke one), `error=vipe: <message>` (the VIPE one), and the last line is
//! then `result=fail`.

use core::fmt::{self, Write};

use crate::frame_loop::FrameResult;
use crate::smoke::SmokeOutput;
use crate::vipe::VipeRun;
use orbpose_core::KernelError;
use orbpose_core::model::pipeline::PipelineError;

/// Writes the smoke lines of one run on `board` that took `instructions`.
pub fn write_smoke<W: Write>(
    out: &mut W,
    board: &str,
    result: &Result<SmokeOutput, KernelError>,
    instructions: u64,
) -> fmt::Result {
    writeln!(out, "board={board}")?;
    match result {
        Ok(smoke) => {
            out.write_str("output=")?;
            for (i, value) in smoke.output.iter().enumerate() {
                if i > 0 {
                    out.write_char(',')?;
                }
                write!(out, "{value}")?;
            }
            out.write_char('\n')?;
            writeln!(out, "checksum=0x{:08x}", smoke.checksum)?;
        }
        Err(error) => writeln!(out, "error={error}")?,
    }
    writeln!(out, "instructions={instructions}")
}

/// Writes the VIPE lines of one pipeline run.
pub fn write_vipe<W: Write>(out: &mut W, result: &Result<VipeRun, PipelineError>) -> fmt::Result {
    let run = match result {
        Ok(run) => run,
        Err(error) => return writeln!(out, "error=vipe: {error}"),
    };
    let report = &run.report;
    writeln!(out, "vipe.fused_crc=0x{:08x}", report.fused_crc)?;
    let [x, y] = report.xy;
    writeln!(out, "vipe.xy={x},{y}")?;
    writeln!(out, "vipe.z={}", report.z)?;
    writeln!(out, "vipe.logits_crc=0x{:08x}", report.logits_crc)?;
    writeln!(out, "vipe.pmf_crc=0x{:08x}", report.pmf_crc)?;
    let pose = &report.estimate.pose;
    let [tx, ty, tz] = pose.translation;
    let e = pose.euler;
    writeln!(out, "vipe.pose={tx},{ty},{tz},{},{},{}", e.rx, e.ry, e.rz)?;
    writeln!(out, "vipe.confidence={}", report.estimate.confidence)?;
    writeln!(out, "vipe.validate_instructions={}", run.instructions.validate)?;
    writeln!(out, "vipe.instructions={}", run.instructions.estimate)
}

/// Writes one frame of the flight program: the result line (bit-exact
/// across targets) and its cost line.
///
/// ```text
/// frame.<n>=pose fused_crc=0x... xy=<x>,<y> z=<z> logits_crc=0x... pmf_crc=0x... pose=<x>,<y>,<z>,<rx>,<ry>,<rz> confidence=<c>
/// frame.<n>=error <message>
/// frame.<n>.expected=<yes|no> instructions=<weights check>,<capture>,<decode>,<fusion>,<pose>
/// ```
pub fn write_frame<W: Write>(out: &mut W, result: &FrameResult, expected: bool) -> fmt::Result {
    let n = result.frame;
    match &result.outcome {
        Ok(report) => {
            let [x, y] = report.xy;
            let pose = &report.estimate.pose;
            let [tx, ty, tz] = pose.translation;
            let e = pose.euler;
            writeln!(
                out,
                "frame.{n}=pose fused_crc=0x{:08x} xy={x},{y} z={} logits_crc=0x{:08x} pmf_crc=0x{:08x} \
                 pose={tx},{ty},{tz},{},{},{} confidence={}",
                report.fused_crc,
                report.z,
                report.logits_crc,
                report.pmf_crc,
                e.rx,
                e.ry,
                e.rz,
                report.estimate.confidence
            )?;
        }
        Err(error) => writeln!(out, "frame.{n}=error {error}")?,
    }
    let t = result.timing;
    writeln!(
        out,
        "frame.{n}.expected={} instructions={},{},{},{},{}",
        if expected { "yes" } else { "no" },
        t.weights_check,
        t.capture,
        t.decode,
        t.fusion,
        t.pose
    )
}

/// Writes the line that says the build embedded no VIPE fixture.
pub fn write_vipe_absent<W: Write>(out: &mut W) -> fmt::Result {
    writeln!(out, "vipe=absent")
}

/// Writes the last line: `result=pass` or `result=fail`.
pub fn write_result<W: Write>(out: &mut W, pass: bool) -> fmt::Result {
    writeln!(out, "result={}", if pass { "pass" } else { "fail" })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vipe::{VipeInstructions, VipeReport};
    use orbpose_core::model::pipeline::PoseEstimate;
    use orbpose_core::orientation::OrientationError;
    use orbpose_core::pose::{Euler, Pose};
    use std::string::String;

    #[test]
    fn smoke_lines() -> Result<(), fmt::Error> {
        let smoke = SmokeOutput { output: [1, -2, 3, 4, 5, 6, 7, 8, 9, -128], checksum: 0xAB };
        let mut text = String::new();
        write_smoke(&mut text, "test", &Ok(smoke), 1234)?;
        write_result(&mut text, true)?;
        assert_eq!(
            text,
            "board=test\noutput=1,-2,3,4,5,6,7,8,9,-128\nchecksum=0x000000ab\ninstructions=1234\nresult=pass\n"
        );
        let mut text = String::new();
        write_smoke(&mut text, "test", &Err(KernelError::BadStride), 5)?;
        write_result(&mut text, false)?;
        assert!(text.contains("error=stride or dilation is zero or too large\n"));
        assert!(text.ends_with("instructions=5\nresult=fail\n"));
        Ok(())
    }

    #[test]
    fn vipe_lines() -> Result<(), fmt::Error> {
        let estimate = PoseEstimate {
            pose: Pose { translation: [0.1, -0.25, 3.0], euler: Euler { rx: -0.0, ry: 1.0e-7, rz: 1.234_567_9 } },
            confidence: 0.5,
        };
        let report =
            VipeReport { fused_crc: 0x1234, xy: [-128, 7], z: 0, logits_crc: 0xDEAD_BEEF, pmf_crc: 0xF, estimate };
        let run = VipeRun { report, instructions: VipeInstructions { validate: 10, estimate: 20 } };
        let mut text = String::new();
        write_vipe(&mut text, &Ok(run))?;
        assert_eq!(
            text,
            "vipe.fused_crc=0x00001234\nvipe.xy=-128,7\nvipe.z=0\nvipe.logits_crc=0xdeadbeef\nvipe.pmf_crc=0x0000000f\n\
             vipe.pose=0.1,-0.25,3,-0,0.0000001,1.2345679\nvipe.confidence=0.5\n\
             vipe.validate_instructions=10\nvipe.instructions=20\n"
        );
        let mut text = String::new();
        write_vipe(&mut text, &Err(PipelineError::Shape))?;
        assert_eq!(text, "error=vipe: networks or images have mismatched shapes\n");
        let mut text = String::new();
        write_vipe(&mut text, &Err(PipelineError::Orientation(OrientationError::NoMeanDirection)))?;
        assert!(text.starts_with("error=vipe: orientation: "));
        let mut text = String::new();
        write_vipe_absent(&mut text)?;
        assert_eq!(text, "vipe=absent\n");
        Ok(())
    }
}
