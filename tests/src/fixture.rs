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
//!
//! The implicit-pose scene (`implicit.scene`, [`ImplicitFixture`]) is one
//! multi-object scene (test split, seed [`IMPLICIT_SEED`]) rendered with its
//! ground truth and stored at the 160×128 network grid, fused by the
//! shipped VIPE fusion blob on the int8 core (what a board would compute),
//! with the region of interest of its first object from the ground-truth
//! box at GDR-Net's zoom, as `orbpose eval-implicit` crops it.
//! [`ImplicitFixture::run_on_host`] runs the boards' implicit-pose code on
//! it here.

use std::ffi::OsStr;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use orbpose_core::camera::DmaBuffer;
use orbpose_core::frame::{ByteOrder, rgb888_to_rgb565};
use orbpose_core::pose::{Camera, RigidPose};
use orbpose_core::roi::Roi;
use orbpose_core::vospi::{self, Reassembler};
use orbpose_firmware::flight::{self, FlightBuffers, Scenes};
use orbpose_firmware::frame_loop::{LoopBuffers, SEGMENT_LEN, VISIBLE_HEIGHT, VISIBLE_WIDTH};
use orbpose_firmware::implicit::{self, ImplicitBuffers, ImplicitError, ImplicitReport, Scene, Target};
use orbpose_firmware::report;
use orbpose_firmware::vipe::{self, ARENA_LEN, INFRARED_LEN, ORIENTATION_LEN, PIXELS, VISIBLE_LEN, VipeBuffers};
use orbpose_host::eval::add;
use orbpose_host::implicit::data::{GtSet, ZOOM_SCALE};
use orbpose_host::render::{
    Condition, DatasetSpec, OutputOptions, RenderSettings, Renderer, Split, catalogue, default_spacecraft, render_pair,
    write_dataset,
};

use crate::qemu::{self, FIXTURE_ENV};

/// Seed of the rendered scenes (test split).
pub const SEED: u64 = 5;
/// Scenes rendered.
pub const SCENES: u64 = 2;
/// The visible frames file, as `firmware/build.rs` expects it.
pub const VISIBLE_FILE: &str = "visible.rgb565";
/// The IR segments file.
pub const INFRARED_FILE: &str = "infrared.vospi";

/// Seed of the implicit-pose scene (test split).
pub const IMPLICIT_SEED: u64 = 7;
/// The implicit-pose scene file, as `firmware/build.rs` expects it.
pub const IMPLICIT_FILE: &str = "implicit.scene";

/// The fixture's bytes and where they are on disk.
#[derive(Debug)]
pub struct CameraFixture {
    /// The directory holding the files.
    pub dir: PathBuf,
    /// Every visible frame, RGB565 big-endian, back to back.
    pub visible: Vec<u8>,
    /// Every IR frame as four VoSPI segments, back to back.
    pub infrared: Vec<u8>,
    /// The implicit-pose scene.
    pub implicit: ImplicitFixture,
}

