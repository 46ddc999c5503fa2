//! Arbitrary bytes as a telecommand, through the board-side decoder. Nothing
//! may panic or read out of bounds, and a packet that decodes must be
//! canonical: re-encoding the value gives back exactly the input, which
//! decodes to the same value again.
//!
//! The first byte steers the rest towards the checks behind the cheap ones:
//! bit 0 writes orbpose's TC packet ID (type TC, secondary header, APID) and
//! the unsegmented flags over the primary header, bit 1 sets the data length
//! field to the input's length, bit 2 repairs the CRC. With all three the
//! fuzzer works on the PUS secondary header and the application data.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orbpose_core::telemetry::{APID, MAX_TELECOMMAND_LEN, crc16, decode_telecommand, encode_telecommand};

fuzz_target!(|data: &[u8]| {
    let Some((&steer, rest)) = data.split_first() else { return };
    let mut bytes = rest.to_vec();
    if steer & 1 != 0 && bytes.len() >= 3 {
        bytes[..2].copy_from_slice(&((1 << 12) | (1 << 11) | APID).to_be_bytes());
        bytes[2] |= 0xC0;
    }
    if steer & 2 != 0 && bytes.len() >= 7 {
        let data_len = u16::try_from(bytes.len() - 7).unwrap_or(u16::MAX);
        bytes[4..6].copy_from_slice(&data_len.to_be_bytes());
    }
    if steer & 4 != 0 && bytes.len() >= 2 {
        let n = bytes.len();
        let crc = crc16(&bytes[..n - 2]);
        bytes[n - 2..].copy_from_slice(&crc.to_be_bytes());
    }
    if let Ok(packet) = decode_telecommand(&bytes) {
        let mut buf = [0u8; MAX_TELECOMMAND_LEN];
        let n = encode_telecommand(&packet, &mut buf).expect("a decoded telecommand re-encodes");
        assert_eq!(&buf[..n], &bytes[..], "decode then encode changed the bytes of {packet:?}");
        assert_eq!(decode_telecommand(&buf[..n]), Ok(packet));
    }
});
