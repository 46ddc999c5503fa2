//! The text a board prints after its runs.
//!
//! The QEMU tests (`orbpose-tests`) parse these lines, so their form is an
//! interface. A board prints the smoke lines ([`write_smoke`]), then the
//! flight program's lines (`crate::flight::run`: the validation cost, per
//! frame [`write_frame`]'s two lines and its telemetry, the telecommand
//! lines, a summary), or `vipe=absent` ([`write_vipe_absent`]) when the
//! build embedded no camera fixture, then the result ([`write_result`]):
//!
//! ```text
//! board=<name>
//! output=<o0>,<o1>,...,<o9>
//! checksum=0x<crc32, 8 lower-case hex digits>
//! instructions=<decimal count of the smoke::run call>
//! flight.validate_instructions=<validating both blobs>
//! vipe.fusion_layers=<the fusion network once more after validation, one count per layer; empty without one>
//! vipe.pose_layers=<the pose network the same way>
//! frame.0=pose fused_crc=0x... xy=<x>,<y> z=<z> logits_crc=0x... pmf_crc=0x... pose=<x>,<y>,<z>,<rx>,<ry>,<rz> confidence=<c>
//! frame.0.expected=yes instructions=<weights check>,<capture>,<decode>,<fusion>,<pose>
//! tm=<hex of a CCSDS telemetry packet>
//! tc.2=report
//! frame.1=error visible: frame truncated after 32000 bytes
//! ...
//! flight.frames=7 poses=3 ... expected=yes
//! implicit.validate_instructions=<validating the implicit-pose blob>
//! implicit=pose roi=<source> <cx>,<cy>,<side> maps_crc=0x... rt=<12 raw int8> network=<R row-major>,<t> epnp=<R>,<t> inliers=<k>/<n> crops=<k> averaged=<R>,<t> epnp_averaged=<R>,<t> fused=<R>,<t>
//! implicit.instructions=<detect>,<crop>,<maps>,<dp-pnp>,<decode>,<epnp>,<averaging>
//! implicit.layers=<the first crop's network, one count per layer>
//! implicit.detector_layers=<the detector's, one count per layer; empty without one>
//! result=pass
//! ```
//!
//! ([`write_implicit`]; `implicit=absent` without a scene; the ROI's
//! source is `scene`, `detected:<class>,<logit>,<x0>,<y0>,<x1>,<y1>` or
//! `missed:<detections of other classes>`; `network=` or `epnp=` say
//! `error <message>` when that estimate failed, `averaged=none` and
//! `fused=none` when no crop's pose decoded, `epnp_averaged=none` when
//! EPnP found none.)
//!
//! Pose and confidence are `f32` in Rust's `{}` form, the shortest text that
//! reads back as the same value, so equal text means equal bits on every
//! target. A failed smoke run replaces its value lines by `error=<message>`,
//! a flight program that cannot start prints `error=flight: <message>`, and
//! the last line is then `result=fail`.

use core::fmt::{self, Write};

use crate::frame_loop::FrameResult;
use crate::implicit::{ImplicitError, ImplicitReport, LayerCounts, RoiSource};
use crate::smoke::SmokeOutput;
use orbpose_core::KernelError;
use orbpose_core::pose::RigidPose;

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
            write_list(out, &smoke.output)?;
            out.write_char('\n')?;
            writeln!(out, "checksum=0x{:08x}", smoke.checksum)?;
        }
        Err(error) => writeln!(out, "error={error}")?,
    }
    writeln!(out, "instructions={instructions}")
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

/// Writes a rigid pose as its rotation (row-major) then translation.
fn write_rigid<W: Write>(out: &mut W, pose: &RigidPose) -> fmt::Result {
    for (i, v) in pose.rotation.iter().flatten().chain(&pose.translation).enumerate() {
        if i > 0 {
            out.write_char(',')?;
        }
        write!(out, "{v}")?;
    }
    Ok(())
}