/// The implicit-pose scene of the fixture and its truth.
#[derive(Debug)]
pub struct ImplicitFixture {
    /// The scene file's bytes.
    pub bytes: Vec<u8>,
    /// The object's name.
    pub object: String,
    /// The object's true pose.
    pub truth: RigidPose,
    /// Its model points, metres (for ADD).
    pub points: Vec<[f32; 3]>,
    /// Whether ADD-S applies.
    pub symmetric: bool,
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
        let implicit = ImplicitFixture::generate(&dir.join("implicit-render"))?;
        write_if_changed(&dir.join(VISIBLE_FILE), &visible)?;
        write_if_changed(&dir.join(INFRARED_FILE), &infrared)?;
        write_if_changed(&dir.join(IMPLICIT_FILE), &implicit.bytes)?;
        Ok(Self { dir, visible, infrared, implicit })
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

impl ImplicitFixture {
    /// Renders the scene into `render_dir` (replaced), fuses it and builds
    /// the scene file.
    fn generate(render_dir: &Path) -> Result<Self, String> {
        let _ = fs::remove_dir_all(render_dir);
        let settings = RenderSettings { supersample: 1, ..RenderSettings::default() };
        let objects = catalogue(16).map_err(|e| format!("catalogue: {e}"))?;
        let renderer = Renderer::with_objects(objects, settings).map_err(|e| format!("renderer: {e}"))?;
        let spec = DatasetSpec { seed: IMPLICIT_SEED, split: Split::Test, condition: Condition::Normal, count: 1 };
        let output = OutputOptions { downscale: 4, threads: Some(1), ..OutputOptions::default() };
        write_dataset(&renderer, &spec, render_dir, &output).map_err(|e| format!("render: {e}"))?;
        let set = GtSet::load(render_dir, None)?;
        let inst = set.instances.first().ok_or("the scene has no object")?;
        let model = set.objects.get(inst.object).ok_or("instance of an unknown object")?;
        let [x0, y0, x1, y1] = inst.visible_box.ok_or("the first object is not visible")?;
        let roi = Roi::around_box(x0, y0, x1, y1, ZOOM_SCALE).map_err(|e| e.to_string())?;
        let sample = set.images.samples.get(inst.pair).ok_or("no images")?;
        let fused = fuse(&sample.visible, &sample.infrared)?;
        let c = set.camera;
        let camera = Camera { fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy, width: c.width as u32, height: c.height as u32 };
        let target = Target {
            object: u32::try_from(inst.object).map_err(|e| e.to_string())?,
            diameter: model.diameter_m,
            half_extent: model.half_extent,
        };
        let scene = Scene { image: &fused, camera, roi, target };
        let mut bytes = scene.header().ok_or("camera too large for a scene file")?.to_vec();
        bytes.extend_from_slice(&fused);
        Ok(Self {
            bytes,
            object: model.name.clone(),
            truth: RigidPose { rotation: inst.rotation, translation: inst.translation },
            points: model.points.clone(),
            symmetric: model.symmetric,
        })
    }

    /// The ADD (ADD-S for a symmetric object) error of `estimate`, mm.
    fn add_mm(&self, estimate: &RigidPose) -> Option<f64> {
        let error = if self.symmetric { add::add_s } else { add::add };
        error(&self.points, estimate, &self.truth).map(|e| 1000.0 * e)
    }

    /// The network's (first crop and mean), EPnP's and the fused ADD(-S) errors in `report`, for the log.
    #[must_use]
    pub fn describe(&self, report: &Result<ImplicitReport, ImplicitError>) -> String {
        let threshold = 100.0 * add::diameter(&self.points);
        match report {
            Ok(r) => format!(
                "ADD{} threshold {threshold:.0} mm; network error {:?} mm (mean over {} crops {:?} mm), EPnP error \
                 {:?} mm on {} correspondences (mean {:?} mm), fused error {:?} mm",
                if self.symmetric { "-S" } else { "" },
                r.network.as_ref().ok().and_then(|p| self.add_mm(p)),
                r.crops,
                r.averaged.as_ref().and_then(|p| self.add_mm(p)),
                r.epnp.as_ref().ok().and_then(|s| self.add_mm(&s.pose)),
                r.correspondences,
                r.epnp_averaged.as_ref().and_then(|p| self.add_mm(p)),
                r.fused.as_ref().and_then(|p| self.add_mm(p)),
            ),
            Err(e) => format!("error: {e}"),
        }
    }

    /// The boards' implicit-pose code ([`implicit::validate`],
    /// [`implicit::run`], [`report::write_implicit`]) on the scene here,
    /// with the shipped blobs and a clock that ticks once a read: its lines
    /// and its result.
    ///
    /// # Errors
    /// The scene or a shipped blob is refused.
    pub fn run_on_host(&self) -> Result<(String, Result<ImplicitReport, ImplicitError>), String> {
        let detector = orbpose_weights::find(implicit::DETECTOR_BLOB).map(|d| d.bytes);
        self.run_blob_on_host(orbpose_weights_blob()?, detector)
    }

