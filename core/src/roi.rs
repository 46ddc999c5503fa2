//! Square regions of interest and their bilinear crop: the implicit-pose
//! family's zoom-in (GDR-Net's "dynamic zoom-in"), shared by the firmware
//! (which crops the fused image for the pose network) and the host (which
//! crops training samples), so both give the same bytes.
//!
//! ## Coordinates
//!
//! Continuous image pixel coordinates, as in [`crate::register`]: pixel
//! `(i, j)` covers `[i, i + 1) × [j, j + 1)` and its centre is
//! `(i + ½, j + ½)`. A [`Roi`] is a square of side `side` centred on
//! `(cx, cy)`. A grid of `cells × cells` laid over it has cell `(row, col)`
//! centred at
//!
//! ```text
//! x = (cx − side/2) + ((col + ½) · side) / cells
//! y = (cy − side/2) + ((row + ½) · side) / cells
//! ```
//!
//! ([`Roi::cell_centre`]; [`Roi::to_cell`] is its inverse).
//!
//! ## The crop ([`crop_bilinear`])
//!
//! Output pixel `(r, c)` of a `size × size` crop samples the image at the
//! centre of cell `(r, c)` with `cells = size`. In pixel-*index* space that
//! point is `u = x − ½`, `v = y − ½`; with `u₀ = ⌊u⌋`, `f = u − u₀` (and
//! likewise `v₀`, `g`) the value of each channel is
//!
//! ```text
//! top    = p(u₀, v₀)     · (1 − f) + p(u₀ + 1, v₀)     · f
//! bottom = p(u₀, v₀ + 1) · (1 − f) + p(u₀ + 1, v₀ + 1) · f
//! out    = ⌊(top · (1 − g) + bottom · g) + ½⌋          (round half up, clamped to 0..=255)
//! ```
//!
//! evaluated in `f32` in exactly this order, `⌊·⌋` being `libm::floorf`.
//! A tap outside the image reads 0 (black: the space background), so a
//! crop that leaves the image fades to black over half a pixel and is 0
//! beyond. A ROI that exactly covers a `size × size` image is the identity
//! (every `f`, `g` is 0).
//!
//! ## Guarantees
//!
//! - **No panics, no heap.** Every argument is validated first; nothing is
//!   written to `out` on error; every read goes through checked access.
//! - **Deterministic.** IEEE `f32` in a fixed order (Rust never contracts to
//!   FMA) and the pure-software `libm`: the same bytes on x86-64, Cortex-M7
//!   and RISC-V.

use core::fmt;

/// Largest accepted ROI side, pixels.
pub const MAX_SIDE: f32 = 1.0e5;

/// GDR-Net's zoom-in scale: the ROI's side over the box's longer side (the
/// implicit-pose network is trained and evaluated on such crops).
pub const ZOOM_SCALE: f32 = 1.5;
/// Largest accepted `|cx|`, `|cy|` of a ROI centre, pixels.
pub const MAX_CENTRE: f32 = 1.0e6;

/// Why a ROI or a crop was refused. Validation comes first, so an error
/// means nothing was written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RoiError {
    /// A ROI (or box, or scale) is not finite, has a side that is not in
    /// `(0, MAX_SIDE]`, a centre beyond [`MAX_CENTRE`], or a box that is
    /// empty.
    BadRoi,
    /// A width, height, channel count or crop size is zero, or a buffer
    /// size it implies overflows `usize`.
    BadSize,
    /// An image or output slice's length differs from the size it must have.
    LengthMismatch,
}

impl fmt::Display for RoiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let text = match self {
            Self::BadRoi => "region of interest is not finite, empty or too large",
            Self::BadSize => "an image or crop size is zero or overflows",
            Self::LengthMismatch => "a buffer's length does not match its size",
        };
        f.write_str(text)
    }
}

impl core::error::Error for RoiError {}

/// A square region of interest in image pixel coordinates (pixel centres
/// at integer + ½: pixel `i` covers `[i, i + 1)`).
///
/// The fields are public; [`Roi::new`] is the validated constructor and
/// [`crop_bilinear`] re-validates whatever it is given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Roi {
    /// Centre, x, pixels.
    pub cx: f32,
    /// Centre, y, pixels.
    pub cy: f32,
    /// Side, pixels.
    pub side: f32,
}

