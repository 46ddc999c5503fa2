//! The frame loop every board runs: capture a visible frame and an IR frame
//! over DMA, decode and register both to the network grid, check the
//! weights, run the VIPE pipeline, report.
//!
//! ## One frame, in order
//!
//! 0. Between frames, when due, the weights check (3. below).
//! 1. **Visible**: one DMA transfer of a [`VISIBLE_WIDTH`]×[`VISIBLE_HEIGHT`]
//!    RGB565 frame ([`Capture`] over the board's [`FrameDma`]: DCMI on the
//!    STM32H7, the simulated peripheral under QEMU), decoded to RGB888 into
//!    the free arena (the networks have not run yet, so their arena is
//!    scratch) and registered to the grid by the calibrated
//!    [`RegistrationMap`].
//! 2. **Infrared**: [`vospi::SEGMENTS`] transfers of one VoSPI segment each
//!    (a Lepton 3.5 raises VSYNC once a segment), every packet pushed to the
//!    [`Reassembler`]; the 160×120 14-bit frame goes through the core's AGC
//!    to 8 bits and is registered to the grid. The IR segments of a frame
//!    are read even when the visible capture failed, so the two streams stay
//!    paired frame by frame.
//! 3. **Weights**: every [`LoopConfig::check_every`] frames (and on the
//!    first) both blobs' CRCs are checked again ([`verify_blob`]); after a
//!    mismatch the loop refuses to run the networks for the rest of the boot
//!    and says so in every frame's result.
//! 4. **Pipeline**: [`Vipe::estimate`] on the registered pair, condensed by
//!    [`vipe::report`].
//!
//! Any failure is that frame's [`FrameError`]; the loop goes on with the
//! next frame. Nothing allocates, every wait is bounded by the capture
//! timeout, and the same code runs on the host in the tests, which is how
//! they prove a board computes the host's bytes.

use core::fmt;

use orbpose_core::camera::{Capture, CaptureError, FrameDma};
use orbpose_core::frame::{self, ByteOrder};
use orbpose_core::ir::{self, IrError};
use orbpose_core::model::bytes::as_u8_mut;
use orbpose_core::model::pipeline::{PipelineError, PoseScaling, Vipe, Workspace};
use orbpose_core::model::vipe::{FUSION, POSE};
use orbpose_core::model::{BlobIntegrity, ModelError, verify_blob};
use orbpose_core::register::{self, RegisterError, RegistrationMap};
use orbpose_core::vospi::{self, Progress, Reassembler, VospiError};

use crate::vipe::{self, ARENA_LEN, CRC32, INFRARED_LEN, ORIENTATION_LEN, PIXELS, VISIBLE_LEN, VipeReport};

/// Width of the visible sensor's output (the OV5640's scaler set to
/// 200×160: 1.25 times the grid, the grid's aspect ratio).
pub const VISIBLE_WIDTH: usize = 200;
/// Height of the visible sensor's output.
pub const VISIBLE_HEIGHT: usize = 160;
/// Bytes of one RGB565 visible frame (a whole number of cache lines).
pub const VISIBLE_FRAME_LEN: usize = VISIBLE_WIDTH * VISIBLE_HEIGHT * 2;
/// Bytes of one VoSPI segment: 60 packets of 164 bytes.
pub const SEGMENT_LEN: usize = vospi::VIDEO_PACKETS as usize * vospi::PACKET_LEN;
/// A segment's DMA buffer: [`SEGMENT_LEN`] rounded up to whole cache lines.
pub const SEGMENT_BUFFER_LEN: usize = SEGMENT_LEN.div_ceil(32) * 32;
/// Pixels of the Lepton frame.
pub const IR_PIXELS: usize = vospi::WIDTH * vospi::HEIGHT;

const _: () = assert!(VISIBLE_FRAME_LEN.is_multiple_of(32));
// The decoded visible frame and the 8-bit IR frame fit the arena as scratch.
const _: () = assert!(3 * VISIBLE_WIDTH * VISIBLE_HEIGHT <= ARENA_LEN && IR_PIXELS <= ARENA_LEN);

/// How the loop runs.
#[derive(Debug, Clone, Copy)]
pub struct LoopConfig {
    /// Visible sensor pixels to grid.
    pub visible_map: RegistrationMap,
    /// IR pixels to grid.
    pub infrared_map: RegistrationMap,
    /// Byte order of the RGB565 words on the camera bus.
    pub rgb565_order: ByteOrder,
    /// Frames between weights checks (at least 1; the first frame checks).
    pub check_every: u32,
}

