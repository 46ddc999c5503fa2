//! Telemetry (board → ground): the encoder the firmware sends with, and the
//! ground decoder `orbpose tm decode` and the fuzzer share.
//!
//! [`decode_telemetry`] is total: any byte string gives the first packet's
//! value and length, or a [`DecodeError`]; never a panic or a read past the
//! slice. An accepted packet is exactly what [`encode_telemetry`] writes for
//! the decoded value. [`TelemetryStream`] walks a downlinked byte stream and
//! resynchronises after a bad packet on the next offset at which a whole
//! valid packet starts (right header, APID, length and CRC), so one
//! corrupted packet costs that packet only.
//!
//! ## Data fields
//!
//! After the 19 header bytes tabled in [`crate::telemetry`], before the
//! CRC; big-endian.
//!
//! **Pose report** (subtype 1, [`PoseTelemetry`], 65 bytes, packet 86):
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 4 | frame counter, `u32` |
//! | 4 | 1 | [`Mode`] |
//! | 5 | 2 | [`StatusFlags`] (bits 12..15 reserved, 0) |
//! | 7 | 12 | position x, y, z: `i32` millimetres, camera frame ([`FixedPose`]) |
//! | 19 | 12 | Euler angles rx, ry, rz: `i32` microradians ([`crate::pose`] convention) |
//! | 31 | 2 | confidence, `u16`, 65535 = 1 ([`quantize_confidence`]) |
//! | 33 | 32 | [`StageCycles`]: capture, decode, fusion, pose, `u64` each |
//!
//! **Diagnostics report** (subtype 4, [`DiagnosticsTelemetry`], 59 bytes,
//! packet 80):
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 4 | frame counter, `u32` |
//! | 4 | 4 | CRC-32 of the visible input at the grid (RGB888) |
//! | 8 | 4 | CRC-32 of the infrared input at the grid (8-bit) |
//! | 12 | 4 | CRC-32 of the fused V image |
//! | 16 | 4 | CRC-32 of the orientation logits |
//! | 20 | 4 | CRC-32 of the orientation PMF |
//! | 24 | 2 | raw int8 X, Y of the pose network |
//! | 26 | 1 | raw int8 Z |
//! | 27 | 32 | [`StageCycles`] |
//!
//! The CRC-32s are CRC-32/ISO-HDLC (zlib's `crc32`), as the firmware's
//! `VipeReport` computes them.
//!
//! **Weights check report** (subtype 6, [`WeightsCheckTelemetry`], 1 + 9 n
//! bytes for n = 0..=[`MAX_BLOBS`] blobs, packet 22 + 9 n):
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 1 | n |
//! | 1 + 9 k | 1 | blob k: the firmware's index of the blob |
//! | 2 + 9 k | 4 | blob k: expected CRC-32 (as the blob's header stores it) |
//! | 6 + 9 k | 4 | blob k: computed CRC-32 |
//!
//! A blob passes when the two agree; there is no separate pass flag that
//! could disagree with them.

use core::fmt;

use spacepackets::PacketType;
use spacepackets::ecss::tm::{
    PUS_TM_MIN_SEC_HEADER_LEN, PusTmCreatorWithReservedSourceData, PusTmReader, PusTmSecondaryHeader, ReaderConfig,
};
use spacepackets::ecss::{MessageTypeId, PusError};

use super::wire::{Reader, Writer};
use super::{
    CRC_LEN, DecodeError, EncodeError, Framed, HeaderField, Mode, OnboardTime, PRIMARY_HEADER_LEN, PUS_C, SERVICE,
    SequenceCount, frame, primary_header, pus_version, subtype,
};
use crate::pose::{Euler, Pose};
use crate::vospi::VospiError;

/// Bytes before the data field: primary header, PUS-C TM secondary header,
/// time.
const HEADERS_LEN: usize = PRIMARY_HEADER_LEN + PUS_TM_MIN_SEC_HEADER_LEN + OnboardTime::LEN;
/// The most blobs a [`WeightsCheckTelemetry`] reports.
pub const MAX_BLOBS: usize = 8;
/// Bytes of one blob's entry in a weights check report.
const BLOB_CHECK_LEN: usize = 9;
/// The shortest telemetry packet (a weights check of no blobs).
const MIN_LEN: usize = HEADERS_LEN + 1 + CRC_LEN;
/// The longest telemetry packet (a weights check of [`MAX_BLOBS`] blobs).
pub const MAX_TELEMETRY_LEN: usize = HEADERS_LEN + 1 + MAX_BLOBS * BLOB_CHECK_LEN + CRC_LEN;

/// Conditions of one frame, or of the board, as a set of bits. Empty is
/// "ok". When a capture, VoSPI or pipeline bit is set the pose fields hold
/// whatever the firmware put there (zero when no pose was computed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StatusFlags(u16);

impl StatusFlags {
    /// Nothing to report.
    pub const OK: Self = Self(0);
    /// The visible frame ended early (fewer lines or bytes than the format).
    pub const VISIBLE_TRUNCATED: Self = Self(1 << 0);
    /// The visible camera's DMA timed out or stalled.
    pub const VISIBLE_DMA_STALL: Self = Self(1 << 1);
    /// A visible frame arrived before the previous one was consumed.
    pub const VISIBLE_OVERRUN: Self = Self(1 << 2);
    /// The infrared frame ended early.
    pub const INFRARED_TRUNCATED: Self = Self(1 << 3);
    /// The infrared camera's DMA timed out or stalled.
    pub const INFRARED_DMA_STALL: Self = Self(1 << 4);
    /// An infrared frame arrived before the previous one was consumed.
    pub const INFRARED_OVERRUN: Self = Self(1 << 5);
    /// A VoSPI packet failed its CRC ([`VospiError::Crc`]).
    pub const VOSPI_CRC: Self = Self(1 << 6);
    /// VoSPI packets or segments out of sequence ([`VospiError::Sequence`],
    /// [`VospiError::Segment`], [`VospiError::PacketNumber`]).
    pub const VOSPI_SEQUENCE: Self = Self(1 << 7);
    /// The pipeline refused the frame (a `PipelineError`).
    pub const PIPELINE_ERROR: Self = Self(1 << 8);
    /// The last weights check found a blob whose CRC-32 does not match.
    pub const WEIGHTS_CRC_MISMATCH: Self = Self(1 << 9);
    /// The visible link reported a bus or sync fault.
    pub const VISIBLE_FAULT: Self = Self(1 << 10);
    /// The IR link reported a bus or sync fault.
    pub const INFRARED_FAULT: Self = Self(1 << 11);

