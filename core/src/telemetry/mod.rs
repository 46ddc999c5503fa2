//! Telemetry (board → ground) and telecommands (ground → board) as CCSDS
//! space packets (CCSDS 133.0-B-2) with ECSS PUS-C secondary headers
//! (ECSS-E-ST-70-41C) and a CRC-16/CCITT-FALSE packet error control field.
//!
//! ## Guarantees
//!
//! - **`no_std`, no `alloc`.** Encoders write into the caller's slice and
//!   return the packet length; the only way they fail is
//!   [`EncodeError::BufferTooSmall`]. Every field type holds only values the
//!   wire can carry ([`SequenceCount`] is 14 bits, [`AckFlags`] 4 bits,
//!   [`StatusFlags`] has no reserved bits set, a [`WeightsCheckTelemetry`]
//!   at most [`MAX_BLOBS`] entries), so there is nothing else to refuse.
//! - **Total decoders.** [`decode_telecommand`] (board side) and
//!   [`decode_telemetry`] (ground side) take any byte string and return a
//!   value or a [`DecodeError`]; they never panic and never read outside the
//!   slice. Both are fuzzed (`fuzz/fuzz_targets/telecommand.rs`,
//!   `telemetry.rs`), and so is [`TelemetryStream`], the resynchronising
//!   walk over a downlinked byte stream that `orbpose tm decode` uses.
//! - **Canonical.** Nothing on the wire is ignored: a packet the decoders
//!   accept is, byte for byte, what the encoder writes for the decoded
//!   value. So decode → encode gives back the input, which the fuzzers
//!   check.
//! - **CRC-protected.** The last two bytes of every packet are the
//!   CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF, no reflection,
//!   no final XOR) of everything before them, as PUS prescribes; a packet
//!   is accepted only if it matches. This detects every single-bit error
//!   and every burst of up to 16 bits.
//! - **Deterministic.** Integer fields only, big-endian (network order, as
//!   CCSDS and PUS define it). Floating point appears only in the helpers
//!   that convert the core's `f32` pose to the packet's fixed-point units
//!   ([`FixedPose::from_pose`], [`quantize_confidence`]), through IEEE
//!   operations and `libm`, identical on every target.
//!
//! ## Decoding order
//!
//! Cheap checks come first so that a resynchronising scan rejects most
//! offsets on the first two bytes: primary header (CCSDS version 0, packet
//! type, secondary header flag, APID [`APID`], unsegmented), then the data
//! length field against the lengths our packets can have, then that many
//! bytes being present, then the CRC, then the PUS secondary header, the
//! (service, subtype) and the data field.
//!
//! ## Packets
//!
//! One application process, APID [`APID`] (`0x150`), sends all telemetry
//! and receives all telecommands; the packet type bit tells them apart.
//! Everything orbpose-specific is mission service [`SERVICE`] (200, in the
//! 128..=255 range ECSS leaves to missions), with request/report pairs on
//! consecutive subtypes ([`subtype`]):
//!
//! | subtype | kind | packet | data field |
//! |---|---|---|---|
//! | 1 | TM | pose report, one per processed frame | [`PoseTelemetry`], 65 bytes |
//! | 2 | TC | set mode | [`Mode`], 1 byte |
//! | 3 | TC | request a frame's diagnostics | frame `u32` ([`LAST_FRAME`] = the latest) |
//! | 4 | TM | diagnostics report (answers 3) | [`DiagnosticsTelemetry`], 59 bytes |
//! | 5 | TC | verify weights CRC | none |
//! | 6 | TM | weights check report (answers 5) | [`WeightsCheckTelemetry`], 1 + 9 n bytes |
//!
//! Every packet starts with the 6-byte primary header (bit fields most
//! significant first):
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 2 | version `000` · type (0 TM, 1 TC) · secondary header flag `1` · APID (11 bits) |
//! | 2 | 2 | sequence flags `11` (unsegmented) · sequence count (14 bits, the sender's) |
//! | 4 | 2 | data length = packet length − 7 |
//!
//! A **telemetry** packet continues with the 13-byte PUS-C TM secondary
//! header, then its data field and the CRC:
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 6 | 1 | PUS version `0010` · spacecraft time reference status `0000` |
//! | 7 | 1 | service type 200 |
//! | 8 | 1 | message subtype |
//! | 9 | 2 | message type counter, `0` (unused) |
//! | 11 | 2 | destination ID, `0` (ground) |
//! | 13 | 4 | time, CUC coarse: whole seconds since boot ([`OnboardTime`]) |
//! | 17 | 2 | time, CUC fine: 1/65536 s |
//! | 19 | n | data field |
//! | 19 + n | 2 | CRC-16/CCITT-FALSE of bytes 0 .. 19 + n |
//!
//! The time field is a CCSDS unsegmented time code (CCSDS 301.0-B-4) with 4
//! coarse and 2 fine octets and an implicit P-field, epoch = boot.
//!
//! A **telecommand** continues with the 5-byte PUS-C TC secondary header:
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 6 | 1 | PUS version `0010` · acknowledgement flags ([`AckFlags`]) |
//! | 7 | 1 | service type 200 |
//! | 8 | 1 | message subtype |
//! | 9 | 2 | source ID (the ground's; echoed in [`TcHeader`]) |
//! | 11 | n | application data |
//! | 11 + n | 2 | CRC-16/CCITT-FALSE of bytes 0 .. 11 + n |
//!
//! The data fields are tabled in [`tm`] and [`tc`]. The primary and
//! secondary headers are written and read by the
//! [`spacepackets`](https://docs.rs/spacepackets/0.19.0) crate
//! (`SpHeader`, `PusTmCreatorWithReservedSourceData`,
//! `PusTcCreatorWithReservedAppData`, `PusTmReader`, `PusTcReader`); this
//! module adds the length checks that make those readers safe on any input,
//! the checks they leave out (the TC reader does not look at the PUS version
//! nibble), and the data fields.