impl LoopConfig {
    /// Boresighted cameras, each image stretched onto the whole grid; a
    /// weights check every 8 frames.
    ///
    /// # Errors
    /// Never for the boards' sizes; a [`RegisterError`] would mean the
    /// constants above changed to sizes a map cannot take.
    pub fn boresighted() -> Result<Self, RegisterError> {
        Ok(Self {
            visible_map: RegistrationMap::stretch(VISIBLE_WIDTH, VISIBLE_HEIGHT)?,
            infrared_map: RegistrationMap::stretch(vospi::WIDTH, vospi::HEIGHT)?,
            rgb565_order: ByteOrder::BigEndian,
            check_every: 8,
        })
    }
}

/// Why a frame produced no pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FrameError {
    /// The visible frame was not captured.
    Visible(CaptureError),
    /// An IR segment was not captured.
    Infrared(CaptureError),
    /// The IR segments did not reassemble (bad CRC, lost packet, segment
    /// out of order).
    Vospi(VospiError),
    /// The IR segments were captured but held no whole frame.
    IrIncomplete,
    /// Decoding a frame failed (a length mismatch: a bug, never input).
    Decode,
    /// Registration failed.
    Register(RegisterError),
    /// The AGC failed.
    Ir(IrError),
    /// A weights blob no longer matches its CRCs: the networks are not run.
    WeightsCorrupt(ModelError),
    /// The pipeline failed.
    Pipeline(PipelineError),
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Visible(e) => write!(f, "visible: {e}"),
            Self::Infrared(e) => write!(f, "infrared: {e}"),
            Self::Vospi(e) => write!(f, "infrared: {e}"),
            Self::IrIncomplete => f.write_str("infrared: no whole frame in the segments"),
            Self::Decode => f.write_str("frame decode: wrong buffer length"),
            Self::Register(e) => write!(f, "registration: {e}"),
            Self::Ir(e) => write!(f, "ir agc: {e}"),
            Self::WeightsCorrupt(e) => write!(f, "weights corrupt, networks disabled: {e}"),
            Self::Pipeline(e) => write!(f, "pipeline: {e}"),
        }
    }
}

/// Instructions (or ticks) each phase of a frame took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameTiming {
    /// The weights check before the frame (0 on frames without one).
    pub weights_check: u64,
    /// Waiting for and receiving both frames over DMA.
    pub capture: u64,
    /// Decoding both frames and registering them to the grid.
    pub decode: u64,
    /// The fusion stage (HSV, fusion network, recombination).
    pub fusion: u64,
    /// The pose network and the orientation decode.
    pub pose: u64,
}

/// One frame's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameResult {
    /// Frame number since boot.
    pub frame: u32,
    /// The report, or why there is none.
    pub outcome: Result<VipeReport, FrameError>,
    /// CRC-32s of the registered visible and IR images the networks saw
    /// (`None` when the frame was not captured whole).
    pub inputs_crc: Option<[u32; 2]>,
    /// What it cost.
    pub timing: FrameTiming,
}

/// The buffers the loop works in besides the DMA buffers.
#[derive(Debug)]
pub struct LoopBuffers<'a> {
    /// The networks' arena, scratch for decoding before they run.
    pub arena: &'a mut [i8; ARENA_LEN],
    /// The registered IR image, 8-bit at the grid.
    pub infrared: &'a mut [u8; INFRARED_LEN],
    /// The fused V image.
    pub fused_value: &'a mut [u8; PIXELS],
    /// The registered visible image (RGB888 at the grid), which the
    /// pipeline turns into the fused image in place.
    pub fused_rgb: &'a mut [u8; VISIBLE_LEN],
    /// Scratch of the orientation decode.
    pub orientation: &'a mut [f32; ORIENTATION_LEN],
    /// The VoSPI reassembler (38 KB: keep it out of the stack).
    pub reassembler: &'a mut Reassembler,
}

/// The two blobs, as validated at boot, for the periodic checks.
#[derive(Debug, Clone, Copy)]
pub struct Blobs<'a> {
    /// The fusion network's blob.
    pub fusion: &'a [u8],
    /// The pose network's blob.
    pub pose: &'a [u8],
}