    /// Every defined bit; the others are reserved and must be 0.
    const DEFINED: u16 = (1 << 12) - 1;

    /// The names of the bits, lowest first.
    const NAMES: [&'static str; 12] = [
        "visible-truncated",
        "visible-dma-stall",
        "visible-overrun",
        "infrared-truncated",
        "infrared-dma-stall",
        "infrared-overrun",
        "vospi-crc",
        "vospi-sequence",
        "pipeline-error",
        "weights-crc-mismatch",
        "visible-fault",
        "infrared-fault",
    ];

    /// The flags `bits`, if no reserved bit is set.
    #[must_use]
    pub const fn from_bits(bits: u16) -> Option<Self> {
        if bits & !Self::DEFINED == 0 { Some(Self(bits)) } else { None }
    }

    /// The bits.
    #[must_use]
    pub const fn bits(self) -> u16 {
        self.0
    }

    /// Nothing set.
    #[must_use]
    pub const fn is_ok(self) -> bool {
        self.0 == 0
    }

    /// Whether every flag of `other` is set here.
    #[must_use]
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// Both sets.
    #[must_use]
    pub const fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }

    /// Sets the flags of `other`.
    pub fn insert(&mut self, other: Self) {
        self.0 |= other.0;
    }

    /// The flag that reports `error` of the infrared VoSPI stream.
    #[must_use]
    pub const fn from_vospi_error(error: VospiError) -> Self {
        match error {
            VospiError::Length => Self::INFRARED_TRUNCATED,
            VospiError::Crc => Self::VOSPI_CRC,
            VospiError::PacketNumber | VospiError::Sequence | VospiError::Segment => Self::VOSPI_SEQUENCE,
        }
    }

    /// The names of the set flags, lowest bit first.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        Self::NAMES.into_iter().enumerate().filter(move |&(bit, _)| self.0 & (1 << bit) != 0).map(|(_, name)| name)
    }
}

impl core::ops::BitOr for StatusFlags {
    type Output = Self;
    fn bitor(self, other: Self) -> Self {
        self.union(other)
    }
}

impl core::ops::BitOrAssign for StatusFlags {
    fn bitor_assign(&mut self, other: Self) {
        self.insert(other);
    }
}

impl fmt::Display for StatusFlags {
    /// `ok`, or the set flags' names joined by `|`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_ok() {
            return f.write_str("ok");
        }
        for (i, name) in self.names().enumerate() {
            if i > 0 {
                f.write_str("|")?;
            }
            f.write_str(name)?;
        }
        Ok(())
    }
}

/// A pose in the packets' fixed-point units: position in millimetres,
/// Euler angles in microradians, both in the frames and the convention of
/// [`crate::pose`]. `i32` covers ±2147 km and ±2147 rad.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FixedPose {
    /// `x, y, z`, millimetres.
    pub position_mm: [i32; 3],
    /// `rx, ry, rz`, microradians.
    pub euler_urad: [i32; 3],
}

/// `value * scale` rounded half away from zero, saturated to `i32`; NaN is 0.
fn to_fixed(value: f32, scale: f64) -> i32 {
    // `as` saturates and maps NaN to 0; f64 keeps every f32 exact.
    libm::round(f64::from(value) * scale) as i32
}

impl FixedPose {
    /// The core's pose (metres, radians), rounded to the nearest millimetre
    /// and microradian; out-of-range values saturate and NaN becomes 0.
    #[must_use]
    pub fn from_pose(pose: &Pose) -> Self {
        let [x, y, z] = pose.translation;
        let Euler { rx, ry, rz } = pose.euler;
        Self { position_mm: [x, y, z].map(|v| to_fixed(v, 1e3)), euler_urad: [rx, ry, rz].map(|v| to_fixed(v, 1e6)) }
    }

    /// Back to metres and radians.
    #[must_use]
    pub fn to_pose(&self) -> Pose {
        let [x, y, z] = self.position_mm.map(|v| (f64::from(v) / 1e3) as f32);
        let [rx, ry, rz] = self.euler_urad.map(|v| (f64::from(v) / 1e6) as f32);
        Pose { translation: [x, y, z], euler: Euler { rx, ry, rz } }
    }
}

/// A confidence in `[0, 1]` as the packets carry it: `round(c · 65535)`,
/// clamped; NaN is 0.
#[must_use]
pub fn quantize_confidence(confidence: f32) -> u16 {
    // `as` saturates: below 0 is 0, above 1 is 65535, NaN is 0.
    libm::roundf(confidence * 65535.0) as u16
}

/// A packet's confidence back in `[0, 1]`.
#[must_use]
pub fn confidence_unit(confidence: u16) -> f32 {
    f32::from(confidence) / 65535.0
}

/// Cycles (under QEMU: instructions retired) each stage of one frame took,
/// saturating differences of the board's counter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StageCycles {
    /// Capturing both images (DMA wait included).
    pub capture: u64,
    /// Decoding the camera formats and registering to the network grid.
    pub decode: u64,
    /// The fusion network.
    pub fusion: u64,
    /// The pose network and the orientation decode.
    pub pose: u64,
}

impl StageCycles {
    const LEN: usize = 32;

    fn write(&self, w: &mut Writer<'_>) {
        w.u64(self.capture);
        w.u64(self.decode);
        w.u64(self.fusion);
        w.u64(self.pose);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        Ok(Self { capture: r.u64()?, decode: r.u64()?, fusion: r.u64()?, pose: r.u64()? })
    }
}

impl fmt::Display for StageCycles {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "capture:{},decode:{},fusion:{},pose:{}", self.capture, self.decode, self.fusion, self.pose)
    }
}

/// One processed frame: the pose report (subtype 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PoseTelemetry {
    /// The frame counter.
    pub frame: u32,
    /// The board's mode when it processed the frame.
    pub mode: Mode,
    /// What went wrong, if anything.
    pub flags: StatusFlags,
    /// The estimated pose.
    pub pose: FixedPose,
    /// Orientation confidence, 65535 = 1 ([`quantize_confidence`]).
    pub confidence: u16,
    /// What each stage cost.
    pub cycles: StageCycles,
}

