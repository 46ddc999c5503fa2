//! Telecommands (ground → board): the board-side decoder and the encoder the
//! ground and the tests build them with.
//!
//! [`decode_telecommand`] is total: any byte string gives a
//! [`TelecommandPacket`] or a [`DecodeError`], never a panic or a read past
//! the slice. It takes exactly one packet: bytes after it are
//! [`DecodeError::TrailingBytes`]. An accepted packet is exactly what
//! [`encode_telecommand`] writes for the decoded value.
//!
//! Application data (after the 11 header bytes tabled in
//! [`crate::telemetry`], before the CRC):
//!
//! | subtype | command | bytes | application data | packet bytes |
//! |---|---|---|---|---|
//! | 2 | [`Telecommand::SetMode`] | 1 | [`Mode`] wire value (0 standby, 1 estimate, 2 diagnostic) | 14 |
//! | 3 | [`Telecommand::RequestDiagnostics`] | 4 | frame counter, `u32` ([`LAST_FRAME`]: the latest) | 17 |
//! | 5 | [`Telecommand::VerifyWeightsCrc`] | 0 | — | 13 |

use core::fmt;

use spacepackets::PacketType;
use spacepackets::ecss::MessageTypeId;
use spacepackets::ecss::tc::{
    GenericPusTcSecondaryHeader, PUC_TC_SECONDARY_HEADER_LEN, PusTcCreatorWithReservedAppData, PusTcReader,
    PusTcSecondaryHeader,
};

use super::wire::Writer;
use super::{
    CRC_LEN, DecodeError, EncodeError, Framed, HeaderField, Mode, PRIMARY_HEADER_LEN, PUS_C, SERVICE, SequenceCount,
    frame, primary_header, pus_version, subtype,
};

/// [`Telecommand::RequestDiagnostics`] for the latest processed frame.
pub const LAST_FRAME: u32 = u32::MAX;

/// Bytes before the application data.
const HEADERS_LEN: usize = PRIMARY_HEADER_LEN + PUC_TC_SECONDARY_HEADER_LEN;
/// The shortest telecommand ([`Telecommand::VerifyWeightsCrc`]).
const MIN_LEN: usize = HEADERS_LEN + CRC_LEN;
/// The longest telecommand ([`Telecommand::RequestDiagnostics`]).
pub const MAX_TELECOMMAND_LEN: usize = HEADERS_LEN + 4 + CRC_LEN;

/// What the ground asks the board to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Telecommand {
    /// Switch to this mode.
    SetMode(Mode),
    /// Send a [`super::DiagnosticsTelemetry`] of this frame ([`LAST_FRAME`]:
    /// the latest). The board keeps only the latest frame's diagnostics; the
    /// report's own `frame` field says which frame it describes.
    RequestDiagnostics {
        /// The frame counter of the frame asked about.
        frame: u32,
    },
    /// Recompute the CRC-32 of every weights blob and send a
    /// [`super::WeightsCheckTelemetry`].
    VerifyWeightsCrc,
}

impl Telecommand {
    /// Its message subtype under [`SERVICE`].
    #[must_use]
    pub const fn subtype(self) -> u8 {
        match self {
            Self::SetMode(_) => subtype::SET_MODE,
            Self::RequestDiagnostics { .. } => subtype::REQUEST_DIAGNOSTICS,
            Self::VerifyWeightsCrc => subtype::VERIFY_WEIGHTS_CRC,
        }
    }

    /// Bytes of its application data.
    const fn data_len(self) -> usize {
        match self {
            Self::SetMode(_) => 1,
            Self::RequestDiagnostics { .. } => 4,
            Self::VerifyWeightsCrc => 0,
        }
    }
}

impl fmt::Display for Telecommand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SetMode(mode) => write!(f, "set-mode {mode}"),
            Self::RequestDiagnostics { frame: LAST_FRAME } => f.write_str("request-diagnostics last"),
            Self::RequestDiagnostics { frame } => write!(f, "request-diagnostics frame={frame}"),
            Self::VerifyWeightsCrc => f.write_str("verify-weights-crc"),
        }
    }
}