impl<'a> Blobs<'a> {
    /// Validates both blobs as the default VIPE pipeline ([`FUSION`] then
    /// [`POSE`], [`vipe::GRID`], [`PoseScaling::DEFAULT`]), using `arena`
    /// for the dry run: what every board does once at boot.
    ///
    /// # Errors
    /// The [`PipelineError`] of a blob that does not validate.
    pub fn validate(self, arena: &mut [i8]) -> Result<Vipe<'a>, PipelineError> {
        Vipe::new(Some((&FUSION, self.fusion)), (&POSE, self.pose), vipe::GRID, PoseScaling::DEFAULT, arena)
    }
}

/// Both blobs' CRCs, or the first mismatch.
fn check_blobs(blobs: Blobs<'_>) -> Result<[BlobIntegrity; 2], ModelError> {
    Ok([verify_blob(blobs.fusion)?, verify_blob(blobs.pose)?])
}

/// The loop's state across frames.
pub struct FrameLoop<'b, 'w, V: FrameDma, I: FrameDma, const VN: usize, const IN: usize> {
    visible: Capture<'b, V, VN>,
    infrared: Capture<'b, I, IN>,
    config: LoopConfig,
    blobs: Blobs<'w>,
    vipe: Vipe<'w>,
    frame: u32,
    weights: Result<[BlobIntegrity; 2], ModelError>,
}

impl<'b, 'w, V: FrameDma, I: FrameDma, const VN: usize, const IN: usize> FrameLoop<'b, 'w, V, I, VN, IN> {
    /// A loop over the two captures (visible frames of
    /// [`VISIBLE_FRAME_LEN`], IR segments of [`SEGMENT_LEN`]) for the
    /// validated pipeline `vipe` of `blobs`.
    #[must_use]
    pub fn new(
        visible: Capture<'b, V, VN>,
        infrared: Capture<'b, I, IN>,
        config: LoopConfig,
        blobs: Blobs<'w>,
        vipe: Vipe<'w>,
    ) -> Self {
        // The boot check.
        let weights = check_blobs(blobs);
        Self { visible, infrared, config, blobs, vipe, frame: 0, weights }
    }

