//! The two image types of a pair and their PNG form.
//!
//! Visible: 8-bit RGB, sRGB-encoded. Infrared: 14-bit counts in a 16-bit
//! greyscale PNG (the top two bits are zero). The ground-truth maps (see
//! `ground_truth`) are 16-bit greyscale (mask, surface regions) and 16-bit
//! RGB (model coordinates). PNG encoding is done by the
//! `png` crate with fixed settings, so equal pixels give equal bytes.

use std::fmt;

/// An 8-bit RGB image, rows top to bottom, `3·width·height` bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `R, G, B` per pixel, row-major.
    pub data: Vec<u8>,
}

/// A 16-bit greyscale image, rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Grey16Image {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// One value per pixel, row-major.
    pub data: Vec<u16>,
}

/// A PNG that could not be encoded or decoded, or is not the expected kind.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PngError(pub String);

impl fmt::Display for PngError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for PngError {}

fn encode(
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    bytes: &[u8],
) -> Result<Vec<u8>, PngError> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(color);
    encoder.set_depth(depth);
    // Sensor noise leaves little to compress: the fast deflate with the Up
    // filter is 25× quicker than `Balanced` and within 5 % of its size.
    encoder.set_compression(png::Compression::Fast);
    encoder.set_filter(png::Filter::Up);
    let mut writer = encoder.write_header().map_err(|e| PngError(e.to_string()))?;
    writer.write_image_data(bytes).map_err(|e| PngError(e.to_string()))?;
    writer.finish().map_err(|e| PngError(e.to_string()))?;
    Ok(out)
}

/// Box filter of interleaved `channels`-sample pixels by an integer
/// `factor` (rounding half up; partial edge blocks are dropped): the one
/// downscale behind both image types.
fn box_downscale<T: Copy + Into<u64>>(
    data: &[T],
    width: u32,
    height: u32,
    channels: usize,
    factor: u32,
    narrow: impl Fn(u64) -> T,
) -> (u32, u32, Vec<T>) {
    let f = factor.max(1) as usize;
    let (iw, w, h) = (width as usize, width as usize / f, height as usize / f);
    let area = (f * f) as u64;
    let mut out = Vec::with_capacity(w * h * channels);
    for y in 0..h {
        for x in 0..w {
            for c in 0..channels {
                let mut sum = 0u64;
                for dy in 0..f {
                    for dx in 0..f {
                        sum += data[((y * f + dy) * iw + x * f + dx) * channels + c].into();
                    }
                }
                out.push(narrow((sum + area / 2) / area));
            }
        }
    }
    (w as u32, h as u32, out)
}

/// Reads an 8-bit greyscale PNG: `(width, height, samples)`.
pub fn grey8_from_png(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), PngError> {
    let (info, data) = decode(bytes)?;
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Eight {
        return Err(PngError(format!("expected 8-bit greyscale, found {:?} {:?}", info.bit_depth, info.color_type)));
    }
    Ok((info.width, info.height, data))
}

fn decode(bytes: &[u8]) -> Result<(png::OutputInfo, Vec<u8>), PngError> {
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder.read_info().map_err(|e| PngError(e.to_string()))?;
    let size = reader.output_buffer_size().ok_or_else(|| PngError("PNG too large".into()))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(|e| PngError(e.to_string()))?;
    buf.truncate(info.buffer_size());
    Ok((info, buf))
}

impl RgbImage {
    /// A black image.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, data: vec![0; width as usize * height as usize * 3] }
    }

    /// The PNG file bytes (8-bit RGB).
    pub fn to_png(&self) -> Result<Vec<u8>, PngError> {
        encode(self.width, self.height, png::ColorType::Rgb, png::BitDepth::Eight, &self.data)
    }

    /// Reads an 8-bit RGB PNG.
    pub fn from_png(bytes: &[u8]) -> Result<Self, PngError> {
        let (info, data) = decode(bytes)?;
        if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
            return Err(PngError(format!("expected 8-bit RGB, found {:?} {:?}", info.bit_depth, info.color_type)));
        }
        Ok(Self { width: info.width, height: info.height, data })
    }

    /// Mean of every sample of every channel, 0–255.
    #[must_use]
    pub fn mean(&self) -> f64 {
        self.data.iter().map(|&v| f64::from(v)).sum::<f64>() / self.data.len().max(1) as f64
    }

    /// Box-filtered downscale by an integer `factor` in each direction (the
    /// network grid: 640×512 / 4 = 160×128). Rounds half up; a factor that
    /// does not divide the size drops the last partial rows and columns.
    #[must_use]
    pub fn downscale(&self, factor: u32) -> Self {
        let (width, height, data) = box_downscale(&self.data, self.width, self.height, 3, factor, |v| v as u8);
        Self { width, height, data }
    }
}