/// Writes the implicit-pose run's lines: its outputs and its stage costs,
/// or `error=implicit: <message>`.
pub fn write_implicit<W: Write>(out: &mut W, result: &Result<ImplicitReport, ImplicitError>) -> fmt::Result {
    let report = match result {
        Ok(report) => report,
        Err(e) => return writeln!(out, "error=implicit: {e}"),
    };
    out.write_str("implicit=pose roi=")?;
    match &report.source {
        RoiSource::Scene => out.write_str("scene")?,
        RoiSource::Detected(d) => {
            let [x0, y0, x1, y1] = d.bbox;
            write!(out, "detected:{},{},{x0},{y0},{x1},{y1}", d.object, d.score)?;
        }
        RoiSource::Missed { found } => write!(out, "missed:{found}")?,
    }
    let roi = &report.roi;
    write!(out, " {},{},{} maps_crc=0x{:08x} rt=", roi.cx, roi.cy, roi.side, report.maps_crc)?;
    write_list(out, &report.rt)?;
    out.write_str(" network=")?;
    match &report.network {
        Ok(pose) => write_rigid(out, pose)?,
        Err(e) => write!(out, "error {e}")?,
    }
    out.write_str(" epnp=")?;
    match &report.epnp {
        Ok(solution) => {
            write_rigid(out, &solution.pose)?;
            write!(out, " inliers={}/{}", solution.inliers, report.correspondences)?;
        }
        Err(e) => write!(out, "error {e} inliers=0/{}", report.correspondences)?,
    }
    write!(out, " crops={}", report.crops)?;
    for (key, pose) in
        [(" averaged=", &report.averaged), (" epnp_averaged=", &report.epnp_averaged), (" fused=", &report.fused)]
    {
        out.write_str(key)?;
        match pose {
            Some(pose) => write_rigid(out, pose)?,
            None => out.write_str("none")?,
        }
    }
    let c = &report.counts;
    writeln!(
        out,
        "\nimplicit.instructions={},{},{},{},{},{},{}",
        c.detect, c.crop, c.maps, c.dp_pnp, c.decode, c.epnp, c.averaging
    )?;
    out.write_str("implicit.layers=")?;
    write_list(out, c.layers.as_slice())?;
    out.write_str("\nimplicit.detector_layers=")?;
    write_list(out, c.detector_layers.as_slice())?;
    out.write_char('\n')
}

/// Writes `key=` and one count per layer ([`write_implicit`]'s form), for
/// the flight program's `vipe.fusion_layers=` and `vipe.pose_layers=`.
pub fn write_layers<W: Write>(out: &mut W, key: &str, counts: &LayerCounts) -> fmt::Result {
    write!(out, "{key}=")?;
    write_list(out, counts.as_slice())?;
    out.write_char('\n')
}

/// Writes `values` comma-separated.
fn write_list<W: Write, T: fmt::Display>(out: &mut W, values: &[T]) -> fmt::Result {
    for (i, value) in values.iter().enumerate() {
        if i > 0 {
            out.write_char(',')?;
        }
        write!(out, "{value}")?;
    }
    Ok(())
}

/// Writes `implicit=absent` (a build without an implicit-pose scene).
pub fn write_implicit_absent<W: Write>(out: &mut W) -> fmt::Result {
    writeln!(out, "implicit=absent")
}

/// Writes the last line: `result=pass` or `result=fail`.
pub fn write_result<W: Write>(out: &mut W, pass: bool) -> fmt::Result {
    writeln!(out, "result={}", if pass { "pass" } else { "fail" })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame_loop::{FrameError, FrameTiming};
    use crate::vipe::VipeReport;
    use orbpose_core::model::pipeline::{PipelineError, PoseEstimate};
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
    fn frame_lines() -> Result<(), fmt::Error> {
        let estimate = PoseEstimate {
            pose: Pose { translation: [0.1, -0.25, 3.0], euler: Euler { rx: -0.0, ry: 1.0e-7, rz: 1.234_567_9 } },
            confidence: 0.5,
        };
        let report =
            VipeReport { fused_crc: 0x1234, xy: [-128, 7], z: 0, logits_crc: 0xDEAD_BEEF, pmf_crc: 0xF, estimate };
        let timing = FrameTiming { weights_check: 1, capture: 2, decode: 3, fusion: 4, pose: 5 };
        let result = FrameResult { frame: 3, outcome: Ok(report), inputs_crc: Some([1, 2]), timing };
        let mut text = String::new();
        write_frame(&mut text, &result, true)?;
        assert_eq!(
            text,
            "frame.3=pose fused_crc=0x00001234 xy=-128,7 z=0 logits_crc=0xdeadbeef pmf_crc=0x0000000f \
             pose=0.1,-0.25,3,-0,0.0000001,1.2345679 confidence=0.5\n\
             frame.3.expected=yes instructions=1,2,3,4,5\n"
        );
        let failed = FrameResult {
            outcome: Err(FrameError::Pipeline(PipelineError::Orientation(OrientationError::NoMeanDirection))),
            ..result
        };
        let mut text = String::new();
        write_frame(&mut text, &failed, false)?;
        assert!(text.starts_with("frame.3=error pipeline: orientation: "), "{text}");
        assert!(text.ends_with("frame.3.expected=no instructions=1,2,3,4,5\n"), "{text}");
        let mut text = String::new();
        write_vipe_absent(&mut text)?;
        assert_eq!(text, "vipe=absent\n");
        Ok(())
    }
}