use core::fmt;
use core::num::NonZeroU32;

use spacepackets::{CcsdsPacket, PacketId, PacketSequenceControl, PacketType, SequenceFlags, SpHeader};

pub mod tc;
pub mod tm;
mod wire;

pub use tc::{
    AckFlags, LAST_FRAME, MAX_TELECOMMAND_LEN, TcHeader, Telecommand, TelecommandPacket, decode_telecommand,
    encode_telecommand,
};
pub use tm::{
    BlobCheck, DiagnosticsTelemetry, FixedPose, MAX_BLOBS, MAX_TELEMETRY_LEN, PoseTelemetry, StageCycles, StatusFlags,
    StreamItem, Telemetry, TelemetryPacket, TelemetryStream, TmHeader, WeightsCheckTelemetry, confidence_unit,
    decode_telemetry, encode_telemetry, quantize_confidence,
};

/// The APID of orbpose's application process: all its telemetry, all
/// telecommands to it. (Any 11-bit value but `0x7FF`, which CCSDS reserves
/// for idle packets; fixed at build time.)
pub const APID: u16 = 0x150;

/// The PUS service type of every orbpose packet: mission-specific.
pub const SERVICE: u8 = 200;

/// Message subtypes of service [`SERVICE`].
pub mod subtype {
    /// TM: [`super::PoseTelemetry`], one per processed frame.
    pub const POSE_REPORT: u8 = 1;
    /// TC: [`super::Telecommand::SetMode`].
    pub const SET_MODE: u8 = 2;
    /// TC: [`super::Telecommand::RequestDiagnostics`].
    pub const REQUEST_DIAGNOSTICS: u8 = 3;
    /// TM: [`super::DiagnosticsTelemetry`], the answer to subtype 3.
    pub const DIAGNOSTICS_REPORT: u8 = 4;
    /// TC: [`super::Telecommand::VerifyWeightsCrc`].
    pub const VERIFY_WEIGHTS_CRC: u8 = 5;
    /// TM: [`super::WeightsCheckTelemetry`], the answer to subtype 5.
    pub const WEIGHTS_CHECK_REPORT: u8 = 6;
}