impl Roi {
    /// A ROI centred on `(cx, cy)` of side `side`. Errors
    /// ([`RoiError::BadRoi`]): a value not finite, `side` not in
    /// `(0, MAX_SIDE]`, `|cx|` or `|cy|` above [`MAX_CENTRE`].
    pub fn new(cx: f32, cy: f32, side: f32) -> Result<Self, RoiError> {
        let centre_ok = |v: f32| v.is_finite() && libm::fabsf(v) <= MAX_CENTRE;
        if !centre_ok(cx) || !centre_ok(cy) || !side.is_finite() || side <= 0.0 || side > MAX_SIDE {
            return Err(RoiError::BadRoi);
        }
        Ok(Self { cx, cy, side })
    }

    /// The square of side `scale · max(x1 − x0, y1 − y0)` centred on the box
    /// `[x0, x1) × [y0, y1)` (GDR-Net's zoom-in uses `scale = 1.5`). Errors
    /// ([`RoiError::BadRoi`]): a value not finite, an empty box (`x1 ≤ x0`
    /// or `y1 ≤ y0`), `scale ≤ 0`, or a result [`Roi::new`] refuses.
    pub fn around_box(x0: f32, y0: f32, x1: f32, y1: f32, scale: f32) -> Result<Self, RoiError> {
        let finite = [x0, y0, x1, y1, scale].iter().all(|v| v.is_finite());
        if !finite || x1 <= x0 || y1 <= y0 || scale <= 0.0 {
            return Err(RoiError::BadRoi);
        }
        let (w, h) = (x1 - x0, y1 - y0);
        let side = scale * if w > h { w } else { h };
        Self::new(0.5 * (x0 + x1), 0.5 * (y0 + y1), side)
    }

    /// Image coordinates `(x, y)` of the centre of cell `(row, col)` of a
    /// `cells × cells` grid over the ROI:
    /// `x = (cx − side/2) + ((col + ½) · side) / cells`, likewise `y` from
    /// `row`. `cells = 0` gives non-finite values (never a panic).
    #[must_use]
    pub fn cell_centre(&self, row: usize, col: usize, cells: usize) -> (f32, f32) {
        let n = cells as f32;
        let half = 0.5 * self.side;
        let x = (self.cx - half) + ((col as f32 + 0.5) * self.side) / n;
        let y = (self.cy - half) + ((row as f32 + 0.5) * self.side) / n;
        (x, y)
    }

    /// The inverse of [`Roi::cell_centre`] for a point: its continuous cell
    /// coordinates `(col, row)`, where cell `(row, col)`'s centre is at
    /// exactly `(col, row)` (so a cell spans `col − ½ .. col + ½`).
    #[must_use]
    pub fn to_cell(&self, x: f32, y: f32, cells: usize) -> (f32, f32) {
        let n = cells as f32;
        let half = 0.5 * self.side;
        let col = ((x - (self.cx - half)) * n) / self.side - 0.5;
        let row = ((y - (self.cy - half)) * n) / self.side - 0.5;
        (col, row)
    }
}

/// `a · b · c`, `None` on overflow.
fn checked_area(a: usize, b: usize, c: usize) -> Option<usize> {
    a.checked_mul(b)?.checked_mul(c)
}

/// One tap's row-major pixel index, `None` outside the image.
fn pixel_index(ix: i64, iy: i64, width: usize, height: usize) -> Option<usize> {
    let x = usize::try_from(ix).ok().filter(|&x| x < width)?;
    let y = usize::try_from(iy).ok().filter(|&y| y < height)?;
    // In range: x < width, y < height and width · height fits (validated).
    Some(y * width + x)
}

/// A tap's position: `(⌊u⌋ as integer, u − ⌊u⌋)`.
fn split(u: f32) -> (i64, f32) {
    let floor = libm::floorf(u);
    // `u` is bounded by the ROI validation (|u| < 2·10⁶), so the cast is exact.
    (floor as i64, u - floor)
}

