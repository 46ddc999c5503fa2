//! Visible-camera pixel formats to RGB888, total: a buffer of the wrong
//! length is an error value, every byte pattern decodes.
//!
//! - **RGB565**, as a parallel camera interface delivers it from an
//!   OV5640/OV2640: two bytes a pixel, most significant byte first
//!   ([`ByteOrder::BigEndian`]) unless the sensor is set to swap them.
//!   5- and 6-bit fields expand to 8 bits by bit replication, so 0 and full
//!   scale map exactly to 0 and 255.
//! - **YUV422** in YUYV order (`Y0 U Y1 V` for two pixels), full-range
//!   BT.601 (JFIF), in 16.16 fixed point:
//!   `R = Y + 1.402 (V − 128)`, `G = Y − 0.344136 (U − 128) − 0.714136 (V − 128)`,
//!   `B = Y + 1.772 (U − 128)`, each rounded and clamped to 0..=255.

use core::fmt;

/// Why a frame could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum FrameError {
    /// Source and destination disagree on the pixel count, or a YUV422
    /// line has an odd number of pixels.
    Length,
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Length => f.write_str("frame buffer lengths do not match the pixel format"),
        }
    }
}

impl core::error::Error for FrameError {}

/// Byte order of a 16-bit pixel on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ByteOrder {
    /// Most significant byte first.
    BigEndian,
    /// Least significant byte first.
    LittleEndian,
}

/// RGB565 (`src`, 2 bytes a pixel) to interleaved RGB888 (`out`, 3 bytes a
/// pixel).
pub fn rgb565_to_rgb888(src: &[u8], order: ByteOrder, out: &mut [u8]) -> Result<(), FrameError> {
    if !src.len().is_multiple_of(2) || src.len() / 2 * 3 != out.len() {
        return Err(FrameError::Length);
    }
    for (px, rgb) in src.chunks_exact(2).zip(out.chunks_exact_mut(3)) {
        let (Some(&a), Some(&b)) = (px.first(), px.get(1)) else { continue };
        let v = match order {
            ByteOrder::BigEndian => u16::from_be_bytes([a, b]),
            ByteOrder::LittleEndian => u16::from_le_bytes([a, b]),
        };
        let (r5, g6, b5) = ((v >> 11) as u8, ((v >> 5) & 0x3F) as u8, (v & 0x1F) as u8);
        if let [r, g, bl] = rgb {
            *r = (r5 << 3) | (r5 >> 2);
            *g = (g6 << 2) | (g6 >> 4);
            *bl = (b5 << 3) | (b5 >> 2);
        }
    }
    Ok(())
}

/// Interleaved RGB888 (`src`) to RGB565 (`out`, 2 bytes a pixel), keeping
/// each channel's top bits: what a camera set to RGB565 sends for that
/// image (simulators and tests use it; [`rgb565_to_rgb888`] inverts it up
/// to the dropped low bits).
pub fn rgb888_to_rgb565(src: &[u8], order: ByteOrder, out: &mut [u8]) -> Result<(), FrameError> {
    if !src.len().is_multiple_of(3) || src.len() / 3 * 2 != out.len() {
        return Err(FrameError::Length);
    }
    for (rgb, px) in src.chunks_exact(3).zip(out.chunks_exact_mut(2)) {
        let [r, g, b] = [rgb.first(), rgb.get(1), rgb.get(2)].map(|c| u16::from(c.copied().unwrap_or(0)));
        let v = ((r >> 3) << 11) | ((g >> 2) << 5) | (b >> 3);
        let bytes = match order {
            ByteOrder::BigEndian => v.to_be_bytes(),
            ByteOrder::LittleEndian => v.to_le_bytes(),
        };
        px.copy_from_slice(&bytes);
    }
    Ok(())
}

