//! The flight program the QEMU boards run: the [`frame_loop`](crate::frame_loop) over the
//! simulated DMA peripheral, fed the fixture's frames on a fixed script
//! that includes every fault the link can have, with the shipped weights.
//!
//! [`SCRIPT`] says, frame by frame, which scene the cameras see and what
//! goes wrong: a visible frame killed mid-transfer, an IR packet corrupted
//! on the wire, a visible DMA that stalls, an IR bus fault. Each faulty
//! frame must fail with its documented [`FrameError`] and the frame after
//! it must succeed: [`run`] checks both and prints one line per frame
//! ([`report::write_frame`]). The host tests run this same function on the
//! same bytes and compare the lines with the boards' — bit for bit.

use core::fmt::Write;

use orbpose_core::camera::sim::{Injection, Scheduled, SimulatedDma};
use orbpose_core::camera::{Capture, CaptureError, DmaBuffer, DmaFault};
use orbpose_core::model::ModelError;
use orbpose_core::model::pipeline::Vipe;
use orbpose_core::telemetry::{
    self, AckFlags, LAST_FRAME, MAX_TELECOMMAND_LEN, Mode, SequenceCount, TcHeader, Telecommand, TelecommandPacket,
};
use orbpose_core::vospi::{self, Reassembler, VospiError};

use crate::downlink::{self, Link, Response};
use crate::frame_loop::{
    Blobs, FrameError, FrameLoop, FrameResult, LoopBuffers, LoopConfig, SEGMENT_BUFFER_LEN, SEGMENT_LEN,
    VISIBLE_FRAME_LEN,
};
use crate::implicit::{self, LayerCounts};
use crate::report;
use crate::static_buffer::StaticBuffer;
use crate::vipe::{self, INFRARED_LEN};

/// What a scripted frame must produce.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    /// A pose.
    Pose,
    /// [`CaptureError::Truncated`] on the visible link.
    VisibleTruncated,
    /// [`VospiError::Crc`]: a corrupted IR packet.
    VospiCrc,
    /// [`CaptureError::Timeout`] on the visible link (a stalled DMA).
    VisibleTimeout,
    /// [`DmaFault::Transfer`] on the IR link.
    InfraredFault,
}

impl Expect {
    /// Whether `outcome` is what was expected.
    #[must_use]
    pub fn matches(self, outcome: &Result<vipe::VipeReport, FrameError>) -> bool {
        matches!(
            (self, outcome),
            (Self::Pose, Ok(_))
                | (Self::VisibleTruncated, Err(FrameError::Visible(CaptureError::Truncated { .. })))
                | (Self::VospiCrc, Err(FrameError::Vospi(VospiError::Crc)))
                | (Self::VisibleTimeout, Err(FrameError::Visible(CaptureError::Timeout { .. })))
                | (Self::InfraredFault, Err(FrameError::Infrared(CaptureError::Fault(DmaFault::Transfer))))
        )
    }
}

/// One frame of the script.
#[derive(Debug, Clone, Copy)]
pub struct ScriptedFrame {
    /// Scene (modulo the fixture's scenes).
    pub scene: usize,
    /// What happens to the visible frame.
    pub visible: Injection,
    /// What happens to one IR segment: `(segment index, injection)`.
    pub infrared: (usize, Injection),
    /// The outcome it must have.
    pub expect: Expect,
}

const fn frame(scene: usize, visible: Injection, infrared: (usize, Injection), expect: Expect) -> ScriptedFrame {
    ScriptedFrame { scene, visible, infrared, expect }
}

/// The script: faults between good frames, each good frame after a fault
/// proving the loop carried on.
pub const SCRIPT: [ScriptedFrame; 7] = [
    frame(0, Injection::None, (0, Injection::None), Expect::Pose),
    frame(1, Injection::KillAfter(VISIBLE_FRAME_LEN / 2), (0, Injection::None), Expect::VisibleTruncated),
    frame(1, Injection::None, (0, Injection::None), Expect::Pose),
    frame(
        0,
        Injection::None,
        (1, Injection::Corrupt { offset: 5 * vospi::PACKET_LEN + 41, xor: 0x10 }),
        Expect::VospiCrc,
    ),
    frame(0, Injection::StallAfter(20_000), (0, Injection::None), Expect::VisibleTimeout),
    frame(1, Injection::None, (2, Injection::FaultAfter(4_000)), Expect::InfraredFault),
    frame(0, Injection::None, (0, Injection::None), Expect::Pose),
];