    /// The visible capture (its statistics).
    #[must_use]
    pub fn visible(&self) -> &Capture<'b, V, VN> {
        &self.visible
    }

    /// The IR capture (its statistics).
    #[must_use]
    pub fn infrared(&self) -> &Capture<'b, I, IN> {
        &self.infrared
    }

    /// The last weights check: both blobs' CRCs, or the first mismatch.
    pub fn weights(&self) -> Result<[BlobIntegrity; 2], ModelError> {
        self.weights
    }

    /// Captures, checks and estimates one frame, reading `now` (a
    /// wrapping tick or instruction count) for the capture timeouts and the
    /// timing.
    pub fn step(&mut self, buffers: &mut LoopBuffers<'_>, mut now: impl FnMut() -> u64) -> FrameResult {
        let frame = self.frame;
        self.frame = self.frame.wrapping_add(1);
        // Between frames: the periodic weights check (a failed check is
        // final for this boot: the loop never re-enables the networks).
        let start = now();
        if frame > 0 && frame.is_multiple_of(self.config.check_every.max(1)) && self.weights.is_ok() {
            self.weights = check_blobs(self.blobs);
        }
        let checked_at = now();
        let mut timing = FrameTiming { weights_check: checked_at.saturating_sub(start), ..FrameTiming::default() };
        let captured = self.capture(buffers, &mut now, &mut timing);
        let inputs_crc =
            captured.is_ok().then(|| [CRC32.checksum(&buffers.fused_rgb[..]), CRC32.checksum(&buffers.infrared[..])]);
        let outcome = captured.and_then(|()| {
            self.weights.map_err(FrameError::WeightsCorrupt)?;
            let mut workspace = Workspace {
                arena: &mut buffers.arena[..],
                fused_value: &mut buffers.fused_value[..],
                fused_rgb: &mut buffers.fused_rgb[..],
                orientation: &mut buffers.orientation[..],
            };
            let (estimate, [fusion, pose]) = self
                .vipe
                .estimate_in_place_timed(&buffers.infrared[..], &mut workspace, &mut now)
                .map_err(FrameError::Pipeline)?;
            timing.fusion = fusion;
            timing.pose = pose;
            vipe::report(&self.vipe, &workspace, estimate).map_err(FrameError::Pipeline)
        });
        FrameResult { frame, outcome, inputs_crc, timing }
    }

    /// Both captures, decoded and registered into `buffers.fused_rgb` and
    /// `buffers.infrared`.
    fn capture(
        &mut self,
        buffers: &mut LoopBuffers<'_>,
        now: &mut impl FnMut() -> u64,
        timing: &mut FrameTiming,
    ) -> Result<(), FrameError> {
        let scratch = as_u8_mut(&mut buffers.arena[..]);
        let mut decode = 0u64;
        let started = now();
        // Capture timeouts count in the low 32 bits of the clock.
        let visible = match self.visible.next_frame(|| now() as u32) {
            Ok(frame) => {
                let t = now();
                let rgb = scratch.get_mut(..3 * VISIBLE_WIDTH * VISIBLE_HEIGHT).ok_or(FrameError::Decode)?;
                frame::rgb565_to_rgb888(frame.bytes(), self.config.rgb565_order, rgb)
                    .map_err(|_| FrameError::Decode)?;
                let registered = register::register_rgb(
                    &self.config.visible_map,
                    rgb,
                    VISIBLE_WIDTH,
                    VISIBLE_HEIGHT,
                    &mut buffers.fused_rgb[..],
                )
                .map_err(FrameError::Register);
                decode += now().saturating_sub(t);
                registered
            }
            Err(e) => Err(FrameError::Visible(e)),
        };
        // All the IR segments of this frame, whatever happened above.
        let mut infrared: Result<bool, FrameError> = Ok(false);
        for _ in 0..vospi::SEGMENTS {
            match self.infrared.next_frame(|| now() as u32) {
                Ok(segment) => {
                    for packet in segment.bytes().chunks_exact(vospi::PACKET_LEN) {
                        match buffers.reassembler.push(packet) {
                            Ok(Progress::Frame) => {
                                if infrared.is_ok() {
                                    infrared = Ok(true);
                                }
                            }
                            Ok(Progress::Pending) => {}
                            Err(e) => {
                                if infrared.is_ok() {
                                    infrared = Err(FrameError::Vospi(e));
                                }
                            }
                        }
                    }
                }
                Err(e) => {
                    // Packets were lost: the frame in progress cannot finish.
                    buffers.reassembler.reset();
                    if infrared.is_ok() {
                        infrared = Err(FrameError::Infrared(e));
                    }
                }
            }
        }
        let t = now();
        timing.capture = t.saturating_sub(started).saturating_sub(decode);
        let result = visible.and(infrared).and_then(|complete| {
            if !complete {
                return Err(FrameError::IrIncomplete);
            }
            let grey = scratch.get_mut(..IR_PIXELS).ok_or(FrameError::Decode)?;
            ir::agc_min_max(buffers.reassembler.frame(), grey).map_err(FrameError::Ir)?;
            register::register_grey(
                &self.config.infrared_map,
                grey,
                vospi::WIDTH,
                vospi::HEIGHT,
                &mut buffers.infrared[..],
            )
            .map_err(FrameError::Register)
        });
        timing.decode = decode + now().saturating_sub(t);
        result
    }
}

/// Test helpers shared with [`crate::flight`]'s tests.
#[cfg(test)]
pub(crate) mod testing {
    use super::*;
    use std::boxed::Box;
    use std::vec;
    use std::vec::Vec;

    /// Heap-held loop buffers.
    pub(crate) struct Held {
        pub(crate) arena: Box<[i8; ARENA_LEN]>,
        pub(crate) infrared: Box<[u8; INFRARED_LEN]>,
        pub(crate) fused_value: Box<[u8; PIXELS]>,
        pub(crate) fused_rgb: Box<[u8; VISIBLE_LEN]>,
        pub(crate) orientation: Box<[f32; ORIENTATION_LEN]>,
        pub(crate) reassembler: Box<Reassembler>,
    }

    impl Held {
        pub(crate) fn new() -> Self {
            Self {
                arena: Box::new([0; ARENA_LEN]),
                infrared: Box::new([0; INFRARED_LEN]),
                fused_value: Box::new([0; PIXELS]),
                fused_rgb: Box::new([0; VISIBLE_LEN]),
                orientation: Box::new([0.0; ORIENTATION_LEN]),
                reassembler: Box::new(Reassembler::new(false)),
            }
        }