impl PoseTelemetry {
    /// Bytes of the data field: 65.
    pub const LEN: usize = 4 + 1 + 2 + 12 + 12 + 2 + StageCycles::LEN;

    fn write(&self, w: &mut Writer<'_>) {
        w.u32(self.frame);
        w.u8(self.mode.as_u8());
        w.u16(self.flags.bits());
        for v in self.pose.position_mm.into_iter().chain(self.pose.euler_urad) {
            w.i32(v);
        }
        w.u16(self.confidence);
        self.cycles.write(w);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        let frame = r.u32()?;
        let mode = Mode::from_u8(r.u8()?).ok_or(DecodeError::BadArgument)?;
        let flags = StatusFlags::from_bits(r.u16()?).ok_or(DecodeError::BadArgument)?;
        let position_mm = [r.i32()?, r.i32()?, r.i32()?];
        let euler_urad = [r.i32()?, r.i32()?, r.i32()?];
        let confidence = r.u16()?;
        let cycles = StageCycles::read(r)?;
        Ok(Self { frame, mode, flags, pose: FixedPose { position_mm, euler_urad }, confidence, cycles })
    }
}

/// Confidence with four decimals from its `u16`, integer-only.
struct Confidence(u16);

impl fmt::Display for Confidence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ten_thousandths = (u32::from(self.0) * 10_000 + 32_767) / 65_535;
        write!(f, "{}.{:04}", ten_thousandths / 10_000, ten_thousandths % 10_000)
    }
}

impl fmt::Display for PoseTelemetry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y, z] = self.pose.position_mm;
        let [rx, ry, rz] = self.pose.euler_urad;
        write!(
            f,
            "pose frame={} mode={} status={} position_mm={x},{y},{z} euler_urad={rx},{ry},{rz} confidence={} cycles={}",
            self.frame,
            self.mode,
            self.flags,
            Confidence(self.confidence),
            self.cycles
        )
    }
}

/// The answer to [`super::Telecommand::RequestDiagnostics`] (subtype 4): what
/// the pipeline computed on one frame, condensed. The firmware fills it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct DiagnosticsTelemetry {
    /// The frame these describe.
    pub frame: u32,
    /// CRC-32 of the visible input at the network grid (RGB888).
    pub visible_crc32: u32,
    /// CRC-32 of the infrared input at the network grid (8-bit).
    pub infrared_crc32: u32,
    /// CRC-32 of the fused V image.
    pub fused_crc32: u32,
    /// CRC-32 of the raw orientation logits.
    pub logits_crc32: u32,
    /// CRC-32 of the orientation PMF.
    pub pmf_crc32: u32,
    /// The raw int8 XY outputs of the pose network.
    pub raw_xy: [i8; 2],
    /// The raw int8 Z output.
    pub raw_z: i8,
    /// What each stage cost.
    pub cycles: StageCycles,
}

impl DiagnosticsTelemetry {
    /// Bytes of the data field: 59.
    pub const LEN: usize = 6 * 4 + 2 + 1 + StageCycles::LEN;

    fn write(&self, w: &mut Writer<'_>) {
        for crc in
            [self.frame, self.visible_crc32, self.infrared_crc32, self.fused_crc32, self.logits_crc32, self.pmf_crc32]
        {
            w.u32(crc);
        }
        let [x, y] = self.raw_xy;
        w.i8(x);
        w.i8(y);
        w.i8(self.raw_z);
        self.cycles.write(w);
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            frame: r.u32()?,
            visible_crc32: r.u32()?,
            infrared_crc32: r.u32()?,
            fused_crc32: r.u32()?,
            logits_crc32: r.u32()?,
            pmf_crc32: r.u32()?,
            raw_xy: [r.i8()?, r.i8()?],
            raw_z: r.i8()?,
            cycles: StageCycles::read(r)?,
        })
    }
}

impl fmt::Display for DiagnosticsTelemetry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y] = self.raw_xy;
        write!(
            f,
            "diagnostics frame={} visible_crc32={:#010x} infrared_crc32={:#010x} fused_crc32={:#010x} \
             logits_crc32={:#010x} pmf_crc32={:#010x} raw_xy={x},{y} raw_z={} cycles={}",
            self.frame,
            self.visible_crc32,
            self.infrared_crc32,
            self.fused_crc32,
            self.logits_crc32,
            self.pmf_crc32,
            self.raw_z,
            self.cycles
        )
    }
}

/// One blob's line of a weights check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct BlobCheck {
    /// The firmware's index of the blob.
    pub blob: u8,
    /// The CRC-32 the blob's header records.
    pub expected_crc32: u32,
    /// The CRC-32 the board computed just now.
    pub computed_crc32: u32,
}

impl BlobCheck {
    /// Whether the CRCs agree.
    #[must_use]
    pub const fn passed(&self) -> bool {
        self.expected_crc32 == self.computed_crc32
    }
}

/// The answer to [`super::Telecommand::VerifyWeightsCrc`] (subtype 6): at
/// most [`MAX_BLOBS`] blob checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WeightsCheckTelemetry {
    /// The checks; entries from `len` on are always default, so that the
    /// derived equality compares only the checks.
    checks: [BlobCheck; MAX_BLOBS],
    len: u8,
}

impl WeightsCheckTelemetry {
    /// A report of `checks`, if there are at most [`MAX_BLOBS`].
    #[must_use]
    pub fn new(checks: &[BlobCheck]) -> Option<Self> {
        let mut report = Self::default();
        report.checks.get_mut(..checks.len())?.copy_from_slice(checks);
        report.len = u8::try_from(checks.len()).ok()?;
        Some(report)
    }