/// What the ground sends before a frame.
#[derive(Debug, Clone, Copy)]
pub enum Uplink {
    /// A telecommand as encoded on the ground.
    Command(Telecommand),
    /// A telecommand with one bit flipped on the way up (the board must
    /// refuse it).
    Corrupted(Telecommand),
}

/// The telecommands of the script, by the frame they arrive before:
/// diagnostics of the last frame, a weights check, a corrupted mode change
/// that must change nothing, then diagnostic mode for the last frames.
pub const UPLINK: [(u32, Uplink); 4] = [
    (2, Uplink::Command(Telecommand::RequestDiagnostics { frame: LAST_FRAME })),
    (3, Uplink::Command(Telecommand::VerifyWeightsCrc)),
    (4, Uplink::Corrupted(Telecommand::SetMode(Mode::Standby))),
    (5, Uplink::Command(Telecommand::SetMode(Mode::Diagnostic))),
];

/// Encodes `uplink` as the ground would (flipping one bit for
/// [`Uplink::Corrupted`]) into `out`; the packet's length.
fn uplink_bytes(uplink: Uplink, sequence: u16, out: &mut [u8; MAX_TELECOMMAND_LEN]) -> usize {
    let (command, corrupt) = match uplink {
        Uplink::Command(c) => (c, false),
        Uplink::Corrupted(c) => (c, true),
    };
    let header =
        TcHeader { sequence_count: SequenceCount::wrapping(sequence), source_id: 0x0101, ack: AckFlags::default() };
    let n = telemetry::encode_telecommand(&TelecommandPacket { header, command }, out).unwrap_or(0);
    if corrupt && let Some(b) = out.get_mut(n / 2) {
        *b ^= 0x08;
    }
    n
}

/// Bytes the simulated DMA moves a poll: visible, IR.
pub const CHUNKS: (usize, usize) = (4096, 1640);
/// Polls of idle before each frame start: visible, IR.
pub const IDLE_POLLS: (u32, u32) = (4, 1);
/// Frames between the periodic weights checks in the script.
pub const CHECK_EVERY: u32 = 3;
/// Capture timeout: instructions (ticks) without progress.
pub const TIMEOUT: u32 = 2_000_000;

/// The flight program's buffers.
#[derive(Debug)]
pub struct FlightBuffers<'a> {
    /// Visible ping-pong DMA buffers.
    pub visible_dma: [&'a mut DmaBuffer<VISIBLE_FRAME_LEN>; 2],
    /// IR ping-pong DMA buffers.
    pub infrared_dma: [&'a mut DmaBuffer<SEGMENT_BUFFER_LEN>; 2],
    /// Everything else.
    pub loop_buffers: LoopBuffers<'a>,
}

static VISIBLE_DMA: StaticBuffer<DmaBuffer<VISIBLE_FRAME_LEN>, 2> =
    StaticBuffer::new([DmaBuffer::new(), DmaBuffer::new()]);
static INFRARED_DMA: StaticBuffer<DmaBuffer<SEGMENT_BUFFER_LEN>, 2> =
    StaticBuffer::new([DmaBuffer::new(), DmaBuffer::new()]);
static GRID_INFRARED: StaticBuffer<u8, INFRARED_LEN> = StaticBuffer::new([0; INFRARED_LEN]);
static REASSEMBLER: StaticBuffer<Reassembler, 1> = StaticBuffer::new([Reassembler::new(false)]);

/// The buffers as statics: `Some` the first time, `None` after.
pub fn take_static_buffers() -> Option<FlightBuffers<'static>> {
    let vipe::VipeBuffers { arena, fused_value, fused_rgb, orientation } = vipe::take_static_buffers()?;
    let [v0, v1] = VISIBLE_DMA.take()?;
    let [i0, i1] = INFRARED_DMA.take()?;
    let [reassembler] = REASSEMBLER.take()?;
    Some(FlightBuffers {
        visible_dma: [v0, v1],
        infrared_dma: [i0, i1],
        loop_buffers: LoopBuffers {
            arena,
            infrared: GRID_INFRARED.take()?,
            fused_value,
            fused_rgb,
            orientation,
            reassembler,
        },
    })
}

