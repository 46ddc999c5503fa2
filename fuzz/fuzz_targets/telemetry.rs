//! Arbitrary bytes through the ground-side telemetry decoder, alone and as a
//! downlinked stream walked the way `orbpose tm decode` walks it. Nothing
//! may panic or read out of bounds. A packet that decodes must be canonical
//! (re-encoding gives back exactly its bytes, which decode to the same
//! value); the stream's items must cover the input exactly, in order, each
//! packet item re-decoding at its offset.
//!
//! The first byte steers the rest towards the checks behind the cheap ones,
//! on the first packet: bit 0 writes orbpose's TM packet ID and the
//! unsegmented flags over its primary header; bit 1 gives it the length
//! field, PUS-C secondary header and (service, subtype) of the report kind
//! that bits 3..=7 pick (pose, diagnostics, or a weights check of 0..=8
//! blobs), leaving the time and the data field to the fuzzer; bit 2
//! repairs its CRC.
#![no_main]

use libfuzzer_sys::fuzz_target;
use orbpose_core::telemetry::{
    APID, MAX_TELEMETRY_LEN, SERVICE, StreamItem, TelemetryStream, crc16, decode_telemetry, encode_telemetry, subtype,
};

/// Subtype, packet length and blob count of the report kind `kind` picks.
fn kind(kind: u8) -> (u8, usize, Option<u8>) {
    match kind % 3 {
        0 => (subtype::POSE_REPORT, 86, None),
        1 => (subtype::DIAGNOSTICS_REPORT, 80, None),
        _ => {
            let blobs = (kind / 3) % 9;
            (subtype::WEIGHTS_CHECK_REPORT, 22 + 9 * usize::from(blobs), Some(blobs))
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&steer, rest)) = data.split_first() else { return };
    let mut bytes = rest.to_vec();
    if steer & 1 != 0 && bytes.len() >= 3 {
        bytes[..2].copy_from_slice(&((1 << 11) | APID).to_be_bytes());
        bytes[2] |= 0xC0;
    }
    let mut packet_len = bytes.len().min(MAX_TELEMETRY_LEN);
    let (subtype, len, blobs) = kind(steer >> 3);
    if steer & 2 != 0 && bytes.len() >= len {
        bytes[4..6].copy_from_slice(&u16::try_from(len - 7).unwrap_or(0).to_be_bytes());
        bytes[6..13].copy_from_slice(&[0x20, SERVICE, subtype, 0, 0, 0, 0]);
        if let Some(blobs) = blobs {
            bytes[19] = blobs;
        }
        packet_len = len;
    }
    if steer & 4 != 0 && packet_len >= 2 {
        let crc = crc16(&bytes[..packet_len - 2]);
        bytes[packet_len - 2..packet_len].copy_from_slice(&crc.to_be_bytes());
    }

    if let Ok((packet, len)) = decode_telemetry(&bytes) {
        assert!(len <= bytes.len());
        let mut buf = [0u8; MAX_TELEMETRY_LEN];
        let n = encode_telemetry(&packet, &mut buf).expect("a decoded packet re-encodes");
        assert_eq!(&buf[..n], &bytes[..len], "decode then encode changed the bytes of {packet:?}");
        assert_eq!(decode_telemetry(&buf[..n]), Ok((packet, n)));
    }

    let mut next = 0;
    for item in TelemetryStream::new(&bytes) {
        let (StreamItem::Packet { offset, len, .. } | StreamItem::Garbage { offset, len, .. }) = item;
        assert_eq!(offset, next, "items must be contiguous");
        assert!(len > 0, "an item must consume bytes");
        if let StreamItem::Packet { packet, .. } = item {
            assert_eq!(decode_telemetry(&bytes[offset..]), Ok((packet, len)));
        }
        next = offset + len;
    }
    assert_eq!(next, bytes.len(), "the items must cover the input");
});