    /// The checks.
    #[must_use]
    pub fn checks(&self) -> &[BlobCheck] {
        self.checks.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// Whether every blob passed (true for none).
    #[must_use]
    pub fn all_passed(&self) -> bool {
        self.checks().iter().all(BlobCheck::passed)
    }

    /// Bytes of the data field.
    #[must_use]
    pub fn data_len(&self) -> usize {
        1 + BLOB_CHECK_LEN * self.checks().len()
    }

    fn write(&self, w: &mut Writer<'_>) {
        w.u8(self.len);
        for check in self.checks() {
            w.u8(check.blob);
            w.u32(check.expected_crc32);
            w.u32(check.computed_crc32);
        }
    }

    fn read(r: &mut Reader<'_>, data_len: usize) -> Result<Self, DecodeError> {
        let len = r.u8()?;
        if usize::from(len) > MAX_BLOBS {
            return Err(DecodeError::BadArgument);
        }
        if data_len != 1 + BLOB_CHECK_LEN * usize::from(len) {
            return Err(DecodeError::BadLength);
        }
        let mut report = Self { len, ..Self::default() };
        for check in report.checks.iter_mut().take(usize::from(len)) {
            *check = BlobCheck { blob: r.u8()?, expected_crc32: r.u32()?, computed_crc32: r.u32()? };
        }
        Ok(report)
    }
}

impl fmt::Display for WeightsCheckTelemetry {
    /// `weights-check pass|FAIL blobs=N` and one `blob=I expected=… computed=… pass|FAIL` group per blob.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let verdict = |pass: bool| if pass { "pass" } else { "FAIL" };
        write!(f, "weights-check {} blobs={}", verdict(self.all_passed()), self.len)?;
        for check in self.checks() {
            write!(
                f,
                " [blob={} expected={:#010x} computed={:#010x} {}]",
                check.blob,
                check.expected_crc32,
                check.computed_crc32,
                verdict(check.passed())
            )?;
        }
        Ok(())
    }
}

/// The data of one telemetry packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Telemetry {
    /// Subtype 1.
    Pose(PoseTelemetry),
    /// Subtype 4.
    Diagnostics(DiagnosticsTelemetry),
    /// Subtype 6.
    WeightsCheck(WeightsCheckTelemetry),
}

impl Telemetry {
    /// Its message subtype under [`SERVICE`].
    #[must_use]
    pub const fn subtype(&self) -> u8 {
        match self {
            Self::Pose(_) => subtype::POSE_REPORT,
            Self::Diagnostics(_) => subtype::DIAGNOSTICS_REPORT,
            Self::WeightsCheck(_) => subtype::WEIGHTS_CHECK_REPORT,
        }
    }

    /// `pose`, `diagnostics` or `weights-check`.
    #[must_use]
    pub const fn kind(&self) -> &'static str {
        match self {
            Self::Pose(_) => "pose",
            Self::Diagnostics(_) => "diagnostics",
            Self::WeightsCheck(_) => "weights-check",
        }
    }

    /// Bytes of its data field.
    #[must_use]
    pub fn data_len(&self) -> usize {
        match self {
            Self::Pose(_) => PoseTelemetry::LEN,
            Self::Diagnostics(_) => DiagnosticsTelemetry::LEN,
            Self::WeightsCheck(w) => w.data_len(),
        }
    }
}

impl fmt::Display for Telemetry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Pose(p) => p.fmt(f),
            Self::Diagnostics(d) => d.fmt(f),
            Self::WeightsCheck(w) => w.fmt(f),
        }
    }
}

/// The header fields of a telemetry packet that the sender chooses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TmHeader {
    /// CCSDS packet sequence count (the board's, one counter for all its
    /// telemetry: a gap on the ground is a lost packet).
    pub sequence_count: SequenceCount,
    /// When the packet was made.
    pub time: OnboardTime,
}

/// One telemetry packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TelemetryPacket {
    /// Sender-chosen header fields.
    pub header: TmHeader,
    /// The report.
    pub telemetry: Telemetry,
}

impl TelemetryPacket {
    /// Bytes of the encoded packet.
    #[must_use]
    pub fn encoded_len(&self) -> usize {
        HEADERS_LEN + self.telemetry.data_len() + CRC_LEN
    }
}

impl fmt::Display for TelemetryPacket {
    /// `seq=… time=… ` and the report's fields as `key=value`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "seq={} time={} {}", self.header.sequence_count, self.header.time, self.telemetry)
    }
}

/// Writes `packet` to the front of `out`; returns its length
/// ([`TelemetryPacket::encoded_len`]).
pub fn encode_telemetry(packet: &TelemetryPacket, out: &mut [u8]) -> Result<usize, EncodeError> {
    let needed = packet.encoded_len();
    let time = packet.header.time.to_bytes();
    // Message type counter and destination ID 0; time reference status 0.
    let secondary = PusTmSecondaryHeader::new(MessageTypeId::new(SERVICE, packet.telemetry.subtype()), 0, 0, &time);
    let primary = primary_header(PacketType::Tm, packet.header.sequence_count);
    let mut creator =
        PusTmCreatorWithReservedSourceData::new(out, primary, secondary, packet.telemetry.data_len(), true)
            .map_err(|_| EncodeError::BufferTooSmall { needed })?;
    let mut data = Writer::new(creator.source_data_mut());
    match &packet.telemetry {
        Telemetry::Pose(p) => p.write(&mut data),
        Telemetry::Diagnostics(d) => d.write(&mut data),
        Telemetry::WeightsCheck(w) => w.write(&mut data),
    }
    Ok(creator.finalize())
}