/// The frames of the fixture: visible frames and IR segments back to back.
#[derive(Debug, Clone, Copy)]
pub struct Scenes<'a> {
    /// Whole RGB565 visible frames.
    pub visible: &'a [u8],
    /// Whole IR frames, four VoSPI segments each.
    pub infrared: &'a [u8],
}

impl<'a> Scenes<'a> {
    fn count(&self) -> usize {
        (self.visible.len() / VISIBLE_FRAME_LEN).min(self.infrared.len() / (4 * SEGMENT_LEN))
    }

    fn visible_frame(&self, k: usize) -> &'a [u8] {
        self.visible.get(k * VISIBLE_FRAME_LEN..(k + 1) * VISIBLE_FRAME_LEN).unwrap_or(&[])
    }

    fn segment(&self, k: usize, s: usize) -> &'a [u8] {
        let start = (4 * k + s) * SEGMENT_LEN;
        self.infrared.get(start..start + SEGMENT_LEN).unwrap_or(&[])
    }
}

/// Prints an error line; the run failed.
fn fail<W: Write>(out: &mut W, message: core::fmt::Arguments<'_>) -> bool {
    let _ = writeln!(out, "error=flight: {message}");
    false
}

/// The shipped blobs.
#[must_use]
pub fn shipped_blobs() -> Option<Blobs<'static>> {
    Some(Blobs {
        fusion: orbpose_weights::find("vipe-fusion.blob")?.bytes,
        pose: orbpose_weights::find("vipe-pose.blob")?.bytes,
    })
}

/// Each VIPE network once more, layer by layer, on the arena as validation
/// left it (an int8 layer's instructions hardly depend on its data; the
/// frames' stage counts are the flight's own): `(fusion, pose)`, the
/// fusion's empty without one. Not inlined, so that the executor's frames
/// do not join [`run`]'s for the whole flight (inlined, they raised the
/// stack's high-water by 4.4 KB on the M7 and 8.3 KB on RV32).
#[inline(never)]
fn profile(
    vipe: &Vipe<'_>,
    arena: &mut [i8],
    now: &mut impl FnMut() -> u64,
) -> Result<(LayerCounts, LayerCounts), ModelError> {
    let fusion = match vipe.fusion_model() {
        Some(fusion) => implicit::run_counted(fusion, arena, now(), now, |_, _| {})?,
        None => LayerCounts::default(),
    };
    Ok((fusion, implicit::run_counted(vipe.pose_model(), arena, now(), now, |_, _| {})?))
}

