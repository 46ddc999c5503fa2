//! FLIR Lepton 3.x VoSPI: packet decoding and frame reassembly.
//!
//! A RAW14 packet is 164 bytes: a 16-bit ID, a 16-bit CRC, then 80
//! big-endian 16-bit pixels (one half of a 160-pixel row). IDs with
//! `id & 0x0F00 == 0x0F00` are discard packets. Otherwise the low 12 bits
//! are the packet number within the segment (0..60, or 0..61 with a
//! telemetry footer), and packet 20 carries the segment number (1..=4, 0 =
//! invalid segment) in the ID's top 4 bits. The CRC is CRC-16/XMODEM
//! (polynomial 0x1021, initial 0) over the whole packet with the CRC field
//! and the ID's top 4 bits set to zero.
//!
//! [`Reassembler`] takes packets in arrival order and yields a complete
//! 160×120 frame of 14-bit counts after the fourth segment. Anything out of
//! sequence (a lost or repeated packet, a bad CRC, a segment number out of
//! order) drops the frame in progress and resynchronises on the next
//! packet 0 of segment 1, as the Lepton datasheet prescribes; every such
//! event is reported as a value, none panics.

use core::fmt;

/// Bytes of one RAW14 packet.
pub const PACKET_LEN: usize = 164;
/// Pixels per frame row.
pub const WIDTH: usize = 160;
/// Rows per frame.
pub const HEIGHT: usize = 120;
/// Segments per frame.
pub const SEGMENTS: u8 = 4;
/// Video packets per segment (two per row, 30 rows).
pub const VIDEO_PACKETS: u16 = 60;

const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_XMODEM);

/// What went wrong with a packet or the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum VospiError {
    /// Not 164 bytes.
    Length,
    /// The CRC does not match.
    Crc,
    /// A packet number beyond the segment.
    PacketNumber,
    /// A packet arrived out of sequence: the frame in progress is dropped.
    Sequence,
    /// Packet 20 named segment 0 (invalid) or a segment out of order.
    Segment,
}

impl fmt::Display for VospiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Length => "VoSPI packet is not 164 bytes",
            Self::Crc => "VoSPI packet CRC mismatch",
            Self::PacketNumber => "VoSPI packet number out of range",
            Self::Sequence => "VoSPI packet out of sequence; resynchronising",
            Self::Segment => "VoSPI segment number invalid or out of order",
        })
    }
}

impl core::error::Error for VospiError {}

/// One decoded packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Packet<'a> {
    /// A discard packet (no data).
    Discard,
    /// A video (or telemetry) packet.
    Video {
        /// Packet number within its segment.
        number: u16,
        /// For packet 20: the segment number from the ID's top 4 bits.
        segment: Option<u8>,
        /// 160 payload bytes: 80 big-endian pixels.
        payload: &'a [u8],
    },
}

/// CRC of a packet as VoSPI defines it.
#[must_use]
pub fn packet_crc(bytes: &[u8]) -> u16 {
    let mut digest = CRC16.digest();
    let (head, rest) = bytes.split_at(bytes.len().min(4));
    let masked = [head.first().map_or(0, |b| b & 0x0F), head.get(1).copied().unwrap_or(0), 0, 0];
    digest.update(masked.get(..head.len()).unwrap_or(&[]));
    digest.update(rest);
    digest.finalize()
}

/// Decodes and CRC-checks one packet. `max_packets` is 60, or 61 with the
/// telemetry footer enabled.
pub fn parse_packet(bytes: &[u8], max_packets: u16) -> Result<Packet<'_>, VospiError> {
    let [id_hi, id_lo, crc_hi, crc_lo] = match bytes.get(..4) {
        Some(&[a, b, c, d]) if bytes.len() == PACKET_LEN => [a, b, c, d],
        _ => return Err(VospiError::Length),
    };
    let id = u16::from_be_bytes([id_hi, id_lo]);
    if id & 0x0F00 == 0x0F00 {
        return Ok(Packet::Discard);
    }
    if packet_crc(bytes) != u16::from_be_bytes([crc_hi, crc_lo]) {
        return Err(VospiError::Crc);
    }
    let number = id & 0x0FFF;
    if number >= max_packets {
        return Err(VospiError::PacketNumber);
    }
    let segment = (number == 20).then_some((id >> 12) as u8);
    Ok(Packet::Video { number, segment, payload: bytes.get(4..).unwrap_or(&[]) })
}