/// Decodes the telemetry packet at the start of `bytes`: its value and its
/// length (bytes after it are left alone). Total; see [`crate::telemetry`]
/// for the order of checks.
pub fn decode_telemetry(bytes: &[u8]) -> Result<(TelemetryPacket, usize), DecodeError> {
    let Framed { header, packet } = frame(bytes, PacketType::Tm, MIN_LEN, MAX_TELEMETRY_LEN)?;
    if pus_version(packet) != Some(PUS_C) {
        return Err(DecodeError::Header(HeaderField::PusVersion));
    }
    // `frame` made sure that `packet` is at least MIN_LEN bytes long: the
    // spacepackets reader slices the time field without checking it against
    // the length (0.19.0 panics on a shorter packet), and needs the data
    // field and CRC after it.
    let config = ReaderConfig { timestamp_len: OnboardTime::LEN, has_checksum: true };
    let reader = PusTmReader::new_no_checksum_verification(packet, config).map_err(|e| match e {
        PusError::VersionNotSupported(_) => DecodeError::Header(HeaderField::PusVersion),
        _ => DecodeError::BadLength,
    })?;
    let secondary = &reader.sec_header;
    if secondary.sc_time_ref_status.value() != 0 {
        return Err(DecodeError::Header(HeaderField::TimeReferenceStatus));
    }
    if secondary.msg_counter != 0 {
        return Err(DecodeError::Header(HeaderField::MessageTypeCounter));
    }
    if secondary.dest_id != 0 {
        return Err(DecodeError::Header(HeaderField::DestinationId));
    }
    let time = OnboardTime::from_bytes(Reader::new(reader.timestamp()).array()?);
    let (service, subtype) = (reader.service_type_id(), reader.message_subtype_id());
    let data = reader.source_data();
    let mut r = Reader::new(data);
    let telemetry = match (service, subtype) {
        (SERVICE, subtype::POSE_REPORT) if data.len() == PoseTelemetry::LEN => {
            Telemetry::Pose(PoseTelemetry::read(&mut r)?)
        }
        (SERVICE, subtype::DIAGNOSTICS_REPORT) if data.len() == DiagnosticsTelemetry::LEN => {
            Telemetry::Diagnostics(DiagnosticsTelemetry::read(&mut r)?)
        }
        (SERVICE, subtype::POSE_REPORT | subtype::DIAGNOSTICS_REPORT) => return Err(DecodeError::BadLength),
        (SERVICE, subtype::WEIGHTS_CHECK_REPORT) => {
            Telemetry::WeightsCheck(WeightsCheckTelemetry::read(&mut r, data.len())?)
        }
        _ => return Err(DecodeError::UnknownMessage { service, subtype }),
    };
    r.finish()?;
    let header = TmHeader { sequence_count: SequenceCount::wrapping(header.psc.seq_count.value()), time };
    Ok((TelemetryPacket { header, telemetry }, packet.len()))
}

/// What [`TelemetryStream`] found at an offset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum StreamItem {
    /// A valid packet.
    Packet {
        /// Where it starts.
        offset: usize,
        /// Its length.
        len: usize,
        /// What it says.
        packet: TelemetryPacket,
    },
    /// Bytes that do not start a valid packet, up to the next offset that
    /// does (or the end).
    Garbage {
        /// Where they start.
        offset: usize,
        /// How many were skipped.
        len: usize,
        /// Why the first of them does not start a packet.
        error: DecodeError,
    },
}

/// The packets of a downlinked byte stream (telemetry packets back to back)
/// with resynchronisation: where no valid packet starts, the stream yields
/// one [`StreamItem::Garbage`] covering every byte up to the next offset at
/// which [`decode_telemetry`] accepts a whole packet (right header, APID,
/// length and CRC, which a random byte string passes with odds below
/// 2^-16 for the packet ID times 2^-16 for the CRC), then carries on from
/// there. The items cover the input exactly, in order. Every offset is
/// tried at most once by a resynchronising scan and each packet found is
/// decoded once more as an item, so walking `n` bytes costs at most `2 n`
/// decodes, each of at most [`MAX_TELEMETRY_LEN`] bytes.
#[derive(Debug, Clone)]
pub struct TelemetryStream<'a> {
    bytes: &'a [u8],
    offset: usize,
}

impl<'a> TelemetryStream<'a> {
    /// A walk over `bytes` from offset 0.
    #[must_use]
    pub const fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, offset: 0 }
    }
}

