//! The board's side of the space link: a CCSDS telemetry packet for every
//! frame, telecommands decoded and obeyed.
//!
//! [`Link::pose_report`] turns a [`FrameResult`] into a PUS-C pose report
//! (frame, mode, [`StatusFlags`], fixed-point pose, confidence, the cost of
//! each stage); in diagnostic mode, or when a telecommand asks,
//! [`Link::diagnostics`] adds the frame's CRCs and raw heads.
//! [`Link::handle`] decodes a telecommand with the core's total decoder:
//! set the mode, request the diagnostics of the last frame, verify the
//! weights' CRCs (answered by a weights-check report with both CRCs of
//! every blob). A telecommand that does not decode is refused with its
//! error and changes nothing. [`write_packet`] prints a packet as one
//! `tm=<hex>` line, which `orbpose tm decode --hex` reads on the ground.

use core::fmt::{self, Write};
use core::num::NonZeroU32;

use orbpose_core::camera::{CaptureError, DmaFault};
use orbpose_core::model::blob_crcs;
use orbpose_core::telemetry::{
    self, BlobCheck, DecodeError, DiagnosticsTelemetry, FixedPose, Mode, OnboardTime, PoseTelemetry, SequenceCounter,
    StageCycles, StatusFlags, Telecommand, Telemetry, TelemetryPacket, TmHeader, WeightsCheckTelemetry,
    quantize_confidence,
};

use crate::frame_loop::{Blobs, FrameError, FrameResult};

/// Ticks of the boards' clock per second: instructions under QEMU's
/// `-icount shift=0`, where one instruction is one nanosecond of virtual
/// time.
pub const TICKS_PER_SECOND: NonZeroU32 = NonZeroU32::MIN.saturating_add(999_999_999);

/// The status flags of a frame's outcome.
#[must_use]
pub fn status_flags(outcome: &Result<crate::vipe::VipeReport, FrameError>) -> StatusFlags {
    let capture = |e: &CaptureError, visible: bool| match (e, visible) {
        (CaptureError::Truncated { .. }, true) => StatusFlags::VISIBLE_TRUNCATED,
        (CaptureError::Truncated { .. }, false) => StatusFlags::INFRARED_TRUNCATED,
        (CaptureError::Timeout { .. }, true) => StatusFlags::VISIBLE_DMA_STALL,
        (CaptureError::Timeout { .. }, false) => StatusFlags::INFRARED_DMA_STALL,
        (CaptureError::Overrun { .. } | CaptureError::Fault(DmaFault::FifoOverrun), true) => {
            StatusFlags::VISIBLE_OVERRUN
        }
        (CaptureError::Overrun { .. } | CaptureError::Fault(DmaFault::FifoOverrun), false) => {
            StatusFlags::INFRARED_OVERRUN
        }
        (_, true) => StatusFlags::VISIBLE_FAULT,
        (_, false) => StatusFlags::INFRARED_FAULT,
    };
    match outcome {
        Ok(_) => StatusFlags::OK,
        Err(FrameError::Visible(e)) => capture(e, true),
        Err(FrameError::Infrared(e)) => capture(e, false),
        Err(FrameError::Vospi(e)) => StatusFlags::from_vospi_error(*e),
        Err(FrameError::IrIncomplete) => StatusFlags::VOSPI_SEQUENCE,
        Err(FrameError::WeightsCorrupt(_)) => StatusFlags::WEIGHTS_CRC_MISMATCH,
        Err(_) => StatusFlags::PIPELINE_ERROR,
    }
}

fn cycles(result: &FrameResult) -> StageCycles {
    let t = result.timing;
    StageCycles { capture: t.capture, decode: t.decode, fusion: t.fusion, pose: t.pose }
}

/// What a telecommand made the board do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Response {
    /// The mode is now this.
    ModeSet(Mode),
    /// Send this report.
    Report(Telemetry),
    /// Diagnostics were asked for but no frame has been seen yet.
    NoFrameYet,
}

/// The link's state: sequence count, mode, the last frame's diagnostics.
#[derive(Debug, Clone)]
pub struct Link {
    sequence: SequenceCounter,
    mode: Mode,
    last: Option<DiagnosticsTelemetry>,
}

impl Default for Link {
    fn default() -> Self {
        Self::new(Mode::Estimate)
    }
}

impl Link {
    /// A link starting in `mode`.
    #[must_use]
    pub const fn new(mode: Mode) -> Self {
        Self { sequence: SequenceCounter::new(), mode, last: None }
    }