/// Crops `roi` from an 8-bit interleaved image (`width × height × channels`,
/// row-major) into `out` (`size × size × channels`), bilinearly: output
/// pixel `(r, c)` samples the image at [`Roi::cell_centre`]`(r, c, size)`
/// (see the module docs for the exact arithmetic); taps outside the image
/// read 0; values round half up.
///
/// Errors, before anything is written: [`RoiError::BadRoi`] for a ROI
/// [`Roi::new`] would refuse, [`RoiError::BadSize`] for a zero dimension
/// or an overflowing buffer size, [`RoiError::LengthMismatch`] when
/// `image` or `out` has the wrong length.
pub fn crop_bilinear(
    image: &[u8],
    width: usize,
    height: usize,
    channels: usize,
    roi: &Roi,
    size: usize,
    out: &mut [u8],
) -> Result<(), RoiError> {
    let roi = Roi::new(roi.cx, roi.cy, roi.side)?;
    if width == 0 || height == 0 || channels == 0 || size == 0 {
        return Err(RoiError::BadSize);
    }
    let image_len = checked_area(width, height, channels).ok_or(RoiError::BadSize)?;
    let out_len = checked_area(size, size, channels).ok_or(RoiError::BadSize)?;
    if image.len() != image_len || out.len() != out_len {
        return Err(RoiError::LengthMismatch);
    }
    let sample = |index: Option<usize>, ch: usize| -> f32 {
        // index · channels + ch < width · height · channels (validated).
        index.and_then(|i| image.get(i * channels + ch)).map_or(0.0, |&p| f32::from(p))
    };
    for (k, pixel) in out.chunks_exact_mut(channels).enumerate() {
        let (r, c) = (k / size, k % size);
        let (x, y) = roi.cell_centre(r, c, size);
        let (u0, f) = split(x - 0.5);
        let (v0, g) = split(y - 0.5);
        let i00 = pixel_index(u0, v0, width, height);
        let i01 = pixel_index(u0 + 1, v0, width, height);
        let i10 = pixel_index(u0, v0 + 1, width, height);
        let i11 = pixel_index(u0 + 1, v0 + 1, width, height);
        let (nf, ng) = (1.0 - f, 1.0 - g);
        for (ch, o) in pixel.iter_mut().enumerate() {
            let top = sample(i00, ch) * nf + sample(i01, ch) * f;
            let bottom = sample(i10, ch) * nf + sample(i11, ch) * f;
            let value = libm::floorf((top * ng + bottom * g) + 0.5);
            *o = value.clamp(0.0, 255.0) as u8;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn a_roi_covering_the_image_at_its_size_is_the_identity() {
        for (w, channels) in [(8usize, 1usize), (16, 3), (5, 2)] {
            let image: Vec<u8> = (0..w * w * channels).map(|i| (i * 37 % 256) as u8).collect();
            let roi = Roi::new(w as f32 / 2.0, w as f32 / 2.0, w as f32).unwrap();
            let mut out = vec![0u8; image.len()];
            crop_bilinear(&image, w, w, channels, &roi, w, &mut out).unwrap();
            assert_eq!(out, image, "{w}x{w}x{channels}");
        }
    }

    #[test]
    fn a_constant_image_crops_to_the_constant_inside_and_black_outside() {
        let (w, h) = (12usize, 9usize);
        let image = vec![200u8; w * h * 3];
        let mut out = vec![1u8; 6 * 6 * 3];
        // Well inside (and at a non-integer zoom).
        crop_bilinear(&image, w, h, 3, &Roi::new(6.3, 4.7, 5.1).unwrap(), 6, &mut out).unwrap();
        assert!(out.iter().all(|&v| v == 200), "{out:?}");
        // Fully outside, on every side.
        for (cx, cy) in [(-10.0, 4.0), (30.0, 4.0), (6.0, -10.0), (6.0, 25.0)] {
            crop_bilinear(&image, w, h, 3, &Roi::new(cx, cy, 6.0).unwrap(), 6, &mut out).unwrap();
            assert!(out.iter().all(|&v| v == 0), "({cx}, {cy})");
        }
        // Straddling the left edge, one cell per pixel (rows inside). Cell
        // centres at x = -0.5, 0.5, 1.5, 2.5 (u = -1, 0, 1, 2): black, then
        // the image.
        let grey = &image[..w * h];
        let mut line = vec![1u8; 4 * 4];
        crop_bilinear(grey, w, h, 1, &Roi::new(1.0, 4.5, 4.0).unwrap(), 4, &mut line).unwrap();
        assert!(line.chunks_exact(4).all(|row| row == [0, 200, 200, 200]), "{line:?}");
        // Shifted by half a pixel: centres at x = -1, 0, 1, 2 (u = -1.5,
        // -0.5, 0.5, 1.5); the one on the edge blends black and 200.
        crop_bilinear(grey, w, h, 1, &Roi::new(0.5, 4.5, 4.0).unwrap(), 4, &mut line).unwrap();
        assert!(line.chunks_exact(4).all(|row| row == [0, 100, 200, 200]), "{line:?}");
    }

    #[test]
    fn a_2x_zoom_of_a_gradient_gives_the_hand_computed_values() {
        // p(i, j) = 40 i + 10 j on a 4×4 grey image; the ROI centred on the
        // image centre with side 2, cropped to 4×4, samples u, v at
        // 0.75, 1.25, 1.75, 2.25, where bilinear is exact: 40 u + 10 v, every
        // one an odd multiple of ½, rounded up.
        let image: Vec<u8> = (0..16).map(|k| (40 * (k % 4) + 10 * (k / 4)) as u8).collect();
        let mut out = vec![0u8; 16];
        crop_bilinear(&image, 4, 4, 1, &Roi::new(2.0, 2.0, 2.0).unwrap(), 4, &mut out).unwrap();
        #[rustfmt::skip]
        let expected = [
            38, 58, 78, 98,
            43, 63, 83, 103,
            48, 68, 88, 108,
            53, 73, 93, 113,
        ];
        assert_eq!(out, expected);
        // The same zoom on channel 1 of a 2-channel image, channel 0 constant.
        let two: Vec<u8> = image.iter().flat_map(|&v| [7, v]).collect();
        let mut out2 = vec![0u8; 32];
        crop_bilinear(&two, 4, 4, 2, &Roi::new(2.0, 2.0, 2.0).unwrap(), 4, &mut out2).unwrap();
        let (c0, c1): (Vec<u8>, Vec<u8>) = out2.chunks_exact(2).map(|p| (p[0], p[1])).unzip();
        assert!(c0.iter().all(|&v| v == 7));
        assert_eq!(c1, expected);
    }

    #[test]
    fn around_box_centres_and_scales_the_longer_side() {
        let roi = Roi::around_box(10.0, 20.0, 30.0, 28.0, 1.5).unwrap();
        assert_eq!(roi, Roi { cx: 20.0, cy: 24.0, side: 30.0 });
        let tall = Roi::around_box(0.0, 0.0, 4.0, 10.0, 1.0).unwrap();
        assert_eq!(tall, Roi { cx: 2.0, cy: 5.0, side: 10.0 });
        for bad in [
            (1.0, 0.0, 1.0, 5.0, 1.5),
            (0.0, 3.0, 5.0, 2.0, 1.5),
            (0.0, 0.0, 5.0, 5.0, 0.0),
            (0.0, 0.0, 5.0, 5.0, -1.0),
            (f32::NAN, 0.0, 5.0, 5.0, 1.5),
            (0.0, 0.0, f32::INFINITY, 5.0, 1.5),
            (0.0, 0.0, 5.0, 5.0, f32::NAN),
            (0.0, 0.0, 9.0e4, 5.0, 1.5),
        ] {
            assert_eq!(Roi::around_box(bad.0, bad.1, bad.2, bad.3, bad.4), Err(RoiError::BadRoi), "{bad:?}");
        }
    }

    #[test]
    fn cell_centre_and_to_cell_round_trip() {
        let roi = Roi::new(37.25, -4.5, 13.7).unwrap();
        for cells in [1usize, 3, 8, 64] {
            for row in 0..cells {
                for col in 0..cells {
                    let (x, y) = roi.cell_centre(row, col, cells);
                    let (c, r) = roi.to_cell(x, y, cells);
                    assert!((c - col as f32).abs() < 1e-3 && (r - row as f32).abs() < 1e-3, "{cells} {row} {col}");
                }
            }
        }
        // The grid spans the ROI: the corners are half a cell inside.
        let (x, y) = roi.cell_centre(0, 0, 4);
        assert!((x - (37.25 - 6.85 + 13.7 / 8.0)).abs() < 1e-5 && (y - (-4.5 - 6.85 + 13.7 / 8.0)).abs() < 1e-5);
        assert_eq!(Roi::new(4.0, 4.0, 8.0).unwrap().cell_centre(2, 5, 8), (5.5, 2.5));
        assert_eq!(Roi::new(4.0, 4.0, 8.0).unwrap().to_cell(0.0, 8.0, 8), (-0.5, 7.5));
        // No panic for zero cells.
        let (x, _) = roi.cell_centre(0, 0, 0);
        assert!(!x.is_finite());
    }

    #[test]
    fn new_refuses_bad_rois() {
        assert!(Roi::new(0.0, 0.0, MAX_SIDE).is_ok());
        assert!(Roi::new(-MAX_CENTRE, MAX_CENTRE, 1e-3).is_ok());
        for (cx, cy, side) in [
            (0.0, 0.0, 0.0),
            (0.0, 0.0, -1.0),
            (0.0, 0.0, MAX_SIDE * 1.01),
            (f32::NAN, 0.0, 1.0),
            (0.0, f32::INFINITY, 1.0),
            (0.0, 0.0, f32::NAN),
            (0.0, 0.0, f32::INFINITY),
            (MAX_CENTRE * 1.01, 0.0, 1.0),
            (0.0, -MAX_CENTRE * 1.01, 1.0),
        ] {
            assert_eq!(Roi::new(cx, cy, side), Err(RoiError::BadRoi), "({cx}, {cy}, {side})");
        }
    }

    #[test]
    fn every_error_case_is_reported_and_nothing_is_written() {
        let image = vec![9u8; 4 * 3 * 2];
        let good = Roi::new(2.0, 1.5, 3.0).unwrap();
        /// image, width, height, channels, ROI, size, output length, error.
        type Case<'a> = (&'a [u8], usize, usize, usize, Roi, usize, usize, RoiError);
        let cases: [Case<'_>; 11] = [
            (&image, 4, 3, 2, Roi { cx: f32::NAN, ..good }, 2, 8, RoiError::BadRoi),
            (&image, 4, 3, 2, Roi { side: 0.0, ..good }, 2, 8, RoiError::BadRoi),
            (&image, 4, 3, 2, Roi { side: -2.0, ..good }, 2, 8, RoiError::BadRoi),
            (&image, 0, 3, 2, good, 2, 8, RoiError::BadSize),
            (&image, 4, 0, 2, good, 2, 8, RoiError::BadSize),
            (&image, 4, 3, 0, good, 2, 8, RoiError::BadSize),
            (&image, 4, 3, 2, good, 0, 0, RoiError::BadSize),
            (&image, usize::MAX, 3, 2, good, 2, 8, RoiError::BadSize),
            (&image, 4, 3, 2, good, usize::MAX / 2, 8, RoiError::BadSize),
            (&image[1..], 4, 3, 2, good, 2, 8, RoiError::LengthMismatch),
            (&image, 4, 3, 2, good, 2, 7, RoiError::LengthMismatch),
        ];
        for (i, (img, w, h, c, roi, size, out_len, err)) in cases.into_iter().enumerate() {
            let mut out = vec![0xA5u8; out_len];
            assert_eq!(crop_bilinear(img, w, h, c, &roi, size, &mut out), Err(err), "case {i}");
            assert!(out.iter().all(|&v| v == 0xA5), "case {i} wrote output");
        }
        // A longer output is a mismatch too.
        let mut out = vec![0xA5u8; 9];
        assert_eq!(crop_bilinear(&image, 4, 3, 2, &good, 2, &mut out), Err(RoiError::LengthMismatch));
        assert!(out.iter().all(|&v| v == 0xA5));
        let mut out = vec![0u8; 8];
        assert_eq!(crop_bilinear(&image, 4, 3, 2, &good, 2, &mut out), Ok(()));
        assert!(out.iter().all(|&v| v == 9));
    }

    #[test]
    fn errors_print_one_line() {
        for e in [RoiError::BadRoi, RoiError::BadSize, RoiError::LengthMismatch] {
            let text = std::format!("{e}");
            assert!(!text.is_empty() && !text.contains('\n'));
        }
    }
}