impl Iterator for TelemetryStream<'_> {
    type Item = StreamItem;

    fn next(&mut self) -> Option<StreamItem> {
        let rest = self.bytes.get(self.offset..).filter(|rest| !rest.is_empty())?;
        let offset = self.offset;
        let item = match decode_telemetry(rest) {
            Ok((packet, len)) => StreamItem::Packet { offset, len, packet },
            Err(error) => {
                let starts_packet = |k: &usize| rest.get(*k..).is_some_and(|r| decode_telemetry(r).is_ok());
                let len = (1..rest.len()).find(starts_packet).unwrap_or(rest.len());
                StreamItem::Garbage { offset, len, error }
            }
        };
        let (StreamItem::Packet { len, .. } | StreamItem::Garbage { len, .. }) = item;
        self.offset += len;
        Some(item)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::super::tests::crc16_ccitt_false_bitwise;
    use super::super::{APID, CRC16};
    use super::*;
    use proptest::prelude::*;
    use std::string::ToString;
    use std::vec::Vec;

    fn header() -> TmHeader {
        TmHeader {
            sequence_count: SequenceCount::wrapping(0x1234),
            time: OnboardTime { seconds: 77, fraction: 0x4000 },
        }
    }

    fn pose_report() -> PoseTelemetry {
        PoseTelemetry {
            frame: 0x0A0B_0C0D,
            mode: Mode::Estimate,
            flags: StatusFlags::VOSPI_CRC | StatusFlags::VISIBLE_OVERRUN,
            pose: FixedPose { position_mm: [120, -40, 15_000], euler_urad: [1_000, -2_000, 3_141_593] },
            confidence: 52_428,
            cycles: StageCycles { capture: 1, decode: 0x0102_0304_0506_0708, fusion: 3, pose: u64::MAX },
        }
    }

    fn diagnostics() -> DiagnosticsTelemetry {
        DiagnosticsTelemetry {
            frame: 9,
            visible_crc32: 0x1111_1111,
            infrared_crc32: 0x2222_2222,
            fused_crc32: 0xDEAD_BEEF,
            logits_crc32: 0x0BAD_F00D,
            pmf_crc32: 0xFEED_FACE,
            raw_xy: [-128, 127],
            raw_z: -1,
            cycles: StageCycles { capture: 10, decode: 20, fusion: 30, pose: 40 },
        }
    }

    fn weights_check(n: usize) -> WeightsCheckTelemetry {
        let checks: Vec<BlobCheck> = (0..n)
            .map(|k| BlobCheck { blob: k as u8, expected_crc32: 0xC0DE_0000 + k as u32, computed_crc32: 0xC0DE_0000 })
            .collect();
        WeightsCheckTelemetry::new(&checks).unwrap()
    }

    /// One of each kind (weights checks of 0, 1 and all blobs).
    fn samples() -> Vec<TelemetryPacket> {
        [
            Telemetry::Pose(pose_report()),
            Telemetry::Diagnostics(diagnostics()),
            Telemetry::WeightsCheck(weights_check(0)),
            Telemetry::WeightsCheck(weights_check(1)),
            Telemetry::WeightsCheck(weights_check(MAX_BLOBS)),
        ]
        .into_iter()
        .map(|telemetry| TelemetryPacket { header: header(), telemetry })
        .collect()
    }

    fn encoded(p: &TelemetryPacket) -> Vec<u8> {
        let mut buf = [0u8; MAX_TELEMETRY_LEN];
        let n = encode_telemetry(p, &mut buf).unwrap();
        assert_eq!(n, p.encoded_len());
        buf[..n].to_vec()
    }

    fn recrc(bytes: &mut [u8]) {
        let n = bytes.len();
        let crc = CRC16.checksum(&bytes[..n - 2]);
        bytes[n - 2..].copy_from_slice(&crc.to_be_bytes());
    }

    #[test]
    fn known_answer_pose_report() {
        let p = TelemetryPacket { header: header(), telemetry: Telemetry::Pose(pose_report()) };
        // Every byte from CCSDS 133.0-B-2, ECSS-E-ST-70-41C and the table in
        // the module documentation, by hand.
        let id: u16 = (1 << 11) | APID; // version 0, TM, secondary header
        let psc: u16 = (0b11 << 14) | 0x1234;
        let data_len: u16 = 86 - 7;
        let mut expected = Vec::new();
        expected.extend_from_slice(&id.to_be_bytes());
        expected.extend_from_slice(&psc.to_be_bytes());
        expected.extend_from_slice(&data_len.to_be_bytes());
        expected.extend_from_slice(&[0x20, 200, 1, 0, 0, 0, 0]); // PUS-C, (200,1), counter 0, destination 0
        expected.extend_from_slice(&[0, 0, 0, 77, 0x40, 0x00]); // 77.25 s
        expected.extend_from_slice(&[0x0A, 0x0B, 0x0C, 0x0D, 1, 0x00, 0x44]); // frame, estimate, bits 2 and 6
        for v in [120i32, -40, 15_000, 1_000, -2_000, 3_141_593] {
            expected.extend_from_slice(&v.to_be_bytes());
        }
        expected.extend_from_slice(&[0xCC, 0xCC]); // 52428 = 0.8
        for v in [1u64, 0x0102_0304_0506_0708, 3, u64::MAX] {
            expected.extend_from_slice(&v.to_be_bytes());
        }
        let crc = crc16_ccitt_false_bitwise(&expected);
        expected.extend_from_slice(&crc.to_be_bytes());
        assert_eq!(expected.len(), 86);
        assert_eq!(&expected[..6], &[0x09, 0x50, 0xD2, 0x34, 0x00, 0x4F]);
        assert_eq!(encoded(&p), expected);
        assert_eq!(decode_telemetry(&expected), Ok((p, 86)));
        // A generic PUS reader agrees on the headers.
        let generic = PusTmReader::new(&expected, 6).unwrap();
        assert_eq!((generic.service_type_id(), generic.message_subtype_id()), (200, 1));
        assert_eq!(generic.timestamp(), &[0, 0, 0, 77, 0x40, 0x00]);
    }

    #[test]
    fn lengths_match_the_tables() {
        let lens: Vec<usize> = samples().iter().map(TelemetryPacket::encoded_len).collect();
        assert_eq!(lens, [86, 80, 22, 31, 94]);
        assert_eq!(MAX_TELEMETRY_LEN, 94);
        for p in samples() {
            let mut buf = [0u8; MAX_TELEMETRY_LEN];
            let n = encode_telemetry(&p, &mut buf).unwrap();
            // Every data byte was written by the kind's writer.
            let mut probe = [0u8; MAX_TELEMETRY_LEN];
            let mut w = Writer::new(&mut probe);
            match &p.telemetry {
                Telemetry::Pose(x) => x.write(&mut w),
                Telemetry::Diagnostics(x) => x.write(&mut w),
                Telemetry::WeightsCheck(x) => x.write(&mut w),
            }
            assert_eq!(w.written(), n - 21, "{}", p.telemetry.kind());
        }
    }

    #[test]
    fn every_kind_round_trips_with_trailing_bytes_left_alone() {
        for p in samples() {
            let mut bytes = encoded(&p);
            let n = bytes.len();
            assert_eq!(decode_telemetry(&bytes), Ok((p, n)));
            bytes.extend_from_slice(&[0xFF; 5]);
            assert_eq!(decode_telemetry(&bytes), Ok((p, n)));
        }
    }

    #[test]
    fn every_truncation_is_refused() {
        for p in samples() {
            let bytes = encoded(&p);
            for n in 0..bytes.len() {
                assert_eq!(
                    decode_telemetry(&bytes[..n]),
                    Err(DecodeError::Truncated),
                    "{} cut to {n}",
                    p.telemetry.kind()
                );
            }
        }
    }

    #[test]
    fn every_single_bit_flip_is_refused() {
        for p in samples() {
            let bytes = encoded(&p);
            for bit in 0..bytes.len() * 8 {
                let mut flipped = bytes.clone();
                flipped[bit / 8] ^= 1 << (bit % 8);
                // With the packet alone, or followed by more bytes (a flipped
                // length field then reaches into them).
                assert!(decode_telemetry(&flipped).is_err(), "{}: bit {bit}", p.telemetry.kind());
                flipped.extend_from_slice(&[0u8; 64]);
                assert!(decode_telemetry(&flipped).is_err(), "{}: bit {bit}, padded", p.telemetry.kind());
            }
        }
    }

    #[test]
    fn header_and_field_faults_are_named() {
        let good = encoded(&TelemetryPacket { header: header(), telemetry: Telemetry::Pose(pose_report()) });
        let with = |edit: &dyn Fn(&mut Vec<u8>)| {
            let mut bytes = good.clone();
            edit(&mut bytes);
            recrc(&mut bytes);
            decode_telemetry(&bytes).map(|_| ())
        };
        let header = |field| Err(DecodeError::Header(field));
        assert_eq!(with(&|b| b[0] |= 0xE0), header(HeaderField::CcsdsVersion));
        assert_eq!(with(&|b| b[0] |= 0x10), header(HeaderField::PacketType));
        assert_eq!(with(&|b| b[0] &= !0x08), header(HeaderField::SecondaryHeaderFlag));
        assert_eq!(with(&|b| b[2] &= 0xBF), header(HeaderField::SequenceFlags));
        assert_eq!(with(&|b| b[6] = 0x10), header(HeaderField::PusVersion));
        assert_eq!(with(&|b| b[6] = 0x70), header(HeaderField::PusVersion));
        assert_eq!(with(&|b| b[6] = 0x21), header(HeaderField::TimeReferenceStatus));
        assert_eq!(with(&|b| b[10] = 1), header(HeaderField::MessageTypeCounter));
        assert_eq!(with(&|b| b[11] = 1), header(HeaderField::DestinationId));
        assert_eq!(with(&|b| b[1] = 0x00), Err(DecodeError::WrongApid(0x100)));
        assert_eq!(with(&|b| b[7] = 3), Err(DecodeError::UnknownMessage { service: 3, subtype: 1 }));
        assert_eq!(with(&|b| b[8] = 2), Err(DecodeError::UnknownMessage { service: 200, subtype: 2 }));
        assert_eq!(with(&|b| b[8] = 4), Err(DecodeError::BadLength)); // pose-sized diagnostics
        assert_eq!(with(&|b| b[19 + 4] = 3), Err(DecodeError::BadArgument)); // mode 3
        assert_eq!(with(&|b| b[19 + 5] = 0x10), Err(DecodeError::BadArgument)); // reserved status bit 12
        // Length field beyond any packet, or short of the smallest.
        for data_len in [0u16, 13, 14, 88, 0xFFFF] {
            let mut bytes = good.clone();
            bytes[4..6].copy_from_slice(&data_len.to_be_bytes());
            assert_eq!(decode_telemetry(&bytes), Err(DecodeError::BadLength), "data length {data_len}");
        }
        assert_eq!(decode_telemetry(&[]), Err(DecodeError::Truncated));
        let mut bad_crc = good.clone();
        bad_crc[40] ^= 0x10;
        assert_eq!(decode_telemetry(&bad_crc), Err(DecodeError::Crc));
    }

    #[test]
    fn weights_check_counts_are_checked() {
        let good = encoded(&TelemetryPacket { header: header(), telemetry: Telemetry::WeightsCheck(weights_check(1)) });
        // Count 2 with one entry's bytes; count 9 (one more than allowed).
        for (count, error) in [(2, DecodeError::BadLength), (0, DecodeError::BadLength), (9, DecodeError::BadArgument)]
        {
            let mut bytes = good.clone();
            bytes[19] = count;
            recrc(&mut bytes);
            assert_eq!(decode_telemetry(&bytes), Err(error), "count {count}");
        }
        assert!(WeightsCheckTelemetry::new(&[BlobCheck::default(); MAX_BLOBS + 1]).is_none());
        let w = weights_check(3);
        assert_eq!(w.checks().len(), 3);
        assert!(!w.all_passed());
        assert!(w.checks()[0].passed() && !w.checks()[1].passed());
        assert!(weights_check(0).all_passed());
    }

    #[test]
    fn a_short_buffer_is_an_error_value() {
        for p in samples() {
            let needed = p.encoded_len();
            let mut buf = [0u8; MAX_TELEMETRY_LEN];
            for n in 0..needed {
                assert_eq!(encode_telemetry(&p, &mut buf[..n]), Err(EncodeError::BufferTooSmall { needed }));
            }
        }
    }

    #[test]
    fn the_stream_resynchronises_after_a_bad_packet() {
        let packets = samples();
        let mut stream = Vec::new();
        let mut starts = Vec::new();
        for p in &packets {
            starts.push(stream.len());
            stream.extend_from_slice(&encoded(p));
        }
        // Corrupt the second packet, and put two stray bytes after the fourth.
        stream[starts[1] + 30] ^= 0x01;
        stream.splice(starts[4]..starts[4], [0x09, 0x50]);
        stream.extend_from_slice(&[0x09]); // a truncated tail
        let items: Vec<StreamItem> = TelemetryStream::new(&stream).collect();
        let expected = [
            StreamItem::Packet { offset: starts[0], len: 86, packet: packets[0] },
            StreamItem::Garbage { offset: starts[1], len: 80, error: DecodeError::Crc },
            StreamItem::Packet { offset: starts[2], len: 22, packet: packets[2] },
            StreamItem::Packet { offset: starts[3], len: 31, packet: packets[3] },
            StreamItem::Garbage { offset: starts[4], len: 2, error: DecodeError::Header(HeaderField::SequenceFlags) },
            StreamItem::Packet { offset: starts[4] + 2, len: 94, packet: packets[4] },
            StreamItem::Garbage { offset: starts[4] + 96, len: 1, error: DecodeError::Truncated },
        ];
        assert_eq!(items, expected);
        assert_eq!(TelemetryStream::new(&[]).next(), None);
    }

    #[test]
    fn status_flags() {
        let flags = StatusFlags::VISIBLE_TRUNCATED | StatusFlags::WEIGHTS_CRC_MISMATCH;
        assert_eq!(flags.to_string(), "visible-truncated|weights-crc-mismatch");
        assert_eq!(StatusFlags::OK.to_string(), "ok");
        assert_eq!(StatusFlags::from_bits(0x0FFF).map(StatusFlags::bits), Some(0x0FFF));
        assert_eq!(StatusFlags::from_bits(0x1000), None);
        assert_eq!(StatusFlags::from_vospi_error(VospiError::Segment), StatusFlags::VOSPI_SEQUENCE);
        assert_eq!(StatusFlags::from_vospi_error(VospiError::Length), StatusFlags::INFRARED_TRUNCATED);
        assert_eq!(StatusFlags::NAMES.len(), StatusFlags::DEFINED.count_ones() as usize);
        let mut f = StatusFlags::OK;
        f |= StatusFlags::PIPELINE_ERROR;
        assert!(f.contains(StatusFlags::PIPELINE_ERROR) && !f.is_ok());
    }

    #[test]
    fn fixed_point_conversions_round_and_saturate() {
        let pose = Pose {
            translation: [0.1204, -0.0406, 15.0],
            euler: Euler { rx: 0.001, ry: -0.002, rz: core::f32::consts::PI },
        };
        let fixed = FixedPose::from_pose(&pose);
        assert_eq!(fixed.position_mm, [120, -41, 15_000]);
        assert_eq!(fixed.euler_urad, [1_000, -2_000, 3_141_593]);
        let back = fixed.to_pose();
        assert!((back.translation[2] - 15.0).abs() < 1e-6 && (back.euler.rz - core::f32::consts::PI).abs() < 1e-6);
        let wild = Pose { translation: [f32::NAN, 1e12, -1e12], euler: Euler { rx: f32::INFINITY, ry: 0.0, rz: 0.0 } };
        let fixed = FixedPose::from_pose(&wild);
        assert_eq!(fixed.position_mm, [0, i32::MAX, i32::MIN]);
        assert_eq!(fixed.euler_urad[0], i32::MAX);
        assert_eq!([0.0, 0.8, 1.0, 2.0, -1.0, f32::NAN].map(quantize_confidence), [0, 52_428, 65_535, 65_535, 0, 0]);
        assert_eq!(confidence_unit(65_535), 1.0);
        assert_eq!(Confidence(52_428).to_string(), "0.8000");
        assert_eq!(Confidence(65_535).to_string(), "1.0000");
    }

    #[test]
    fn display_is_one_line_of_key_values() {
        for p in samples() {
            let text = p.to_string();
            assert!(text.starts_with("seq=4660 time=77.250000 ") && !text.contains('\n'), "{text}");
        }
        let pose = TelemetryPacket { header: header(), telemetry: Telemetry::Pose(pose_report()) };
        assert_eq!(
            pose.to_string(),
            "seq=4660 time=77.250000 pose frame=168496141 mode=estimate status=visible-overrun|vospi-crc \
             position_mm=120,-40,15000 euler_urad=1000,-2000,3141593 confidence=0.8000 \
             cycles=capture:1,decode:72623859790382856,fusion:3,pose:18446744073709551615"
        );
    }

    fn any_cycles() -> impl Strategy<Value = StageCycles> {
        any::<[u64; 4]>().prop_map(|[capture, decode, fusion, pose]| StageCycles { capture, decode, fusion, pose })
    }

    fn any_telemetry() -> impl Strategy<Value = Telemetry> {
        let pose = (any::<u32>(), 0..3u8, 0..0x0400u16, any::<[i32; 6]>(), any::<u16>(), any_cycles()).prop_map(
            |(frame, mode, bits, [x, y, z, rx, ry, rz], confidence, cycles)| {
                Telemetry::Pose(PoseTelemetry {
                    frame,
                    mode: Mode::from_u8(mode).unwrap(),
                    flags: StatusFlags::from_bits(bits).unwrap(),
                    pose: FixedPose { position_mm: [x, y, z], euler_urad: [rx, ry, rz] },
                    confidence,
                    cycles,
                })
            },
        );
        let diagnostics = (any::<[u32; 6]>(), any::<[i8; 3]>(), any_cycles()).prop_map(|(c, [x, y, z], cycles)| {
            Telemetry::Diagnostics(DiagnosticsTelemetry {
                frame: c[0],
                visible_crc32: c[1],
                infrared_crc32: c[2],
                fused_crc32: c[3],
                logits_crc32: c[4],
                pmf_crc32: c[5],
                raw_xy: [x, y],
                raw_z: z,
                cycles,
            })
        });
        let weights = proptest::collection::vec(any::<(u8, u32, u32)>(), 0..=MAX_BLOBS).prop_map(|checks| {
            let checks: Vec<BlobCheck> = checks
                .into_iter()
                .map(|(blob, expected_crc32, computed_crc32)| BlobCheck { blob, expected_crc32, computed_crc32 })
                .collect();
            Telemetry::WeightsCheck(WeightsCheckTelemetry::new(&checks).unwrap())
        });
        prop_oneof![pose, diagnostics, weights]
    }

    fn any_packet() -> impl Strategy<Value = TelemetryPacket> {
        (any::<u16>(), any::<u32>(), any::<u16>(), any_telemetry()).prop_map(|(count, seconds, fraction, telemetry)| {
            TelemetryPacket {
                header: TmHeader {
                    sequence_count: SequenceCount::wrapping(count),
                    time: OnboardTime { seconds, fraction },
                },
                telemetry,
            }
        })
    }

    proptest! {
        #[test]
        fn arbitrary_packets_round_trip(p in any_packet()) {
            let bytes = encoded(&p);
            prop_assert_eq!(decode_telemetry(&bytes), Ok((p, bytes.len())));
        }

        #[test]
        fn edited_packets_decode_canonically(p in any_packet(), at: usize, value: u8) {
            let mut bytes = encoded(&p);
            let at = at % bytes.len();
            bytes[at] = value;
            recrc(&mut bytes);
            if let Ok((q, n)) = decode_telemetry(&bytes) {
                prop_assert_eq!(encoded(&q), bytes[..n].to_vec());
            }
        }

        #[test]
        fn streams_cover_their_bytes(packets in proptest::collection::vec(any_packet(), 0..6), junk in proptest::collection::vec(any::<u8>(), 0..40), at: usize) {
            let mut stream = Vec::new();
            for p in &packets {
                stream.extend_from_slice(&encoded(p));
            }
            let at = if stream.is_empty() { 0 } else { at % stream.len() };
            stream.splice(at..at, junk.iter().copied());
            let mut next = 0;
            for item in TelemetryStream::new(&stream) {
                let (StreamItem::Packet { offset, len, .. } | StreamItem::Garbage { offset, len, .. }) = item;
                prop_assert_eq!(offset, next);
                prop_assert!(len > 0);
                if let StreamItem::Packet { packet, .. } = item {
                    prop_assert_eq!(encoded(&packet), stream[offset..offset + len].to_vec());
                }
                next = offset + len;
            }
            prop_assert_eq!(next, stream.len());
            if junk.is_empty() {
                let decoded: Vec<TelemetryPacket> = TelemetryStream::new(&stream)
                    .filter_map(|item| match item { StreamItem::Packet { packet, .. } => Some(packet), StreamItem::Garbage { .. } => None })
                    .collect();
                prop_assert_eq!(decoded, packets);
            }
        }
    }
}