/// Bytes of the CCSDS primary header.
pub const PRIMARY_HEADER_LEN: usize = spacepackets::CCSDS_HEADER_LEN;
/// Bytes of the packet error control field (the CRC) that ends every packet.
pub const CRC_LEN: usize = 2;

/// PUS version number of PUS-C (ECSS-E-ST-70-41C).
const PUS_C: u8 = 2;

/// The PUS packet error control: CRC-16/CCITT-FALSE (`CRC_16_IBM_3740` in
/// the `crc` catalogue).
const CRC16: crc::Crc<u16> = spacepackets::crc::CRC_CCITT_FALSE;

/// The 14-bit CCSDS packet sequence count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SequenceCount(u16);

impl SequenceCount {
    /// The largest count, after which it wraps to 0.
    pub const MAX: u16 = 0x3FFF;
    /// Count 0.
    pub const ZERO: Self = Self(0);

    /// `count`, if it fits in 14 bits.
    #[must_use]
    pub const fn new(count: u16) -> Option<Self> {
        if count <= Self::MAX { Some(Self(count)) } else { None }
    }

    /// The low 14 bits of `count`.
    #[must_use]
    pub const fn wrapping(count: u16) -> Self {
        Self(count & Self::MAX)
    }

    /// The count.
    #[must_use]
    pub const fn value(self) -> u16 {
        self.0
    }

    /// The count after this one (`MAX` is followed by 0).
    #[must_use]
    pub const fn wrapping_next(self) -> Self {
        Self::wrapping(self.0.wrapping_add(1))
    }
}

impl fmt::Display for SequenceCount {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(&self.0, f)
    }
}

/// Hands out consecutive sequence counts for the packets one sender emits.
#[derive(Debug, Clone, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SequenceCounter {
    next: SequenceCount,
}

impl SequenceCounter {
    /// A counter whose first count is 0.
    #[must_use]
    pub const fn new() -> Self {
        Self { next: SequenceCount::ZERO }
    }

    /// A counter whose first count is `first`.
    #[must_use]
    pub const fn starting_at(first: SequenceCount) -> Self {
        Self { next: first }
    }

    /// The count for the next packet; advances, wrapping after
    /// [`SequenceCount::MAX`].
    pub fn next_count(&mut self) -> SequenceCount {
        let count = self.next;
        self.next = count.wrapping_next();
        count
    }
}

/// On-board time since boot as a CCSDS unsegmented time code with 4 coarse
/// and 2 fine octets: `seconds + fraction / 65536` seconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct OnboardTime {
    /// Whole seconds since boot.
    pub seconds: u32,
    /// Fraction of a second in units of 1/65536 s.
    pub fraction: u16,
}

impl OnboardTime {
    /// Bytes on the wire.
    pub const LEN: usize = 6;

    /// The time of a free-running tick counter at `ticks_per_second`
    /// (truncated to 1/65536 s; seconds saturate at `u32::MAX`, 136 years).
    /// Integer-only.
    #[must_use]
    pub fn from_ticks(ticks: u64, ticks_per_second: NonZeroU32) -> Self {
        let hz = u64::from(ticks_per_second.get());
        let seconds = u32::try_from(ticks / hz).unwrap_or(u32::MAX);
        // ticks % hz < 2^32, so the shift stays below 2^48; the quotient is
        // below 2^16.
        let fraction = u16::try_from(((ticks % hz) << 16) / hz).unwrap_or(u16::MAX);
        Self { seconds, fraction }
    }

    /// Microseconds since boot (the fraction truncated).
    #[must_use]
    pub const fn as_micros(self) -> u64 {
        self.seconds as u64 * 1_000_000 + self.fraction_micros() as u64
    }

    /// The fraction in whole microseconds (0..1_000_000).
    const fn fraction_micros(self) -> u32 {
        ((self.fraction as u64 * 1_000_000) >> 16) as u32
    }