    /// The mode.
    #[must_use]
    pub const fn mode(&self) -> Mode {
        self.mode
    }

    /// A packet of `telemetry` at `ticks`, with the next sequence count.
    pub fn packet(&mut self, telemetry: Telemetry, ticks: u64) -> TelemetryPacket {
        let header = TmHeader {
            sequence_count: self.sequence.next_count(),
            time: OnboardTime::from_ticks(ticks, TICKS_PER_SECOND),
        };
        TelemetryPacket { header, telemetry }
    }

    /// The pose report of a frame (also kept for a later diagnostics
    /// request).
    pub fn pose_report(&mut self, result: &FrameResult) -> Telemetry {
        let (pose, confidence) = match &result.outcome {
            Ok(r) => (FixedPose::from_pose(&r.estimate.pose), quantize_confidence(r.estimate.confidence)),
            Err(_) => (FixedPose::default(), 0),
        };
        self.last = Some(self.diagnostics_of(result));
        Telemetry::Pose(PoseTelemetry {
            frame: result.frame,
            mode: self.mode,
            flags: status_flags(&result.outcome),
            pose,
            confidence,
            cycles: cycles(result),
        })
    }

    fn diagnostics_of(&self, result: &FrameResult) -> DiagnosticsTelemetry {
        let [visible_crc32, infrared_crc32] = result.inputs_crc.unwrap_or_default();
        let (fused, logits, pmf, xy, z) = match &result.outcome {
            Ok(r) => (r.fused_crc, r.logits_crc, r.pmf_crc, r.xy, r.z),
            Err(_) => (0, 0, 0, [0, 0], 0),
        };
        DiagnosticsTelemetry {
            frame: result.frame,
            visible_crc32,
            infrared_crc32,
            fused_crc32: fused,
            logits_crc32: logits,
            pmf_crc32: pmf,
            raw_xy: xy,
            raw_z: z,
            cycles: cycles(result),
        }
    }

    /// The diagnostics report of the frame just seen, in diagnostic mode.
    #[must_use]
    pub fn diagnostics(&self) -> Option<Telemetry> {
        (self.mode == Mode::Diagnostic).then_some(self.last.map(Telemetry::Diagnostics)).flatten()
    }

    /// Decodes and obeys one telecommand.
    ///
    /// # Errors
    /// The decoder's [`DecodeError`]: nothing was done.
    pub fn handle(&mut self, bytes: &[u8], blobs: Blobs<'_>) -> Result<Response, DecodeError> {
        let tc = telemetry::decode_telecommand(bytes)?;
        Ok(match tc.command {
            Telecommand::SetMode(mode) => {
                self.mode = mode;
                Response::ModeSet(mode)
            }
            // The board keeps the latest frame's diagnostics only; the
            // report says which frame it describes.
            Telecommand::RequestDiagnostics { .. } => {
                self.last.map_or(Response::NoFrameYet, |d| Response::Report(Telemetry::Diagnostics(d)))
            }
            Telecommand::VerifyWeightsCrc => Response::Report(Telemetry::WeightsCheck(weights_check(blobs))),
        })
    }
}

/// Both CRCs of both blobs (a blob whose header no longer checks gets a
/// computed CRC of 0, which cannot pass).
#[must_use]
pub fn weights_check(blobs: Blobs<'_>) -> WeightsCheckTelemetry {
    let check = |blob: u8, bytes: &[u8]| {
        let [expected_crc32, computed_crc32] = blob_crcs(bytes).unwrap_or([u32::MAX, 0]);
        BlobCheck { blob, expected_crc32, computed_crc32 }
    };
    let checks = [check(0, blobs.fusion), check(1, blobs.pose)];
    // Two checks are within MAX_BLOBS, so `new` returns `Some`.
    WeightsCheckTelemetry::new(&checks).unwrap_or_default()
}

/// Prints `packet` as one `tm=<lower-case hex>` line.
pub fn write_packet<W: Write>(out: &mut W, packet: &TelemetryPacket) -> fmt::Result {
    let mut bytes = [0u8; telemetry::MAX_TELEMETRY_LEN];
    let Ok(n) = telemetry::encode_telemetry(packet, &mut bytes) else {
        return writeln!(out, "error=telemetry: packet does not fit");
    };
    out.write_str("tm=")?;
    for b in bytes.iter().take(n) {
        write!(out, "{b:02x}")?;
    }
    out.write_char('\n')
}