/// Runs [`SCRIPT`] over `scenes` with `blobs`, printing the validation
/// cost, one line per frame and a summary to `out`. Returns whether every
/// frame had its expected outcome and everything was printed.
pub fn run<W: Write>(
    out: &mut W,
    scenes: Scenes<'_>,
    blobs: Blobs<'_>,
    buffers: FlightBuffers<'_>,
    mut now: impl FnMut() -> u64,
) -> bool {
    let n = scenes.count();
    if n == 0 {
        return fail(out, format_args!("no scenes"));
    }
    let FlightBuffers { visible_dma, infrared_dma, mut loop_buffers } = buffers;
    let mut visible_schedule: [Scheduled<'_>; SCRIPT.len()] = [(&[], Injection::None); SCRIPT.len()];
    let mut infrared_schedule: [Scheduled<'_>; 4 * SCRIPT.len()] = [(&[], Injection::None); 4 * SCRIPT.len()];
    for (i, f) in SCRIPT.iter().enumerate() {
        let k = f.scene % n;
        if let Some(v) = visible_schedule.get_mut(i) {
            *v = (scenes.visible_frame(k), f.visible);
        }
        for s in 0..4 {
            let injection = if f.infrared.0 == s { f.infrared.1 } else { Injection::None };
            if let Some(e) = infrared_schedule.get_mut(4 * i + s) {
                *e = (scenes.segment(k, s), injection);
            }
        }
    }
    let start = now();
    let vipe = blobs.validate(&mut loop_buffers.arena[..]);
    let validated = now();
    let vipe = match vipe {
        Ok(v) => v,
        Err(e) => return fail(out, format_args!("weights refused: {e}")),
    };
    let (fusion_layers, pose_layers) = match profile(&vipe, &mut loop_buffers.arena[..], &mut now) {
        Ok(layers) => layers,
        Err(e) => return fail(out, format_args!("layer profile: {e}")),
    };
    let config = match LoopConfig::boresighted() {
        // A weights check before every third frame, so the script shows it.
        Ok(c) => LoopConfig { check_every: CHECK_EVERY, ..c },
        Err(e) => return fail(out, format_args!("{e}")),
    };
    let [v0, v1] = visible_dma;
    let [i0, i1] = infrared_dma;
    let visible = Capture::new(
        SimulatedDma::new(&visible_schedule, CHUNKS.0, IDLE_POLLS.0),
        [v0, v1],
        VISIBLE_FRAME_LEN,
        TIMEOUT,
    );
    let infrared =
        Capture::new(SimulatedDma::new(&infrared_schedule, CHUNKS.1, IDLE_POLLS.1), [i0, i1], SEGMENT_LEN, TIMEOUT);
    let (Ok(visible), Ok(infrared)) = (visible, infrared) else {
        return fail(out, format_args!("capture configuration"));
    };
    let mut printed = writeln!(out, "flight.validate_instructions={}", validated.saturating_sub(start))
        .and(report::write_layers(out, "vipe.fusion_layers", &fusion_layers))
        .and(report::write_layers(out, "vipe.pose_layers", &pose_layers));
    let mut frame_loop = FrameLoop::new(visible, infrared, config, blobs, vipe);
    let mut link = Link::new(Mode::Estimate);
    let mut pass = true;
    let mut poses = 0u32;
    for (i, scripted) in (0u32..).zip(&SCRIPT) {
        for (k, &(_, uplink)) in (0u16..).zip(UPLINK.iter()).filter(|(_, (before, _))| *before == i) {
            let mut bytes = [0u8; MAX_TELECOMMAND_LEN];
            let n = uplink_bytes(uplink, k, &mut bytes);
            let response = link.handle(bytes.get(..n).unwrap_or(&[]), blobs);
            pass &= matches!((uplink, &response), (Uplink::Command(_), Ok(_)) | (Uplink::Corrupted(_), Err(_)));
            printed = printed.and(match response {
                Ok(Response::ModeSet(mode)) => writeln!(out, "tc.{i}=mode {}", mode.name()),
                Ok(Response::NoFrameYet) => writeln!(out, "tc.{i}=diagnostics: no frame yet"),
                Ok(Response::Report(telemetry)) => {
                    let packet = link.packet(telemetry, now());
                    writeln!(out, "tc.{i}=report").and(downlink::write_packet(out, &packet))
                }
                Err(e) => writeln!(out, "tc.{i}=refused {e}"),
            });
        }
        let result: FrameResult = frame_loop.step(&mut loop_buffers, &mut now);
        let ok = scripted.expect.matches(&result.outcome);
        pass &= ok;
        poses += u32::from(result.outcome.is_ok());
        printed = printed.and(report::write_frame(out, &result, ok));
        let pose = link.pose_report(&result);
        if link.mode() != Mode::Standby {
            let packet = link.packet(pose, now());
            printed = printed.and(downlink::write_packet(out, &packet));
        }
        if let Some(diagnostics) = link.diagnostics() {
            let packet = link.packet(diagnostics, now());
            printed = printed.and(downlink::write_packet(out, &packet));
        }
    }
    let v = frame_loop.visible().stats();
    let i = frame_loop.infrared().stats();
    printed = printed.and(writeln!(
        out,
        "flight.frames={} poses={poses} visible.truncated={} visible.timeouts={} infrared.faults={} expected={}",
        SCRIPT.len(),
        v.truncated,
        v.timeouts,
        i.faults,
        if pass { "yes" } else { "no" }
    ));
    pass && printed.is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame_loop::testing::{Held, scene};
    use orbpose_core::telemetry::{StatusFlags, Telemetry, TelemetryPacket};
    use std::boxed::Box;
    use std::string::String;
    use std::vec::Vec;

    #[test]
    fn the_script_runs_every_fault_and_recovers() {
        let (mut visible, mut infrared) = (Vec::new(), Vec::new());
        for k in [0, 9] {
            let (v, segments) = scene(k);
            visible.extend(v);
            infrared.extend(segments.concat());
        }
        let mut held = Held::new();
        let (mut v0, mut v1) = (Box::new(DmaBuffer::new()), Box::new(DmaBuffer::new()));
        let (mut i0, mut i1) = (Box::new(DmaBuffer::new()), Box::new(DmaBuffer::new()));
        let buffers = FlightBuffers {
            visible_dma: [&mut *v0, &mut *v1],
            infrared_dma: [&mut *i0, &mut *i1],
            loop_buffers: held.buffers(),
        };
        let mut text = String::new();
        let mut t = 0u64;
        let scenes = Scenes { visible: &visible, infrared: &infrared };
        let pass = run(&mut text, scenes, shipped_blobs().unwrap(), buffers, || {
            t += 1;
            t
        });
        assert!(pass, "{text}");
        let lines: Vec<&str> = text.lines().filter(|l| l.starts_with("frame.") && !l.contains(".expected=")).collect();
        assert!(text.starts_with("flight.validate_instructions="), "{text}");
        assert!(lines[0].starts_with("frame.0=pose fused_crc=0x"), "{text}");
        assert_eq!(lines[1], "frame.1=error visible: frame truncated after 32000 bytes", "{text}");
        assert!(lines[2].starts_with("frame.2=pose"), "{text}");
        assert_eq!(lines[3], "frame.3=error infrared: VoSPI packet CRC mismatch", "{text}");
        assert_eq!(lines[4], "frame.4=error visible: capture timeout: DMA stalled after 20000 bytes", "{text}");
        assert_eq!(lines[5], "frame.5=error infrared: DMA transfer error", "{text}");
        // Frame 6 sees frame 0's scene again: the same bytes out.
        assert_eq!(lines[6].replacen("frame.6", "frame.0", 1), lines[0], "{text}");
        assert_ne!(lines[2].replacen("frame.2", "frame.0", 1), lines[0], "two scenes, one pose: {text}");
        assert!(!text.contains("expected=no"), "{text}");
        let tc: Vec<&str> = text.lines().filter(|l| l.starts_with("tc.")).collect();
        assert_eq!(tc[0], "tc.2=report");
        assert_eq!(tc[1], "tc.3=report");
        assert!(tc[2].starts_with("tc.4=refused "), "{text}");
        assert_eq!(tc[3], "tc.5=mode diagnostic");
        // The downlink: every packet decodes, sequence counts run 0, 1, ...
        let packets: Vec<TelemetryPacket> = text
            .lines()
            .filter_map(|l| l.strip_prefix("tm="))
            .map(|hex| {
                let bytes: Vec<u8> =
                    (0..hex.len()).step_by(2).map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap()).collect();
                let (packet, n) = telemetry::decode_telemetry(&bytes).unwrap();
                assert_eq!(n, bytes.len());
                packet
            })
            .collect();
        assert_eq!(packets.len(), 7 + 2 + 2, "{text}");
        for (k, p) in packets.iter().enumerate() {
            assert_eq!(usize::from(p.header.sequence_count.value()), k);
        }
        let flags: Vec<StatusFlags> = packets
            .iter()
            .filter_map(|p| match p.telemetry {
                Telemetry::Pose(pose) => Some(pose.flags),
                _ => None,
            })
            .collect();
        assert_eq!(
            flags,
            [
                StatusFlags::OK,
                StatusFlags::VISIBLE_TRUNCATED,
                StatusFlags::OK,
                StatusFlags::VOSPI_CRC,
                StatusFlags::VISIBLE_DMA_STALL,
                StatusFlags::INFRARED_FAULT,
                StatusFlags::OK
            ]
        );
        let Some(Telemetry::WeightsCheck(check)) =
            packets.iter().map(|p| p.telemetry).find(|t| matches!(t, Telemetry::WeightsCheck(_)))
        else {
            panic!("no weights check report: {text}")
        };
        let blobs = shipped_blobs().unwrap();
        for (c, blob) in check.checks().iter().zip([blobs.fusion, blobs.pose]) {
            let stored = u32::from_le_bytes(blob[blob.len() - 4..].try_into().unwrap());
            assert!(c.passed() && c.expected_crc32 == stored, "{c:?}");
        }
        let diagnostics: Vec<u32> = packets
            .iter()
            .filter_map(|p| match p.telemetry {
                Telemetry::Diagnostics(d) => Some(d.frame),
                _ => None,
            })
            .collect();
        // Asked for after frame 1 (which failed), then every frame in
        // diagnostic mode.
        assert_eq!(diagnostics, [1, 5, 6]);
        assert!(
            text.contains(
                "flight.frames=7 poses=3 visible.truncated=1 visible.timeouts=1 infrared.faults=1 expected=yes"
            )
        );
    }
}