/// Writes segment `segment` (1..=4) of a 160×120 frame of 14-bit counts as
/// the camera sends it: [`VIDEO_PACKETS`] packets of [`PACKET_LEN`] bytes
/// (ID, CRC, 80 big-endian pixels), the segment number in packet 20's ID.
/// For simulators and tests; [`Reassembler`] reads it back.
///
/// # Errors
/// [`VospiError::Segment`] for a segment outside 1..=4,
/// [`VospiError::Length`] unless `out` holds exactly one segment.
pub fn write_segment(frame: &[u16; WIDTH * HEIGHT], segment: u8, out: &mut [u8]) -> Result<(), VospiError> {
    if segment == 0 || segment > SEGMENTS {
        return Err(VospiError::Segment);
    }
    if out.len() != usize::from(VIDEO_PACKETS) * PACKET_LEN {
        return Err(VospiError::Length);
    }
    let rows = usize::from(segment - 1) * (HEIGHT / usize::from(SEGMENTS));
    for (number, packet) in (0u16..).zip(out.chunks_exact_mut(PACKET_LEN)) {
        let mut id = number;
        if number == 20 {
            id |= u16::from(segment) << 12;
        }
        let start = (rows + usize::from(number / 2)) * WIDTH + usize::from(number % 2) * (WIDTH / 2);
        let (head, payload) = packet.split_at_mut(4);
        for (dst, px) in payload.chunks_exact_mut(2).zip(frame.iter().skip(start)) {
            dst.copy_from_slice(&(px & 0x3FFF).to_be_bytes());
        }
        head.copy_from_slice(&[(id >> 8) as u8, id as u8, 0, 0]);
        let crc = packet_crc(packet);
        if let Some(c) = packet.get_mut(2..4) {
            c.copy_from_slice(&crc.to_be_bytes());
        }
    }
    Ok(())
}

/// What a pushed packet did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// Accepted (or a discard packet); the frame is not complete yet.
    Pending,
    /// The fourth segment completed a frame, now in [`Reassembler::frame`].
    Frame,
}

/// Reassembles segments into 160×120 frames of 14-bit counts.
#[derive(Debug, Clone)]
pub struct Reassembler {
    frame: [u16; WIDTH * HEIGHT],
    max_packets: u16,
    /// The packet expected next, or `None` while waiting for packet 0.
    next: Option<u16>,
    /// Segment being received (1..=4), once packet 20 named it.
    segment: u8,
    /// Segments completed in this frame.
    done: u8,
}

impl Reassembler {
    /// A reassembler; `telemetry_footer` when the camera appends telemetry
    /// packets 60 (61 packets per segment, ignored here).
    #[must_use]
    pub const fn new(telemetry_footer: bool) -> Self {
        Self {
            frame: [0; WIDTH * HEIGHT],
            max_packets: if telemetry_footer { VIDEO_PACKETS + 1 } else { VIDEO_PACKETS },
            next: None,
            segment: 0,
            done: 0,
        }
    }

    /// The last complete frame (row-major counts).
    #[must_use]
    pub fn frame(&self) -> &[u16; WIDTH * HEIGHT] {
        &self.frame
    }

    /// Drops any frame in progress and waits for the next packet 0 of
    /// segment 1 (after the link lost packets the caller knows of, e.g. a
    /// capture timeout).
    pub fn reset(&mut self) {
        self.resync();
    }

    fn resync(&mut self) {
        self.next = None;
        self.segment = 0;
        self.done = 0;
    }