    /// [`ImplicitFixture::run_on_host`] with the pose blob `blob` (16-byte
    /// aligned) and `detector`'s blob, if any.
    ///
    /// # Errors
    /// The scene or a blob is refused.
    pub fn run_blob_on_host(
        &self,
        blob: &[u8],
        detector: Option<&[u8]>,
    ) -> Result<(String, Result<ImplicitReport, ImplicitError>), String> {
        let scene = Scene::parse(&self.bytes).map_err(|e| e.to_string())?;
        let mut arena = vec![0i8; implicit::ARENA_LEN].into_boxed_slice();
        let model = implicit::validate(blob, &mut arena).map_err(|e| e.to_string())?;
        let detector = match detector {
            Some(d) => Some(implicit::validate_detector(d, &mut arena).map_err(|e| e.to_string())?),
            None => None,
        };
        let mut arena: Box<[i8; implicit::ARENA_LEN]> = arena.try_into().map_err(|_| "arena size")?;
        let mut crop = Box::new([0u8; implicit::CROP_LEN]);
        let mut points =
            Box::new([orbpose_core::pnp::Correspondence { object: [0.0; 3], pixel: [0.0; 2] }; implicit::POINTS]);
        let mut inliers = Box::new([false; implicit::POINTS]);
        let none = orbpose_core::model::implicit::Detection { object: 0, score: 0.0, bbox: [0.0; 4] };
        let mut detections = Box::new([none; implicit::DETECTIONS]);
        let buffers = ImplicitBuffers {
            arena: &mut arena,
            crop: &mut crop,
            points: &mut points,
            inliers: &mut inliers,
            detections: &mut detections,
        };
        let mut t = 0u64;
        let crops = orbpose_core::model::implicit::CROPS;
        let result = implicit::run(detector.as_ref(), &model, &scene, crops, buffers, || {
            t += 1;
            t
        });
        let mut text = String::new();
        report::write_implicit(&mut text, &result).map_err(|e| e.to_string())?;
        Ok((text, result))
    }
}

/// The shipped implicit-pose blob (what the boards run).
fn orbpose_weights_blob() -> Result<&'static [u8], String> {
    orbpose_weights::find(implicit::BLOB).map(|e| e.bytes).ok_or_else(|| format!("no shipped {}", implicit::BLOB))
}

/// The RGB image the shipped VIPE fusion blob makes of a pair at the grid,
/// on the int8 core (the firmware's [`vipe::run`]).
fn fuse(visible: &[u8], infrared: &[u8]) -> Result<Vec<u8>, String> {
    let blobs = flight::shipped_blobs().ok_or("no shipped VIPE weights")?;
    let mut arena = vec![0i8; ARENA_LEN].into_boxed_slice();
    let mut fused_value = Box::new([0u8; PIXELS]);
    let mut fused_rgb = Box::new([0u8; VISIBLE_LEN]);
    let mut orientation = Box::new([0f32; ORIENTATION_LEN]);
    let arena: &mut [i8; ARENA_LEN] = (&mut *arena).try_into().map_err(|_| "arena size")?;
    let buffers =
        VipeBuffers { arena, fused_value: &mut fused_value, fused_rgb: &mut fused_rgb, orientation: &mut orientation };
    vipe::run(blobs.fusion, blobs.pose, visible, infrared, buffers).map_err(|e| format!("fusion: {e}"))?;
    Ok(fused_rgb.to_vec())
}

/// The fixture, generated on first use (once per process).
pub fn camera_fixture() -> Result<&'static CameraFixture, String> {
    static FIXTURE: OnceLock<Result<CameraFixture, String>> = OnceLock::new();
    FIXTURE.get_or_init(CameraFixture::generate).as_ref().map_err(Clone::clone)
}