    fn to_bytes(self) -> [u8; Self::LEN] {
        let [a, b, c, d] = self.seconds.to_be_bytes();
        let [e, f] = self.fraction.to_be_bytes();
        [a, b, c, d, e, f]
    }

    fn from_bytes(bytes: [u8; Self::LEN]) -> Self {
        let [a, b, c, d, e, f] = bytes;
        Self { seconds: u32::from_be_bytes([a, b, c, d]), fraction: u16::from_be_bytes([e, f]) }
    }
}

impl fmt::Display for OnboardTime {
    /// Seconds with six decimals, e.g. `12.500000`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{:06}", self.seconds, self.fraction_micros())
    }
}

/// What the board is doing; set by [`Telecommand::SetMode`], reported in
/// every [`PoseTelemetry`]. The firmware implements the behaviour:
///
/// - `Standby` (0): cameras idle, no frames processed, no pose reports;
///   telecommands are still handled.
/// - `Estimate` (1): the frame loop runs; one pose report per frame.
/// - `Diagnostic` (2): as `Estimate`, and a diagnostics report follows every
///   pose report without being asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum Mode {
    /// Idle; telecommands only. The default: what a board boots into.
    #[default]
    Standby = 0,
    /// Estimate the pose of every frame.
    Estimate = 1,
    /// Estimate, and report diagnostics of every frame.
    Diagnostic = 2,
}

impl Mode {
    /// Every mode, by wire value.
    pub const ALL: [Self; 3] = [Self::Standby, Self::Estimate, Self::Diagnostic];

    /// The mode with wire value `value`.
    #[must_use]
    pub const fn from_u8(value: u8) -> Option<Self> {
        match value {
            0 => Some(Self::Standby),
            1 => Some(Self::Estimate),
            2 => Some(Self::Diagnostic),
            _ => None,
        }
    }

    /// The wire value.
    #[must_use]
    pub const fn as_u8(self) -> u8 {
        self as u8
    }

    /// Lower-case name (`standby`, `estimate`, `diagnostic`).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Standby => "standby",
            Self::Estimate => "estimate",
            Self::Diagnostic => "diagnostic",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a packet could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum EncodeError {
    /// The output slice is shorter than the packet.
    BufferTooSmall {
        /// Bytes the packet needs.
        needed: usize,
    },
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BufferTooSmall { needed } => write!(f, "packet buffer too small: {needed} bytes needed"),
        }
    }
}

impl core::error::Error for EncodeError {}

/// A header field that does not hold what orbpose sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum HeaderField {
    /// CCSDS packet version number is not 0.
    CcsdsVersion,
    /// A telemetry packet where a telecommand belongs, or the reverse.
    PacketType,
    /// The secondary header flag is clear (every orbpose packet has a PUS
    /// secondary header).
    SecondaryHeaderFlag,
    /// The packet is segmented (orbpose sends only unsegmented packets).
    SequenceFlags,
    /// The PUS version is not 2 (PUS-C).
    PusVersion,
    /// TM: the spacecraft time reference status is not 0.
    TimeReferenceStatus,
    /// TM: the message type counter is not 0.
    MessageTypeCounter,
    /// TM: the destination ID is not 0.
    DestinationId,
}

impl HeaderField {
    const fn name(self) -> &'static str {
        match self {
            Self::CcsdsVersion => "CCSDS version",
            Self::PacketType => "packet type",
            Self::SecondaryHeaderFlag => "secondary header flag",
            Self::SequenceFlags => "sequence flags",
            Self::PusVersion => "PUS version",
            Self::TimeReferenceStatus => "time reference status",
            Self::MessageTypeCounter => "message type counter",
            Self::DestinationId => "destination ID",
        }
    }
}