    /// Takes the next packet off the wire.
    pub fn push(&mut self, bytes: &[u8]) -> Result<Progress, VospiError> {
        let (number, segment, payload) = match parse_packet(bytes, self.max_packets) {
            Ok(Packet::Discard) => return Ok(Progress::Pending),
            Ok(Packet::Video { number, segment, payload }) => (number, segment, payload),
            Err(e) => {
                self.resync();
                return Err(e);
            }
        };
        match self.next {
            None if number != 0 => return Ok(Progress::Pending), // waiting for a segment start
            Some(n) if n != number => {
                self.resync();
                return Err(VospiError::Sequence);
            }
            _ => {}
        }
        if let Some(s) = segment {
            // Segments must come 1, 2, 3, 4; a new frame may start at 1.
            if s == 0 || s > SEGMENTS || s != self.done + 1 {
                self.resync();
                return Err(VospiError::Segment);
            }
            self.segment = s;
        }
        if number < VIDEO_PACKETS {
            // Rows of this segment: 30 rows, two packets each. Packets 0..20
            // arrive before the segment number is known; they are written
            // where segment `done + 1` puts them, which packet 20 confirms.
            let seg = u16::from(self.done);
            let row = usize::from(seg * 30 + number / 2);
            let col = usize::from(number % 2) * (WIDTH / 2);
            let start = row * WIDTH + col;
            if let Some(dst) = self.frame.get_mut(start..start + WIDTH / 2) {
                for (d, px) in dst.iter_mut().zip(payload.chunks_exact(2)) {
                    if let [hi, lo] = px {
                        *d = u16::from_be_bytes([*hi, *lo]) & 0x3FFF;
                    }
                }
            }
        }
        let last = self.max_packets - 1;
        if number == last {
            self.next = None;
            self.done += 1;
            if self.done == SEGMENTS {
                self.resync();
                return Ok(Progress::Frame);
            }
        } else {
            self.next = Some(number + 1);
        }
        Ok(Progress::Pending)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec::Vec;

    /// A packet with `id` and pixels `value(i)`, its CRC filled in.
    fn packet(id: u16, value: impl Fn(usize) -> u16) -> [u8; PACKET_LEN] {
        let mut p = [0u8; PACKET_LEN];
        p[..2].copy_from_slice(&id.to_be_bytes());
        for i in 0..80 {
            p[4 + 2 * i..6 + 2 * i].copy_from_slice(&value(i).to_be_bytes());
        }
        let crc = packet_crc(&p);
        p[2..4].copy_from_slice(&crc.to_be_bytes());
        p
    }

    /// Every packet of one frame; pixel = (row * 160 + col) % 16384.
    fn frame_packets() -> Vec<[u8; PACKET_LEN]> {
        let mut out = Vec::new();
        for seg in 0..4u16 {
            for n in 0..60u16 {
                let id = if n == 20 { ((seg + 1) << 12) | n } else { n };
                let row = usize::from(seg * 30 + n / 2);
                let col0 = usize::from(n % 2) * 80;
                out.push(packet(id, |i| ((row * 160 + col0 + i) % 16384) as u16));
            }
        }
        out
    }

    #[test]
    fn written_segments_are_the_packets_the_camera_sends_and_reassemble() {
        let mut frame = [0u16; WIDTH * HEIGHT];
        for (i, px) in frame.iter_mut().enumerate() {
            *px = (i % 16384) as u16;
        }
        // Byte for byte the packets built independently above.
        let expected = frame_packets();
        let mut r = Reassembler::new(false);
        let mut segment = std::vec![0u8; usize::from(VIDEO_PACKETS) * PACKET_LEN];
        for s in 1..=SEGMENTS {
            write_segment(&frame, s, &mut segment).unwrap();
            for (n, packet) in segment.chunks_exact(PACKET_LEN).enumerate() {
                assert_eq!(packet, &expected[usize::from(s - 1) * 60 + n][..], "segment {s} packet {n}");
                let progress = r.push(packet).unwrap();
                assert_eq!(progress == Progress::Frame, s == SEGMENTS && n == 59);
            }
        }
        assert_eq!(r.frame(), &frame);
        assert_eq!(write_segment(&frame, 0, &mut segment), Err(VospiError::Segment));
        assert_eq!(write_segment(&frame, 1, &mut segment[1..]), Err(VospiError::Length));
    }

    #[test]
    fn crc_is_xmodem() {
        // The standard check value of CRC-16/XMODEM.
        assert_eq!(CRC16.checksum(b"123456789"), 0x31C3);
        // The ID's top nibble does not enter the CRC.
        let a = packet(0x0014, |_| 7);
        let mut b = a;
        b[0] |= 0x30;
        assert_eq!(packet_crc(&a), packet_crc(&b));
    }

    #[test]
    fn a_clean_stream_gives_frames() -> Result<(), VospiError> {
        let mut r = Reassembler::new(false);
        let packets = frame_packets();
        for _ in 0..2 {
            for (k, p) in packets.iter().enumerate() {
                let progress = r.push(p)?;
                assert_eq!(progress == Progress::Frame, k == packets.len() - 1, "packet {k}");
                // Discard packets may come between any two packets.
                assert_eq!(r.push(&packet(0x0F00, |_| 0))?, Progress::Pending);
            }
            for (i, &v) in r.frame().iter().enumerate() {
                assert_eq!(usize::from(v), i % 16384, "pixel {i}");
            }
        }
        Ok(())
    }

    #[test]
    fn corruption_loss_and_disorder_are_errors_then_resync() -> Result<(), VospiError> {
        let packets = frame_packets();
        let mut r = Reassembler::new(false);
        let mut bad = packets[5];
        bad[100] ^= 1;
        for p in &packets[..5] {
            r.push(p)?;
        }
        assert_eq!(r.push(&bad), Err(VospiError::Crc));
        // Lost packet: 7 after 5.
        let mut r2 = Reassembler::new(false);
        for p in &packets[..6] {
            r2.push(p)?;
        }
        assert_eq!(r2.push(&packets[7]), Err(VospiError::Sequence));
        // Segment 2 where segment 1 belongs.
        let mut r3 = Reassembler::new(false);
        for p in &packets[60..80] {
            r3.push(p)?;
        }
        assert_eq!(r3.push(&packets[80]), Err(VospiError::Segment));
        // After any of these, the next whole frame comes through.
        for r in [&mut r, &mut r2, &mut r3] {
            let last = packets.iter().map(|p| r.push(p)).last();
            assert_eq!(last, Some(Ok(Progress::Frame)));
        }
        assert_eq!(r.push(&[0u8; 10]), Err(VospiError::Length));
        assert_eq!(Reassembler::new(false).push(&packet(61, |_| 0)), Err(VospiError::PacketNumber));
        Ok(())
    }
}