        pub(crate) fn buffers(&mut self) -> LoopBuffers<'_> {
            LoopBuffers {
                arena: &mut self.arena,
                infrared: &mut self.infrared,
                fused_value: &mut self.fused_value,
                fused_rgb: &mut self.fused_rgb,
                orientation: &mut self.orientation,
                reassembler: &mut self.reassembler,
            }
        }
    }

    /// A visible frame (RGB565) and an IR frame (four VoSPI segments) of a
    /// bright disc on a dark background, shifted by `k`.
    pub(crate) fn scene(k: usize) -> (Vec<u8>, Vec<Vec<u8>>) {
        let mut rgb = vec![0u8; VISIBLE_WIDTH * VISIBLE_HEIGHT * 3];
        for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
            let (x, y) = ((i % VISIBLE_WIDTH) as i64, (i / VISIBLE_WIDTH) as i64);
            let (dx, dy) = (x - 90 - k as i64, y - 80);
            let lit = dx * dx + dy * dy < 40 * 40;
            px.copy_from_slice(&if lit { [200, 180, 150 + (x % 50) as u8] } else { [4, 4, 8] });
        }
        let mut visible = vec![0u8; VISIBLE_FRAME_LEN];
        frame::rgb888_to_rgb565(&rgb, ByteOrder::BigEndian, &mut visible).unwrap();
        let mut counts = Box::new([0u16; IR_PIXELS]);
        for (i, c) in counts.iter_mut().enumerate() {
            let (x, y) = ((i % vospi::WIDTH) as i64, (i / vospi::WIDTH) as i64);
            let (dx, dy) = (x - 72 - k as i64, y - 60);
            *c = if dx * dx + dy * dy < 30 * 30 { 9000 + (y as u16) * 10 } else { 7000 };
        }
        let segments = (1..=vospi::SEGMENTS)
            .map(|s| {
                let mut out = vec![0u8; SEGMENT_LEN];
                vospi::write_segment(&counts, s, &mut out).unwrap();
                out
            })
            .collect();
        (visible, segments)
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{Held, scene};
    use super::*;
    use orbpose_core::camera::sim::{Injection, Scheduled, SimulatedDma};
    use orbpose_core::camera::{DmaBuffer, DmaFault};
    use std::boxed::Box;
    use std::vec;
    use std::vec::Vec;

    fn tick() -> impl FnMut() -> u64 {
        let mut t = 0u64;
        move || {
            t += 1;
            t
        }
    }

    /// Runs `frames` frames of the scripted link with the shipped weights;
    /// `check_blobs` is what the weights check reads.
    fn run_script(
        visible: &[Scheduled<'_>],
        infrared: &[Scheduled<'_>],
        frames: usize,
        check_blobs: Blobs<'_>,
    ) -> Vec<Result<VipeReport, FrameError>> {
        let (fusion, pose) =
            (orbpose_weights::find("vipe-fusion.blob").unwrap(), orbpose_weights::find("vipe-pose.blob").unwrap());
        let mut held = Held::new();
        let vipe = Blobs { fusion: fusion.bytes, pose: pose.bytes }.validate(&mut held.arena[..]).unwrap();
        let (mut v0, mut v1) = (Box::new(DmaBuffer::<VISIBLE_FRAME_LEN>::new()), Box::new(DmaBuffer::new()));
        let (mut i0, mut i1) = (Box::new(DmaBuffer::<SEGMENT_BUFFER_LEN>::new()), Box::new(DmaBuffer::new()));
        let vis =
            Capture::new(SimulatedDma::new(visible, 4096, 3), [&mut *v0, &mut *v1], VISIBLE_FRAME_LEN, 5000).unwrap();
        let ir = Capture::new(SimulatedDma::new(infrared, 1640, 1), [&mut *i0, &mut *i1], SEGMENT_LEN, 5000).unwrap();
        let mut lp = FrameLoop::new(vis, ir, LoopConfig::boresighted().unwrap(), check_blobs, vipe);
        let mut clock = tick();
        (0..frames).map(|_| lp.step(&mut held.buffers(), &mut clock).outcome).collect()
    }

    fn shipped() -> Blobs<'static> {
        Blobs {
            fusion: orbpose_weights::find("vipe-fusion.blob").unwrap().bytes,
            pose: orbpose_weights::find("vipe-pose.blob").unwrap().bytes,
        }
    }

    #[test]
    fn injected_faults_cost_their_frame_only() {
        let (vis, ir) = scene(0);
        let seg = |s: usize| &ir[s][..];
        let visible: Vec<Scheduled<'_>> = vec![
            (&vis, Injection::None),
            (&vis, Injection::KillAfter(VISIBLE_FRAME_LEN / 2)),
            (&vis, Injection::None),
            (&vis, Injection::None),
            (&vis, Injection::StallAfter(10_000)),
            (&vis, Injection::None),
            (&vis, Injection::None),
        ];
        let mut infrared: Vec<Scheduled<'_>> = Vec::new();
        for frame in 0..7 {
            for s in 0..4 {
                let injection = match (frame, s) {
                    (3, 1) => Injection::Corrupt { offset: 5 * vospi::PACKET_LEN + 40, xor: 0x04 },
                    (5, 2) => Injection::FaultAfter(3000),
                    _ => Injection::None,
                };
                infrared.push((seg(s), injection));
            }
        }
        let results = run_script(&visible, &infrared, 7, shipped());
        let good = results[0].expect("frame 0");
        assert_eq!(results[1], Err(FrameError::Visible(CaptureError::Truncated { bytes: VISIBLE_FRAME_LEN / 2 })));
        assert_eq!(results[2], Ok(good), "frame 2 differs from frame 0 on the same input");
        assert_eq!(results[3], Err(FrameError::Vospi(VospiError::Crc)));
        assert_eq!(results[4], Err(FrameError::Visible(CaptureError::Timeout { bytes: 10_000 })));
        assert_eq!(results[5], Err(FrameError::Infrared(CaptureError::Fault(DmaFault::Transfer))));
        assert_eq!(results[6], Ok(good));
    }

    #[test]
    fn the_loop_estimates_what_the_pipeline_does_on_the_registered_pair() {
        let (vis, ir) = scene(7);
        let visible: Vec<Scheduled<'_>> = vec![(&vis, Injection::None)];
        let infrared: Vec<Scheduled<'_>> = ir.iter().map(|s| (&s[..], Injection::None)).collect();
        let looped = run_script(&visible, &infrared, 1, shipped())[0].expect("frame");
        // The same frame decoded and registered step by step, then the
        // pipeline of vipe::run.
        let mut rgb = vec![0u8; VISIBLE_WIDTH * VISIBLE_HEIGHT * 3];
        frame::rgb565_to_rgb888(&vis, ByteOrder::BigEndian, &mut rgb).unwrap();
        let config = LoopConfig::boresighted().unwrap();
        let mut grid_rgb = vec![0u8; VISIBLE_LEN];
        register::register_rgb(&config.visible_map, &rgb, VISIBLE_WIDTH, VISIBLE_HEIGHT, &mut grid_rgb).unwrap();
        let mut r = Reassembler::new(false);
        for s in &ir {
            for p in s.chunks_exact(vospi::PACKET_LEN) {
                r.push(p).unwrap();
            }
        }
        let mut grey = vec![0u8; IR_PIXELS];
        ir::agc_min_max(r.frame(), &mut grey).unwrap();
        let mut grid_ir = vec![0u8; INFRARED_LEN];
        register::register_grey(&config.infrared_map, &grey, vospi::WIDTH, vospi::HEIGHT, &mut grid_ir).unwrap();
        let mut held = Held::new();
        let b = held.buffers();
        let direct = vipe::run(
            shipped().fusion,
            shipped().pose,
            &grid_rgb,
            &grid_ir,
            vipe::VipeBuffers {
                arena: b.arena,
                fused_value: b.fused_value,
                fused_rgb: b.fused_rgb,
                orientation: b.orientation,
            },
        )
        .unwrap();
        assert_eq!(looped, direct);
    }

    #[test]
    fn corrupted_weights_disable_the_networks() {
        let (vis, ir) = scene(0);
        let visible: Vec<Scheduled<'_>> = vec![(&vis, Injection::None)];
        let infrared: Vec<Scheduled<'_>> = ir.iter().map(|s| (&s[..], Injection::None)).collect();
        // What the check reads has one bit flipped (the flash after an
        // upset); the pipeline itself was validated from the intact copy.
        let mut pose = shipped().pose.to_vec();
        pose[1000] ^= 0x20;
        let blobs = Blobs { fusion: shipped().fusion, pose: &pose };
        for r in run_script(&visible, &infrared, 3, blobs) {
            assert_eq!(r, Err(FrameError::WeightsCorrupt(ModelError::BlobCrc)));
        }
    }
}