impl fmt::Display for HeaderField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why bytes are not an orbpose packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum DecodeError {
    /// Fewer bytes than a primary header, or than its data length field
    /// announces (an empty input included).
    Truncated,
    /// [`decode_telecommand`] only: bytes after the packet's end.
    TrailingBytes,
    /// A primary or secondary header field is not what orbpose sends.
    Header(HeaderField),
    /// Another application process's APID.
    WrongApid(u16),
    /// The packet length is not that of any orbpose packet, or not that of
    /// its (service, subtype); or a weights check report's length disagrees
    /// with its entry count.
    BadLength,
    /// The CRC-16 does not match.
    Crc,
    /// A (service, subtype) orbpose does not have in this direction.
    UnknownMessage {
        /// Service type.
        service: u8,
        /// Message subtype.
        subtype: u8,
    },
    /// A field out of range: an unknown mode, reserved status bits set, more
    /// than [`MAX_BLOBS`] weights check entries.
    BadArgument,
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Truncated => f.write_str("packet truncated"),
            Self::TrailingBytes => f.write_str("bytes after the end of the packet"),
            Self::Header(field) => write!(f, "{field} not as orbpose sends it"),
            Self::WrongApid(apid) => write!(f, "APID {apid:#05x} is not orbpose's ({APID:#05x})"),
            Self::BadLength => f.write_str("packet length wrong for its kind"),
            Self::Crc => f.write_str("CRC-16 mismatch"),
            Self::UnknownMessage { service, subtype } => write!(f, "unknown message type ({service},{subtype})"),
            Self::BadArgument => f.write_str("field out of range"),
        }
    }
}

impl core::error::Error for DecodeError {}

/// The CRC-16/CCITT-FALSE of `bytes`: the packet error control field that
/// the last two bytes of a packet carry (big-endian) for the bytes before
/// them. For tools and fuzzers that build or repair packets by hand.
#[must_use]
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// The primary header orbpose writes: `packet_type`, secondary header,
/// [`APID`], unsegmented, `count`. The data length is left 0; the
/// spacepackets creators fill it in.
fn primary_header(packet_type: PacketType, count: SequenceCount) -> SpHeader {
    let type_bit = match packet_type {
        PacketType::Tm => 0,
        PacketType::Tc => 1 << 12,
    };
    // `From<u16>` masks to the field widths; the values fit already.
    let id = PacketId::from(type_bit | (1 << 11) | APID);
    let psc = PacketSequenceControl::from(0xC000 | count.value());
    SpHeader::new(id, psc, 0)
}

/// One packet's bytes, framed by its primary header and CRC-checked.
struct Framed<'a> {
    header: SpHeader,
    /// Exactly the packet, CRC included.
    packet: &'a [u8],
}

/// Checks the primary header at the start of `bytes` (see "Decoding order"
/// above), that the packet length is within `min_len..=max_len`, that all
/// of it is there, and its CRC.
fn frame(bytes: &[u8], packet_type: PacketType, min_len: usize, max_len: usize) -> Result<Framed<'_>, DecodeError> {
    let (header, _) = SpHeader::from_be_bytes(bytes).map_err(|_| DecodeError::Truncated)?;
    if header.ccsds_version().value() != 0 {
        return Err(DecodeError::Header(HeaderField::CcsdsVersion));
    }
    if header.packet_type() != packet_type {
        return Err(DecodeError::Header(HeaderField::PacketType));
    }
    if !header.sec_header_flag() {
        return Err(DecodeError::Header(HeaderField::SecondaryHeaderFlag));
    }
    let apid = header.apid().value();
    if apid != APID {
        return Err(DecodeError::WrongApid(apid));
    }
    if header.sequence_flags() != SequenceFlags::Unsegmented {
        return Err(DecodeError::Header(HeaderField::SequenceFlags));
    }
    let len = header.packet_len();
    if !(min_len..=max_len).contains(&len) {
        return Err(DecodeError::BadLength);
    }
    let packet = bytes.get(..len).ok_or(DecodeError::Truncated)?;
    if CRC16.checksum(packet) != 0 {
        // Over the CRC field too: the residue of a matching packet is 0.
        return Err(DecodeError::Crc);
    }
    Ok(Framed { header, packet })
}