/// Full-range BT.601 YCbCr to RGB, 16.16 fixed point.
fn ycbcr(y: u8, u: u8, v: u8) -> [u8; 3] {
    const ONE: i32 = 1 << 16;
    let (y, u, v) = (i32::from(y) * ONE, i32::from(u) - 128, i32::from(v) - 128);
    // Coefficients rounded to 16.16: 1.402, 0.344136, 0.714136, 1.772.
    let (rv, gu, gv, bu) = (91_881, 22_554, 46_802, 116_130);
    let half = ONE / 2;
    let clamp = |x: i32| ((x + half) >> 16).clamp(0, 255) as u8;
    [clamp(y + rv * v), clamp(y - gu * u - gv * v), clamp(y + bu * u)]
}

/// YUYV 4:2:2 (`src`, 2 bytes a pixel, pixels in pairs) to RGB888.
pub fn yuv422_to_rgb888(src: &[u8], out: &mut [u8]) -> Result<(), FrameError> {
    if !src.len().is_multiple_of(4) || src.len() / 2 * 3 != out.len() {
        return Err(FrameError::Length);
    }
    for (quad, rgb) in src.chunks_exact(4).zip(out.chunks_exact_mut(6)) {
        if let ([y0, u, y1, v], [r0, g0, b0, r1, g1, b1]) = (quad, rgb) {
            [*r0, *g0, *b0] = ycbcr(*y0, *u, *v);
            [*r1, *g1, *b1] = ycbcr(*y1, *u, *v);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb565_encoding_round_trips_to_the_top_bits() -> Result<(), FrameError> {
        let src: [u8; 12] = [255, 0, 0, 0, 255, 0, 0, 0, 255, 132, 130, 132];
        let mut words = [0u8; 8];
        rgb888_to_rgb565(&src, ByteOrder::BigEndian, &mut words)?;
        assert_eq!(words, [0xF8, 0x00, 0x07, 0xE0, 0x00, 0x1F, 0x84, 0x10]);
        let mut back = [0u8; 12];
        rgb565_to_rgb888(&words, ByteOrder::BigEndian, &mut back)?;
        assert_eq!(back, src);
        rgb888_to_rgb565(&src[..3], ByteOrder::LittleEndian, &mut words[..2])?;
        assert_eq!(words[..2], [0x00, 0xF8]);
        assert_eq!(rgb888_to_rgb565(&src, ByteOrder::BigEndian, &mut words[..6]), Err(FrameError::Length));
        Ok(())
    }

    #[test]
    fn rgb565_primaries_and_extremes() -> Result<(), FrameError> {
        let src = [0xF8, 0x00, 0x07, 0xE0, 0x00, 0x1F, 0xFF, 0xFF, 0x00, 0x00];
        let mut out = [0u8; 15];
        rgb565_to_rgb888(&src, ByteOrder::BigEndian, &mut out)?;
        assert_eq!(out, [255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255, 0, 0, 0]);
        let mut le = [0u8; 3];
        rgb565_to_rgb888(&[0x1F, 0x00], ByteOrder::LittleEndian, &mut le)?;
        assert_eq!(le, [0, 0, 255]);
        // Mid grey 0x8410: r5 = 16, g6 = 32, b5 = 16 -> 132, 130, 132.
        rgb565_to_rgb888(&[0x84, 0x10], ByteOrder::BigEndian, &mut le)?;
        assert_eq!(le, [132, 130, 132]);
        assert_eq!(rgb565_to_rgb888(&src, ByteOrder::BigEndian, &mut out[..14]), Err(FrameError::Length));
        Ok(())
    }

    #[test]
    fn yuv422_matches_the_bt601_formula() -> Result<(), FrameError> {
        let mut out = [0u8; 6];
        yuv422_to_rgb888(&[255, 128, 0, 128], &mut out)?;
        assert_eq!(out, [255, 255, 255, 0, 0, 0]);
        // Y 100, U 90, V 200: R = 100 + 1.402*72 = 200.9 -> 201;
        // G = 100 - 0.344136*(-38) - 0.714136*72 = 61.66 -> 62;
        // B = 100 + 1.772*(-38) = 32.66 -> 33.
        yuv422_to_rgb888(&[100, 90, 100, 200], &mut out)?;
        assert_eq!(out, [201, 62, 33, 201, 62, 33]);
        assert_eq!(yuv422_to_rgb888(&[1, 2, 3], &mut out), Err(FrameError::Length));
        Ok(())
    }
}