impl Grey16Image {
    /// An all-zero image.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, data: vec![0; width as usize * height as usize] }
    }

    /// The PNG file bytes (16-bit greyscale, big-endian as PNG requires).
    pub fn to_png(&self) -> Result<Vec<u8>, PngError> {
        let bytes: Vec<u8> = self.data.iter().flat_map(|v| v.to_be_bytes()).collect();
        encode(self.width, self.height, png::ColorType::Grayscale, png::BitDepth::Sixteen, &bytes)
    }

    /// Reads a 16-bit greyscale PNG.
    pub fn from_png(bytes: &[u8]) -> Result<Self, PngError> {
        let (info, data) = decode(bytes)?;
        if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
            return Err(PngError(format!(
                "expected 16-bit greyscale, found {:?} {:?}",
                info.bit_depth, info.color_type
            )));
        }
        let data = data.chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect();
        Ok(Self { width: info.width, height: info.height, data })
    }

    /// Box-filtered downscale by an integer `factor` (rounds half up).
    #[must_use]
    pub fn downscale(&self, factor: u32) -> Self {
        let (width, height, data) = box_downscale(&self.data, self.width, self.height, 1, factor, |v| v as u16);
        Self { width, height, data }
    }
}

/// A 16-bit RGB image, rows top to bottom, `3·width·height` samples (the
/// model-coordinate map's form).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rgb16Image {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `R, G, B` per pixel, row-major.
    pub data: Vec<u16>,
}

impl Rgb16Image {
    /// An all-zero image.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, data: vec![0; width as usize * height as usize * 3] }
    }

    /// The PNG file bytes (16-bit RGB, big-endian as PNG requires).
    pub fn to_png(&self) -> Result<Vec<u8>, PngError> {
        let bytes: Vec<u8> = self.data.iter().flat_map(|v| v.to_be_bytes()).collect();
        encode(self.width, self.height, png::ColorType::Rgb, png::BitDepth::Sixteen, &bytes)
    }

    /// Reads a 16-bit RGB PNG.
    pub fn from_png(bytes: &[u8]) -> Result<Self, PngError> {
        let (info, data) = decode(bytes)?;
        if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Sixteen {
            return Err(PngError(format!("expected 16-bit RGB, found {:?} {:?}", info.bit_depth, info.color_type)));
        }
        let data = data.chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect();
        Ok(Self { width: info.width, height: info.height, data })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_both_kinds_and_rejects_the_other() {
        let mut rgb = RgbImage::new(5, 3);
        for (i, v) in rgb.data.iter_mut().enumerate() {
            *v = (i * 17 % 256) as u8;
        }
        let bytes = rgb.to_png().unwrap_or_default();
        assert_eq!(RgbImage::from_png(&bytes), Ok(rgb.clone()));
        assert!(Grey16Image::from_png(&bytes).is_err());

        let mut grey = Grey16Image::new(4, 6);
        for (i, v) in grey.data.iter_mut().enumerate() {
            *v = (i as u16 * 701) & 0x3FFF;
        }
        let bytes = grey.to_png().unwrap_or_default();
        assert_eq!(Grey16Image::from_png(&bytes), Ok(grey));
        assert!(RgbImage::from_png(&bytes).is_err());

        let mut rgb16 = Rgb16Image::new(3, 2);
        for (i, v) in rgb16.data.iter_mut().enumerate() {
            *v = (i as u16).wrapping_mul(4099);
        }
        let bytes = rgb16.to_png().unwrap_or_default();
        assert_eq!(Rgb16Image::from_png(&bytes), Ok(rgb16));
        assert!(Grey16Image::from_png(&bytes).is_err() && RgbImage::from_png(&bytes).is_err());
        assert!(RgbImage::from_png(b"not a png").is_err());
    }

    #[test]
    fn downscale_averages_blocks() {
        let mut grey = Grey16Image::new(4, 2);
        grey.data = vec![0, 2, 10, 10, 4, 6, 10, 11];
        let small = grey.downscale(2);
        assert_eq!((small.width, small.height), (2, 1));
        assert_eq!(small.data, vec![3, 10]); // 12/4 = 3; 41/4 = 10.25 → 10
        let mut rgb = RgbImage::new(2, 2);
        rgb.data = vec![255, 0, 1, 255, 0, 1, 255, 0, 0, 254, 0, 0];
        assert_eq!(rgb.downscale(2).data, vec![255, 0, 1]); // 1019/4 → 254.75 → 255; 2/4 → 0.5 → 1
    }
}