/// The PUS version nibble (byte 6), which the spacepackets TC reader does
/// not check.
fn pus_version(packet: &[u8]) -> Option<u8> {
    packet.get(PRIMARY_HEADER_LEN).map(|b| b >> 4)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::string::ToString;

    /// CRC-16/CCITT-FALSE bit by bit, written from its definition, to check
    /// the packets without trusting the `crc` crate that spacepackets uses.
    pub(super) fn crc16_ccitt_false_bitwise(bytes: &[u8]) -> u16 {
        let mut crc: u16 = 0xFFFF;
        for &byte in bytes {
            crc ^= u16::from(byte) << 8;
            for _ in 0..8 {
                crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x1021 } else { crc << 1 };
            }
        }
        crc
    }

    #[test]
    fn crc_is_ccitt_false() {
        // The catalogue check value of CRC-16/CCITT-FALSE (IBM-3740).
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
        assert_eq!(crc16_ccitt_false_bitwise(b"123456789"), 0x29B1);
        let independent = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);
        assert_eq!(independent.checksum(b"orbpose"), crc16_ccitt_false_bitwise(b"orbpose"));
    }

    #[test]
    fn sequence_counts_wrap_at_14_bits() {
        assert_eq!(SequenceCount::new(0x3FFF).map(SequenceCount::value), Some(0x3FFF));
        assert_eq!(SequenceCount::new(0x4000), None);
        assert_eq!(SequenceCount::wrapping(0xC005).value(), 5);
        let mut counter = SequenceCounter::starting_at(SequenceCount::wrapping(0x3FFE));
        let counts: [u16; 4] = core::array::from_fn(|_| counter.next_count().value());
        assert_eq!(counts, [0x3FFE, 0x3FFF, 0, 1]);
        assert_eq!(SequenceCounter::new().next_count(), SequenceCount::ZERO);
    }

    #[test]
    fn onboard_time_from_ticks() {
        let hz = NonZeroU32::new(1000).unwrap();
        let t = OnboardTime::from_ticks(12_500, hz);
        assert_eq!(t, OnboardTime { seconds: 12, fraction: 0x8000 });
        assert_eq!(t.to_string(), "12.500000");
        assert_eq!(t.as_micros(), 12_500_000);
        assert_eq!(OnboardTime::from_bytes(t.to_bytes()), t);
        assert_eq!(t.to_bytes(), [0, 0, 0, 12, 0x80, 0]);
        // The fraction truncates: 1 ms is 65.536 units.
        assert_eq!(OnboardTime::from_ticks(1, hz).fraction, 65);
        assert_eq!(OnboardTime::from_ticks(u64::MAX, NonZeroU32::MIN).seconds, u32::MAX);
        let max = OnboardTime { seconds: u32::MAX, fraction: u16::MAX };
        assert_eq!(max.to_string(), "4294967295.999984");
        let cycles = OnboardTime::from_ticks(u64::MAX, NonZeroU32::new(u32::MAX).unwrap());
        assert_eq!(cycles.seconds, u32::MAX);
    }

    #[test]
    fn modes_round_trip_their_wire_values() {
        for mode in Mode::ALL {
            assert_eq!(Mode::from_u8(mode.as_u8()), Some(mode));
        }
        assert_eq!(Mode::from_u8(3), None);
        assert_eq!(Mode::Diagnostic.to_string(), "diagnostic");
    }

    #[test]
    fn errors_display_one_line() {
        let all = [
            DecodeError::Truncated,
            DecodeError::TrailingBytes,
            DecodeError::Header(HeaderField::PusVersion),
            DecodeError::WrongApid(0x7FF),
            DecodeError::BadLength,
            DecodeError::Crc,
            DecodeError::UnknownMessage { service: 17, subtype: 1 },
            DecodeError::BadArgument,
        ];
        for e in all {
            let text = e.to_string();
            assert!(!text.is_empty() && !text.contains('\n'), "{text}");
        }
        assert_eq!(DecodeError::WrongApid(0x7FF).to_string(), "APID 0x7ff is not orbpose's (0x150)");
        assert_eq!(EncodeError::BufferTooSmall { needed: 86 }.to_string(), "packet buffer too small: 86 bytes needed");
    }
}