/// The PUS-C acknowledgement flags of a telecommand (4 bits): which stages
/// of its execution the sender wants reported by PUS service 1 (request
/// verification, which the firmware may or may not implement; the decoder
/// only carries them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct AckFlags(u8);

impl AckFlags {
    /// No acknowledgement.
    pub const NONE: Self = Self(0);
    /// Acceptance (bit 3).
    pub const ACCEPTANCE: Self = Self(0b1000);
    /// Start of execution (bit 2).
    pub const START: Self = Self(0b0100);
    /// Progress of execution (bit 1).
    pub const PROGRESS: Self = Self(0b0010);
    /// Completion of execution (bit 0).
    pub const COMPLETION: Self = Self(0b0001);
    /// Every stage.
    pub const ALL: Self = Self(0b1111);

    /// The flags `bits`, if only the low 4 bits are set.
    #[must_use]
    pub const fn new(bits: u8) -> Option<Self> {
        if bits <= Self::ALL.0 { Some(Self(bits)) } else { None }
    }

    /// The 4 bits.
    #[must_use]
    pub const fn bits(self) -> u8 {
        self.0
    }

    /// Whether every flag of `other` is set here.
    #[must_use]
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    fn to_pus(self) -> spacepackets::ecss::tc::AckFlags {
        spacepackets::ecss::tc::AckFlags::builder()
            .with_acceptance(self.contains(Self::ACCEPTANCE))
            .with_start(self.contains(Self::START))
            .with_progress(self.contains(Self::PROGRESS))
            .with_completion(self.contains(Self::COMPLETION))
            .build()
    }

    fn from_pus(flags: spacepackets::ecss::tc::AckFlags) -> Self {
        let bit = |set: bool, flag: Self| if set { flag.0 } else { 0 };
        Self(
            bit(flags.acceptance(), Self::ACCEPTANCE)
                | bit(flags.start(), Self::START)
                | bit(flags.progress(), Self::PROGRESS)
                | bit(flags.completion(), Self::COMPLETION),
        )
    }
}

/// The header fields of a telecommand that the sender chooses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TcHeader {
    /// CCSDS packet sequence count.
    pub sequence_count: SequenceCount,
    /// PUS source ID: who sent it (echoed in verification reports).
    pub source_id: u16,
    /// Acknowledgements asked for.
    pub ack: AckFlags,
}

/// One telecommand packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct TelecommandPacket {
    /// Sender-chosen header fields.
    pub header: TcHeader,
    /// The command.
    pub command: Telecommand,
}

impl TelecommandPacket {
    /// Bytes of the encoded packet.
    #[must_use]
    pub const fn encoded_len(&self) -> usize {
        HEADERS_LEN + self.command.data_len() + CRC_LEN
    }
}

/// Writes `packet` to the front of `out`; returns its length
/// ([`TelecommandPacket::encoded_len`]).
pub fn encode_telecommand(packet: &TelecommandPacket, out: &mut [u8]) -> Result<usize, EncodeError> {
    let needed = packet.encoded_len();
    let command = packet.command;
    let secondary = PusTcSecondaryHeader::new(
        MessageTypeId::new(SERVICE, command.subtype()),
        packet.header.ack.to_pus(),
        packet.header.source_id,
    );
    let primary = primary_header(PacketType::Tc, packet.header.sequence_count);
    let mut creator = PusTcCreatorWithReservedAppData::new(out, primary, secondary, command.data_len(), true)
        .map_err(|_| EncodeError::BufferTooSmall { needed })?;
    let mut data = Writer::new(creator.app_data_mut());
    match command {
        Telecommand::SetMode(mode) => data.u8(mode.as_u8()),
        Telecommand::RequestDiagnostics { frame } => data.u32(frame),
        Telecommand::VerifyWeightsCrc => {}
    }
    Ok(creator.finalize())
}

