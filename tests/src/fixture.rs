//! The camera fixture the QEMU tests build into the firmware: rendered
//! scenes as the sensors send them, generated deterministically into
//! `<workspace>/target/qemu/vipe-fixture/`.
//!
//! Each scene is a BVPE-synth pair rendered at the visible sensor's
//! 200×160 (test split, seed [`SEED`]): the visible image as big-endian
//! RGB565 (what the OV5640 sends), the IR image of 14-bit counts resampled
//! to the Lepton's 160×120 and cut into the four VoSPI segments a Lepton
//! 3.5 sends. The firmware's `build.rs` embeds the two files when
//! [`FIXTURE_ENV`] names the directory; [`CameraFixture::env`] is that
//! setting for [`qemu::build`]. Files are only rewritten when their bytes
//! change, so a repeated test run does not rebuild the firmware.
//!
//! [`CameraFixture::run_on_host`] runs the boards' flight program
//! ([`orbpose_firmware::flight::run`]) on the same bytes here, with the same
//! shipped weights.

use std::ffi::OsStr;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use orbpose_core::camera::DmaBuffer;
use orbpose_core::frame::{ByteOrder, rgb888_to_rgb565};
use orbpose_core::vospi::{self, Reassembler};
use orbpose_firmware::flight::{self, FlightBuffers, Scenes};
use orbpose_firmware::frame_loop::{LoopBuffers, SEGMENT_LEN, VISIBLE_HEIGHT, VISIBLE_WIDTH};
use orbpose_firmware::vipe::{ARENA_LEN, INFRARED_LEN, ORIENTATION_LEN, PIXELS, VISIBLE_LEN};
use orbpose_host::render::{Condition, DatasetSpec, RenderSettings, Renderer, Split, default_spacecraft, render_pair};

use crate::qemu::{self, FIXTURE_ENV};

/// Seed of the rendered scenes (test split).
pub const SEED: u64 = 5;
/// Scenes rendered.
pub const SCENES: u64 = 2;
/// The visible frames file, as `firmware/build.rs` expects it.
pub const VISIBLE_FILE: &str = "visible.rgb565";
/// The IR segments file.
pub const INFRARED_FILE: &str = "infrared.vospi";

/// The fixture's bytes and where they are on disk.
#[derive(Debug)]
pub struct CameraFixture {
    /// The directory holding the files.
    pub dir: PathBuf,
    /// Every visible frame, RGB565 big-endian, back to back.
    pub visible: Vec<u8>,
    /// Every IR frame as four VoSPI segments, back to back.
    pub infrared: Vec<u8>,
}

/// The fixture directory.
#[must_use]
pub fn fixture_dir() -> PathBuf {
    qemu::target_dir().join("vipe-fixture")
}

/// Writes `bytes` to `path` unless it already holds exactly them.
fn write_if_changed(path: &Path, bytes: &[u8]) -> Result<(), String> {
    if fs::read(path).is_ok_and(|old| old == bytes) {
        return Ok(());
    }
    fs::write(path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Nearest-neighbour resampling of `src` (`sw`×`sh`) to `dw`×`dh`.
fn resample(src: &[u16], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<u16> {
    (0..dw * dh).map(|i| src[((i / dw) * sh / dh) * sw + (i % dw) * sw / dw]).collect()
}

impl CameraFixture {
    /// Renders the scenes and writes them to [`fixture_dir`].
    pub fn generate() -> Result<Self, String> {
        let settings =
            RenderSettings { width: VISIBLE_WIDTH as u32, height: VISIBLE_HEIGHT as u32, ..RenderSettings::default() };
        let renderer = Renderer::new(default_spacecraft(), settings).map_err(|e| format!("renderer: {e}"))?;
        let spec = DatasetSpec { seed: SEED, split: Split::Test, condition: Condition::Normal, count: SCENES };
        let (mut visible, mut infrared) = (Vec::new(), Vec::new());
        for index in 0..SCENES {
            let pair = render_pair(&renderer, &spec, index);
            let mut words = vec![0u8; VISIBLE_WIDTH * VISIBLE_HEIGHT * 2];
            rgb888_to_rgb565(&pair.frame.visible.data, ByteOrder::BigEndian, &mut words).map_err(|e| e.to_string())?;
            visible.extend(words);
            let counts =
                resample(&pair.frame.infrared.data, VISIBLE_WIDTH, VISIBLE_HEIGHT, vospi::WIDTH, vospi::HEIGHT);
            let counts: Box<[u16; vospi::WIDTH * vospi::HEIGHT]> =
                counts.into_boxed_slice().try_into().map_err(|_| "IR frame size")?;
            for s in 1..=vospi::SEGMENTS {
                let mut segment = vec![0u8; SEGMENT_LEN];
                vospi::write_segment(&counts, s, &mut segment).map_err(|e| e.to_string())?;
                infrared.extend(segment);
            }
        }
        let dir = fixture_dir();
        fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        write_if_changed(&dir.join(VISIBLE_FILE), &visible)?;
        write_if_changed(&dir.join(INFRARED_FILE), &infrared)?;
        Ok(Self { dir, visible, infrared })
    }

    /// The environment that makes a firmware build embed this fixture.
    #[must_use]
    pub fn env(&self) -> [(&'static str, &OsStr); 1] {
        [(FIXTURE_ENV, self.dir.as_os_str())]
    }

    /// [`flight::run`] on the fixture, here on the host, with heap buffers
    /// and a clock that ticks once a read: its report text and whether
    /// every frame had its expected outcome.
    #[must_use]
    pub fn run_on_host(&self) -> (String, bool) {
        let mut arena = Box::new([0i8; ARENA_LEN]);
        let mut infrared = Box::new([0u8; INFRARED_LEN]);
        let mut fused_value = Box::new([0u8; PIXELS]);
        let mut fused_rgb = Box::new([0u8; VISIBLE_LEN]);
        let mut orientation = Box::new([0f32; ORIENTATION_LEN]);
        let mut reassembler = Box::new(Reassembler::new(false));
        let (mut v0, mut v1) = (Box::new(DmaBuffer::new()), Box::new(DmaBuffer::new()));
        let (mut i0, mut i1) = (Box::new(DmaBuffer::new()), Box::new(DmaBuffer::new()));
        let buffers = FlightBuffers {
            visible_dma: [&mut *v0, &mut *v1],
            infrared_dma: [&mut *i0, &mut *i1],
            loop_buffers: LoopBuffers {
                arena: &mut arena,
                infrared: &mut infrared,
                fused_value: &mut fused_value,
                fused_rgb: &mut fused_rgb,
                orientation: &mut orientation,
                reassembler: &mut reassembler,
            },
        };
        let Some(blobs) = flight::shipped_blobs() else { return ("error=flight: no shipped weights\n".into(), false) };
        let mut text = String::new();
        let mut t = 0u64;
        let scenes = Scenes { visible: &self.visible, infrared: &self.infrared };
        let pass = flight::run(&mut text, scenes, blobs, buffers, || {
            t += 1;
            t
        });
        (text, pass)
    }
}

/// The fixture, generated on first use (once per process).
pub fn camera_fixture() -> Result<&'static CameraFixture, String> {
    static FIXTURE: OnceLock<Result<CameraFixture, String>> = OnceLock::new();
    FIXTURE.get_or_init(CameraFixture::generate).as_ref().map_err(Clone::clone)
}