/// The application data as exactly `N` bytes.
fn exact<const N: usize>(data: &[u8]) -> Result<[u8; N], DecodeError> {
    <[u8; N]>::try_from(data).map_err(|_| DecodeError::BadLength)
}

/// Decodes one telecommand that fills `bytes` exactly. Total; see the
/// module documentation and [`crate::telemetry`] for the order of checks.
pub fn decode_telecommand(bytes: &[u8]) -> Result<TelecommandPacket, DecodeError> {
    let Framed { header, packet } = frame(bytes, PacketType::Tc, MIN_LEN, MAX_TELECOMMAND_LEN)?;
    if bytes.len() > packet.len() {
        return Err(DecodeError::TrailingBytes);
    }
    if pus_version(packet) != Some(PUS_C) {
        return Err(DecodeError::Header(HeaderField::PusVersion));
    }
    // `frame` checked the length (at least MIN_LEN) and the CRC; the reader
    // only splits the fields.
    let reader = PusTcReader::new_no_checksum_verification(packet, true).map_err(|_| DecodeError::BadLength)?;
    let (service, subtype) = (reader.service_type_id(), reader.message_subtype_id());
    let data = reader.app_data();
    let command = match (service, subtype) {
        (SERVICE, subtype::SET_MODE) => {
            let [mode] = exact::<1>(data)?;
            Telecommand::SetMode(Mode::from_u8(mode).ok_or(DecodeError::BadArgument)?)
        }
        (SERVICE, subtype::REQUEST_DIAGNOSTICS) => {
            Telecommand::RequestDiagnostics { frame: u32::from_be_bytes(exact::<4>(data)?) }
        }
        (SERVICE, subtype::VERIFY_WEIGHTS_CRC) => {
            exact::<0>(data)?;
            Telecommand::VerifyWeightsCrc
        }
        _ => return Err(DecodeError::UnknownMessage { service, subtype }),
    };
    Ok(TelecommandPacket {
        header: TcHeader {
            sequence_count: SequenceCount::wrapping(header.psc.seq_count.value()),
            source_id: reader.source_id(),
            ack: AckFlags::from_pus(reader.ack_flags()),
        },
        command,
    })
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::super::tests::crc16_ccitt_false_bitwise;
    use super::super::{APID, CRC16};
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    fn packet(command: Telecommand) -> TelecommandPacket {
        TelecommandPacket {
            header: TcHeader { sequence_count: SequenceCount::wrapping(0x2A5), source_id: 0xBEEF, ack: AckFlags::ALL },
            command,
        }
    }

    fn encoded(p: &TelecommandPacket) -> Vec<u8> {
        let mut buf = [0u8; MAX_TELECOMMAND_LEN];
        let n = encode_telecommand(p, &mut buf).unwrap();
        assert_eq!(n, p.encoded_len());
        buf[..n].to_vec()
    }

    /// One of each command.
    fn samples() -> [TelecommandPacket; 4] {
        [
            packet(Telecommand::SetMode(Mode::Diagnostic)),
            packet(Telecommand::RequestDiagnostics { frame: 0x0102_0304 }),
            packet(Telecommand::RequestDiagnostics { frame: LAST_FRAME }),
            packet(Telecommand::VerifyWeightsCrc),
        ]
    }

    /// Rewrites the CRC after a deliberate change, so that the change is the
    /// only fault.
    fn recrc(bytes: &mut [u8]) {
        let n = bytes.len();
        let crc = CRC16.checksum(&bytes[..n - 2]);
        bytes[n - 2..].copy_from_slice(&crc.to_be_bytes());
    }

    #[test]
    fn known_answer_set_mode() {
        let p = TelecommandPacket {
            header: TcHeader { sequence_count: SequenceCount::wrapping(5), source_id: 0x1234, ack: AckFlags::ALL },
            command: Telecommand::SetMode(Mode::Estimate),
        };
        // The header fields computed by hand from CCSDS 133.0-B-2 and
        // ECSS-E-ST-70-41C, not by the encoder.
        let id: u16 = (1 << 12) | (1 << 11) | APID; // version 0, TC, secondary header, APID
        let psc: u16 = (0b11 << 14) | 5; // unsegmented, count 5
        let data_len: u16 = 14 - 7;
        let mut expected = Vec::new();
        expected.extend_from_slice(&id.to_be_bytes());
        expected.extend_from_slice(&psc.to_be_bytes());
        expected.extend_from_slice(&data_len.to_be_bytes());
        expected.extend_from_slice(&[(2 << 4) | 0b1111, 200, 2, 0x12, 0x34, 1]);
        let crc = crc16_ccitt_false_bitwise(&expected);
        expected.extend_from_slice(&crc.to_be_bytes());
        assert_eq!(&expected[..6], &[0x19, 0x50, 0xC0, 0x05, 0x00, 0x07]);
        assert_eq!(encoded(&p), expected);
        assert_eq!(decode_telecommand(&expected), Ok(p));
    }

    #[test]
    fn every_command_round_trips() {
        for p in samples() {
            assert_eq!(decode_telecommand(&encoded(&p)), Ok(p), "{}", p.command);
        }
    }

    #[test]
    fn every_truncation_is_refused() {
        for p in samples() {
            let bytes = encoded(&p);
            for n in 0..bytes.len() {
                assert_eq!(decode_telecommand(&bytes[..n]), Err(DecodeError::Truncated), "{} cut to {n}", p.command);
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
                assert!(decode_telecommand(&flipped).is_err(), "{}: bit {bit} flipped was accepted", p.command);
            }
        }
    }

    #[test]
    fn trailing_bytes_and_empty_input_are_refused() {
        let mut bytes = encoded(&packet(Telecommand::VerifyWeightsCrc));
        bytes.push(0);
        assert_eq!(decode_telecommand(&bytes), Err(DecodeError::TrailingBytes));
        assert_eq!(decode_telecommand(&[]), Err(DecodeError::Truncated));
    }

    #[test]
    fn header_faults_are_named() {
        let good = encoded(&packet(Telecommand::SetMode(Mode::Standby)));
        let with = |edit: &dyn Fn(&mut Vec<u8>)| {
            let mut bytes = good.clone();
            edit(&mut bytes);
            recrc(&mut bytes);
            decode_telecommand(&bytes)
        };
        let header = |field| Err(DecodeError::Header(field));
        assert_eq!(with(&|b| b[0] |= 0x20), header(HeaderField::CcsdsVersion));
        assert_eq!(with(&|b| b[0] &= !0x10), header(HeaderField::PacketType));
        assert_eq!(with(&|b| b[0] &= !0x08), header(HeaderField::SecondaryHeaderFlag));
        assert_eq!(with(&|b| b[2] &= 0x7F), header(HeaderField::SequenceFlags));
        assert_eq!(with(&|b| b[6] = (1 << 4) | (b[6] & 0xF)), header(HeaderField::PusVersion));
        assert_eq!(with(&|b| b[1] = 0x51), Err(DecodeError::WrongApid(0x151)));
        assert_eq!(with(&|b| b[0] = 0x1F), Err(DecodeError::WrongApid(0x750)));
        assert_eq!(with(&|b| b[7] = 17), Err(DecodeError::UnknownMessage { service: 17, subtype: 2 }));
        assert_eq!(with(&|b| b[8] = 1), Err(DecodeError::UnknownMessage { service: 200, subtype: 1 }));
        assert_eq!(with(&|b| b[11] = 3), Err(DecodeError::BadArgument));
        // The CRC alone.
        let mut bad_crc = good.clone();
        *bad_crc.last_mut().unwrap() ^= 0x80;
        assert_eq!(decode_telecommand(&bad_crc), Err(DecodeError::Crc));
    }

    #[test]
    fn lengths_are_checked_per_command() {
        // A set-mode command whose data field grew a byte (length field and
        // CRC consistent): wrong for its subtype.
        let good = encoded(&packet(Telecommand::SetMode(Mode::Standby)));
        let mut longer = good[..12].to_vec();
        longer.extend_from_slice(&[0, 0, 0]);
        longer[5] += 1;
        recrc(&mut longer);
        assert_eq!(decode_telecommand(&longer), Err(DecodeError::BadLength));
        // A length field beyond any telecommand, or below the headers.
        for data_len in [0u16, 4, 5, 11, 0xFFFF] {
            let mut bytes = good.clone();
            bytes[4..6].copy_from_slice(&data_len.to_be_bytes());
            assert_eq!(decode_telecommand(&bytes), Err(DecodeError::BadLength), "data length {data_len}");
        }
    }

    #[test]
    fn a_short_buffer_is_an_error_value() {
        for p in samples() {
            let mut buf = [0u8; MAX_TELECOMMAND_LEN];
            for n in 0..p.encoded_len() {
                let needed = p.encoded_len();
                assert_eq!(encode_telecommand(&p, &mut buf[..n]), Err(EncodeError::BufferTooSmall { needed }));
            }
        }
    }

    #[test]
    fn ack_flags_map_to_the_pus_bits() {
        for bits in 0..=15u8 {
            let flags = AckFlags::new(bits).unwrap();
            assert_eq!(flags.to_pus().raw_value().value(), bits);
            assert_eq!(AckFlags::from_pus(flags.to_pus()), flags);
        }
        assert_eq!(AckFlags::new(16), None);
        assert!(AckFlags::ALL.contains(AckFlags::START));
        assert!(!AckFlags::COMPLETION.contains(AckFlags::START));
    }

    fn any_command() -> impl Strategy<Value = Telecommand> {
        prop_oneof![
            (0..3u8).prop_map(|m| Telecommand::SetMode(Mode::from_u8(m).unwrap())),
            any::<u32>().prop_map(|frame| Telecommand::RequestDiagnostics { frame }),
            Just(Telecommand::VerifyWeightsCrc),
        ]
    }

    fn any_packet() -> impl Strategy<Value = TelecommandPacket> {
        (any::<u16>(), any::<u16>(), 0..16u8, any_command()).prop_map(|(count, source_id, ack, command)| {
            TelecommandPacket {
                header: TcHeader {
                    sequence_count: SequenceCount::wrapping(count),
                    source_id,
                    ack: AckFlags::new(ack).unwrap(),
                },
                command,
            }
        })
    }

    proptest! {
        #[test]
        fn arbitrary_packets_round_trip(p in any_packet()) {
            prop_assert_eq!(decode_telecommand(&encoded(&p)), Ok(p));
        }

        #[test]
        fn arbitrary_bytes_decode_canonically(bytes in proptest::collection::vec(any::<u8>(), 0..24), fix_crc: bool) {
            let mut bytes = bytes;
            if fix_crc && bytes.len() >= 2 {
                recrc(&mut bytes);
            }
            if let Ok(p) = decode_telecommand(&bytes) {
                prop_assert_eq!(encoded(&p), bytes);
            }
        }

        #[test]
        fn edited_packets_decode_canonically(p in any_packet(), at in 0..16usize, value: u8) {
            // One byte of a valid packet replaced, CRC repaired: refused, or
            // accepted and then exactly what the encoder writes.
            let mut bytes = encoded(&p);
            let at = at % bytes.len();
            bytes[at] = value;
            recrc(&mut bytes);
            if let Ok(q) = decode_telecommand(&bytes) {
                prop_assert_eq!(encoded(&q), bytes);
            }
        }
    }
}
