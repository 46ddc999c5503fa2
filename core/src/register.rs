//! Registration of the visible and infrared images to the network grid by a
//! calibrated map, in integer arithmetic.
//!
//! The networks see a [`GRID_WIDTH`]×[`GRID_HEIGHT`] grid. Each camera
//! delivers an image of its own size: the visible sensor an RGB888 image
//! (after [`crate::frame`]; the boards use 200×160), the Lepton 160×120
//! counts (8-bit after [`crate::ir::agc_min_max`]). A [`RegistrationMap`]
//! per camera says where each grid pixel lies in that camera's image;
//! [`register_rgb`] and [`register_grey`] sample it there, bilinearly.
//!
//! ## The map: an affine transform
//!
//! ```text
//! x_src = a·x + b·y + c
//! y_src = d·x + e·y + f        (x, y) = (gx + ½, gy + ½), a grid pixel's centre
//! ```
//!
//! Coordinates are continuous pixel coordinates: pixel `(i, j)` covers
//! `[i, i + 1) × [j, j + 1)`, its centre is at `(i + ½, j + ½)`, in the grid
//! and in the source alike. The map is affine, not a homography: the two
//! cameras are rigidly mounted and boresighted, and the target is at a range
//! many thousand times the baseline, so the mapping between the two image
//! planes is the infinite homography `K_src · R · K_grid⁻¹`. With `R` a small
//! roll about a common boresight its projective row is `(0, 0, 1)` up to
//! terms second order in the residual tilt, well under a grid pixel, and
//! what is left (scale, shear, roll, offset) is exactly an affine map. An
//! affine map evaluates with multiplications and additions only, no
//! per-pixel division, which is what makes the overflow proof below short
//! and the bytes the same on every target. Lens distortion is not modelled;
//! the format has a `kind` byte so a homography or a distortion table can be
//! added as a new kind without breaking stored maps.
//!
//! ## Fixed point
//!
//! The six coefficients are signed **Q16.16** (`i32`, [`ONE`] = 1.0):
//! `|a|, |b|, |d|, |e| ≤` [`MAX_LINEAR`] (16.0 source pixels per grid pixel)
//! and `|c|, |f| ≤` [`MAX_OFFSET`] (4096 source pixels). The sample position
//! in source *pixel-centre* coordinates `u = x_src − ½` is evaluated in
//! **Q15.17**, exactly, from doubled grid coordinates:
//!
//! ```text
//! u·2¹⁷ = a·(2gx + 1) + b·(2gy + 1) + 2c − 2¹⁶
//! ```
//!
//! **No overflow, for any valid map and any grid pixel:** `2gx + 1 ≤ 319`,
//! `2gy + 1 ≤ 255`, so `|u·2¹⁷| ≤ 2²⁰·(319 + 255) + 2·2²⁸ + 2¹⁶ + 2⁵ =
//! 1 138 819 104 < 2³¹ − 1` (the `+ 2⁵` is the rounding below). The
//! constructors refuse any coefficient outside the ranges above, so every
//! `RegistrationMap` that exists satisfies the bound, and a compile-time
//! assertion in this module checks the arithmetic. The position is then
//! rounded to 1/2048 pixel and the four neighbours are blended with 11-bit
//! weights: `Σ pixel · w_x · w_y + 2²¹ ≤ 255 · 2²² + 2²¹ < 2³²` fits `u32`,
//! and the result is rounded half up: `(Σ + 2²¹) >> 22`. The position
//! rounding moves a sample by at most 1/4096 pixel on each axis, so the
//! output is within `½ + 2 · 255/4096 < 1` code of exact real-valued
//! bilinear sampling (the tests check ±1 against an `f64` reference).
//!
//! ## Edges
//!
//! A grid pixel whose centre maps **outside the source image**
//! (`x_src ∉ [0, w)` or `y_src ∉ [0, h)`) gets [`FILL`] in every channel. One
//! that maps inside the image but beyond the outermost pixel centres (the
//! half-pixel border) takes the edge pixel's value (the neighbours are
//! clamped), so the identity map reproduces its source exactly.
//!
//! ## Stored form
//!
//! [`RegistrationMap::to_bytes`] gives [`MAP_LEN`] bytes, little-endian, for
//! flash or an uplink; [`RegistrationMap::from_bytes`] is its total decoder:
//!
//! ```text
//! offset  size  field
//!      0     4  magic "ORRM"
//!      4     1  version (1)
//!      5     1  kind (1 = affine)
//!      6     2  reserved (0)
//!      8    24  a, b, c, d, e, f: i32 Q16.16 each
//!     32     4  CRC-32/ISO-HDLC of bytes 0..32
//! ```

use core::fmt;

use crate::model::blob::CRC32;
pub use crate::model::vipe::{GRID_HEIGHT, GRID_WIDTH};

/// Pixels of the network grid.
pub const GRID_PIXELS: usize = GRID_WIDTH * GRID_HEIGHT;
/// Widest source image accepted.
pub const MAX_SOURCE_WIDTH: usize = 2048;
/// Tallest source image accepted.
pub const MAX_SOURCE_HEIGHT: usize = 2048;
/// The value of every channel of a grid pixel that maps outside the source:
/// black, which is what deep space behind the target is in both bands (the
/// IR AGC puts the coldest pixel of the frame at 0).
pub const FILL: u8 = 0;

/// 1.0 in Q16.16.
pub const ONE: i32 = 1 << 16;
/// Largest magnitude of a linear coefficient (`a`, `b`, `d`, `e`): 16.0.
pub const MAX_LINEAR: i32 = 16 * ONE;
/// Largest magnitude of an offset (`c`, `f`): 4096 source pixels.
pub const MAX_OFFSET: i32 = 4096 * ONE;

/// Bytes of an encoded map.
pub const MAP_LEN: usize = 36;
/// First four bytes of an encoded map.
pub const MAP_MAGIC: [u8; 4] = *b"ORRM";
/// The encoding version this build reads and writes.
pub const MAP_VERSION: u8 = 1;
/// The `kind` byte of an affine map.
const KIND_AFFINE: u8 = 1;

/// Fractional bits of the sample position, in Q15.17.
const POS_BITS: u32 = 17;
/// Fractional bits of a bilinear weight.
const WEIGHT_BITS: u32 = 11;
const WEIGHT_ONE: u32 = 1 << WEIGHT_BITS;

// The overflow proof of the module docs, checked by the compiler: the
// largest |u·2¹⁷| over the grid (doubled centres up to 2·W − 1, 2·H − 1),
// plus the rounding term, for the largest coefficients allowed.
const WORST_POSITION: i64 = MAX_LINEAR as i64 * (2 * GRID_WIDTH as i64 - 1)
    + MAX_LINEAR as i64 * (2 * GRID_HEIGHT as i64 - 1)
    + 2 * MAX_OFFSET as i64
    + ONE as i64
    + (1 << (POS_BITS - WEIGHT_BITS - 1));
const _: () = assert!(WORST_POSITION <= i32::MAX as i64);
// The bilinear sum of the module docs fits u32.
const _: () = assert!(255 * (WEIGHT_ONE as u64).pow(2) + (1 << (2 * WEIGHT_BITS - 1)) <= u32::MAX as u64);
// The source extent in Q15.17 fits too.
const _: () = assert!(((MAX_SOURCE_WIDTH as i64) << POS_BITS) <= i32::MAX as i64);
const _: () = assert!(((MAX_SOURCE_HEIGHT as i64) << POS_BITS) <= i32::MAX as i64);

/// Why a map could not be built or decoded, or an image not registered.
/// Nothing is written to an output on error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RegisterError {
    /// A real-valued parameter is NaN or infinite.
    NotFinite,
    /// A coefficient is outside [`MAX_LINEAR`] / [`MAX_OFFSET`].
    CoefficientRange,
    /// A source dimension is zero or above [`MAX_SOURCE_WIDTH`] /
    /// [`MAX_SOURCE_HEIGHT`].
    SourceSize,
    /// The source does not hold `width · height` pixels, or the output not
    /// [`GRID_PIXELS`].
    Length,
    /// An encoded map is not [`MAP_LEN`] bytes.
    MapLength,
    /// An encoded map does not start with [`MAP_MAGIC`].
    Magic,
    /// An encoded map has an unknown version or kind.
    Version,
    /// An encoded map's reserved bytes are not zero.
    Reserved,
    /// An encoded map's CRC does not match.
    Crc,
}

impl fmt::Display for RegisterError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::NotFinite => "registration parameter is not finite",
            Self::CoefficientRange => "registration coefficient out of range",
            Self::SourceSize => "source image size is zero or too large",
            Self::Length => "image buffer length does not match its size",
            Self::MapLength => "encoded registration map has the wrong length",
            Self::Magic => "encoded registration map has a bad magic",
            Self::Version => "encoded registration map has an unknown version or kind",
            Self::Reserved => "encoded registration map has non-zero reserved bytes",
            Self::Crc => "encoded registration map CRC mismatch",
        })
    }
}

impl core::error::Error for RegisterError {}

/// A real-valued description of a map, for calibration tools: the grid
/// point `g` maps to `offset + R(rotation) · diag(scale) · g` (source pixel
/// coordinates, [`RegistrationMap`]'s conventions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapParams {
    /// Source pixels per grid pixel along the grid's x axis.
    pub scale_x: f64,
    /// Source pixels per grid pixel along the grid's y axis.
    pub scale_y: f64,
    /// Rotation in radians, positive from +x towards +y (clockwise on an
    /// image whose y axis points down); 0 for none.
    pub rotation: f64,
    /// Where the grid origin (its top-left corner) lands, x.
    pub offset_x: f64,
    /// Where the grid origin lands, y.
    pub offset_y: f64,
}

impl MapParams {
    /// The description that puts the grid's centre at source point
    /// `(centre_x, centre_y)`: a rotation about the boresight.
    #[must_use]
    pub fn about_centre(scale_x: f64, scale_y: f64, rotation: f64, centre_x: f64, centre_y: f64) -> Self {
        let (s, c) = (libm::sin(rotation), libm::cos(rotation));
        let (gx, gy) = (GRID_WIDTH as f64 / 2.0, GRID_HEIGHT as f64 / 2.0);
        Self {
            scale_x,
            scale_y,
            rotation,
            offset_x: centre_x - (c * scale_x * gx - s * scale_y * gy),
            offset_y: centre_y - (s * scale_x * gx + c * scale_y * gy),
        }
    }
}

/// A validated affine map from grid pixel centres to source coordinates
/// (module docs: format, ranges, overflow proof). Every value of this type
/// satisfies the ranges, so registering with it cannot overflow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RegistrationMap {
    /// `[a, b, c, d, e, f]`, Q16.16.
    coefficients: [i32; 6],
}

impl RegistrationMap {
    /// The map `x_src = x, y_src = y`: a source of the grid's size is
    /// reproduced exactly.
    #[must_use]
    pub const fn identity() -> Self {
        Self { coefficients: [ONE, 0, 0, 0, ONE, 0] }
    }

    /// A map from Q16.16 coefficients `[a, b, c, d, e, f]`; refused unless
    /// `|a|, |b|, |d|, |e| ≤ MAX_LINEAR` and `|c|, |f| ≤ MAX_OFFSET`.
    pub const fn new(coefficients: [i32; 6]) -> Result<Self, RegisterError> {
        let [a, b, c, d, e, f] = coefficients;
        let lin = MAX_LINEAR.unsigned_abs();
        let off = MAX_OFFSET.unsigned_abs();
        if a.unsigned_abs() > lin
            || b.unsigned_abs() > lin
            || d.unsigned_abs() > lin
            || e.unsigned_abs() > lin
            || c.unsigned_abs() > off
            || f.unsigned_abs() > off
        {
            return Err(RegisterError::CoefficientRange);
        }
        Ok(Self { coefficients })
    }

    /// Pure scaling about the origin by Q16.16 factors: `x_src = sx·x`,
    /// `y_src = sy·y` (e.g. `scale(2 * ONE, 2 * ONE)` for a source twice the
    /// grid's size).
    pub const fn scale(sx: i32, sy: i32) -> Result<Self, RegisterError> {
        Self::new([sx, 0, 0, 0, sy, 0])
    }

    /// The map that stretches a whole `width`×`height` source onto the whole
    /// grid (factors `width / GRID_WIDTH`, `height / GRID_HEIGHT`, rounded
    /// to Q16.16; exact for the boards' 200×160 and the Lepton's 160×120).
    pub fn stretch(width: usize, height: usize) -> Result<Self, RegisterError> {
        check_source_size(width, height)?;
        let factor = |n: usize, grid: usize| -> i32 {
            // n ≤ 2048, so n·2¹⁶ + grid/2 < 2²⁸: no overflow, and the
            // quotient (≤ 12.8·2¹⁶) fits i32.
            ((n * ONE as usize + grid / 2) / grid) as i32
        };
        Self::scale(factor(width, GRID_WIDTH), factor(height, GRID_HEIGHT))
    }

    /// A translation by whole source pixels: grid pixel `(gx, gy)` samples
    /// source pixel `(gx + dx, gy + dy)`.
    pub const fn translation(dx: i32, dy: i32) -> Result<Self, RegisterError> {
        let lim = MAX_OFFSET / ONE;
        if dx < -lim || dx > lim || dy < -lim || dy > lim {
            return Err(RegisterError::CoefficientRange);
        }
        Self::new([ONE, 0, dx * ONE, 0, ONE, dy * ONE])
    }

    /// The map a real-valued description gives, each coefficient rounded to
    /// the nearest Q16.16 value (in `f64` through `libm`, identical on every
    /// target).
    pub fn from_params(params: &MapParams) -> Result<Self, RegisterError> {
        let MapParams { scale_x, scale_y, rotation, offset_x, offset_y } = *params;
        if ![scale_x, scale_y, rotation, offset_x, offset_y].iter().all(|v| v.is_finite()) {
            return Err(RegisterError::NotFinite);
        }
        let (s, c) = (libm::sin(rotation), libm::cos(rotation));
        let real = [c * scale_x, -s * scale_y, offset_x, s * scale_x, c * scale_y, offset_y];
        let mut coefficients = [0i32; 6];
        for (k, (q, v)) in coefficients.iter_mut().zip(real).enumerate() {
            let limit = if k % 3 == 2 { MAX_OFFSET } else { MAX_LINEAR };
            let scaled = libm::round(v * f64::from(ONE));
            if !scaled.is_finite() || scaled.abs() > f64::from(limit) {
                return Err(RegisterError::CoefficientRange);
            }
            // In range (checked just above), so the cast is exact.
            *q = scaled as i32;
        }
        Self::new(coefficients)
    }

    /// The coefficients `[a, b, c, d, e, f]`, Q16.16.
    #[must_use]
    pub const fn coefficients(&self) -> [i32; 6] {
        self.coefficients
    }

    /// The stored form (module docs).
    #[must_use]
    pub fn to_bytes(&self) -> [u8; MAP_LEN] {
        let mut out = [0u8; MAP_LEN];
        let (head, rest) = out.split_at_mut(8);
        head.copy_from_slice(&[MAP_MAGIC[0], MAP_MAGIC[1], MAP_MAGIC[2], MAP_MAGIC[3], MAP_VERSION, KIND_AFFINE, 0, 0]);
        for (dst, v) in rest.chunks_exact_mut(4).zip(self.coefficients) {
            dst.copy_from_slice(&v.to_le_bytes());
        }
        let crc = CRC32.checksum(out.get(..MAP_LEN - 4).unwrap_or(&[]));
        if let Some(dst) = out.get_mut(MAP_LEN - 4..) {
            dst.copy_from_slice(&crc.to_le_bytes());
        }
        out
    }

    /// Decodes and validates a stored map. Total: any byte string either
    /// gives a valid map or an error.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, RegisterError> {
        let bytes: &[u8; MAP_LEN] = bytes.try_into().map_err(|_| RegisterError::MapLength)?;
        let [m0, m1, m2, m3, version, kind, r0, r1, body @ .., c0, c1, c2, c3] = *bytes;
        if [m0, m1, m2, m3] != MAP_MAGIC {
            return Err(RegisterError::Magic);
        }
        if version != MAP_VERSION || kind != KIND_AFFINE {
            return Err(RegisterError::Version);
        }
        let crc = u32::from_le_bytes([c0, c1, c2, c3]);
        if CRC32.checksum(bytes.get(..MAP_LEN - 4).unwrap_or(&[])) != crc {
            return Err(RegisterError::Crc);
        }
        if r0 != 0 || r1 != 0 {
            return Err(RegisterError::Reserved);
        }
        let mut coefficients = [0i32; 6];
        for (q, chunk) in coefficients.iter_mut().zip(body.chunks_exact(4)) {
            if let [a, b, c, d] = *chunk {
                *q = i32::from_le_bytes([a, b, c, d]);
            }
        }
        Self::new(coefficients)
    }

    /// Sample position of grid pixel `(gx, gy)` in source pixel-centre
    /// coordinates, Q15.17: `(u, v) = (x_src − ½, y_src − ½)`. In range by
    /// the type's invariant for `gx < GRID_WIDTH`, `gy < GRID_HEIGHT`.
    fn position(&self, gx: i32, gy: i32) -> (i32, i32) {
        let [a, b, c, d, e, f] = self.coefficients;
        let (x2, y2) = (2 * gx + 1, 2 * gy + 1);
        (a * x2 + b * y2 + 2 * c - ONE, d * x2 + e * y2 + 2 * f - ONE)
    }
}

fn check_source_size(width: usize, height: usize) -> Result<(), RegisterError> {
    if width == 0 || height == 0 || width > MAX_SOURCE_WIDTH || height > MAX_SOURCE_HEIGHT {
        return Err(RegisterError::SourceSize);
    }
    Ok(())
}

/// One axis of a sample: `None` outside `[0, n)`, else the two neighbour
/// indices and the weight of the second, in 1/2048.
fn axis(pos: i32, n: usize) -> Option<(usize, usize, u32)> {
    // n ≤ 2048, so n·2¹⁷ fits i32 (asserted at compile time above).
    let extent = ((n as i32) << POS_BITS) - ONE;
    if pos < -ONE || pos >= extent {
        return None;
    }
    // Round to 1/2048 pixel (pos + 2⁵ cannot overflow: WORST_POSITION),
    // then clamp to the outermost pixel centres.
    let p = (pos + (1 << (POS_BITS - WEIGHT_BITS - 1))) >> (POS_BITS - WEIGHT_BITS);
    let p = p.clamp(0, ((n as i32) - 1) << WEIGHT_BITS);
    let (i, w) = ((p >> WEIGHT_BITS) as usize, (p & (WEIGHT_ONE as i32 - 1)) as u32);
    Some((i, (i + 1).min(n - 1), w))
}

/// Registers a `C`-channel interleaved source to the grid.
fn register<const C: usize>(
    map: &RegistrationMap,
    src: &[u8],
    src_w: usize,
    src_h: usize,
    out: &mut [u8],
) -> Result<(), RegisterError> {
    check_source_size(src_w, src_h)?;
    if src.len() != src_w * src_h * C || out.len() != GRID_PIXELS * C {
        return Err(RegisterError::Length);
    }
    let px = |i: usize, j: usize, ch: usize| src.get((j * src_w + i) * C + ch).map_or(0, |&v| u32::from(v));
    for (k, dst) in out.chunks_exact_mut(C).enumerate() {
        let (gx, gy) = ((k % GRID_WIDTH) as i32, (k / GRID_WIDTH) as i32);
        let (u, v) = map.position(gx, gy);
        let (Some((i0, i1, wx)), Some((j0, j1, wy))) = (axis(u, src_w), axis(v, src_h)) else {
            dst.fill(FILL);
            continue;
        };
        for (ch, o) in dst.iter_mut().enumerate() {
            let top = px(i0, j0, ch) * (WEIGHT_ONE - wx) + px(i1, j0, ch) * wx;
            let bottom = px(i0, j1, ch) * (WEIGHT_ONE - wx) + px(i1, j1, ch) * wx;
            // ≤ 255·2²² + 2²¹ < 2³²: fits u32; the quotient is ≤ 255.
            let sum = top * (WEIGHT_ONE - wy) + bottom * wy;
            *o = ((sum + (1 << (2 * WEIGHT_BITS - 1))) >> (2 * WEIGHT_BITS)) as u8;
        }
    }
    Ok(())
}

/// Registers an interleaved RGB888 source (`src_w`×`src_h`, 3 bytes a
/// pixel) to the grid: `out` holds [`GRID_PIXELS`]` · 3` bytes, row-major.
pub fn register_rgb(
    map: &RegistrationMap,
    src: &[u8],
    src_w: usize,
    src_h: usize,
    out: &mut [u8],
) -> Result<(), RegisterError> {
    register::<3>(map, src, src_w, src_h, out)
}

/// Registers an 8-bit single-channel source (the IR image after the AGC)
/// to the grid: `out` holds [`GRID_PIXELS`] bytes, row-major.
pub fn register_grey(
    map: &RegistrationMap,
    src: &[u8],
    src_w: usize,
    src_h: usize,
    out: &mut [u8],
) -> Result<(), RegisterError> {
    register::<1>(map, src, src_w, src_h, out)
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use proptest::prelude::*;
    use std::vec;
    use std::vec::Vec;

    /// A deterministic pseudo-random image (xorshift).
    fn image(len: usize, seed: u32) -> Vec<u8> {
        let mut s = seed | 1;
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s >> 24) as u8
            })
            .collect()
    }

    /// Bilinear sampling written from the definition, in f64: grid pixel
    /// centre through the real-valued map, `None` outside the source,
    /// neighbours clamped at the edges.
    fn reference(coefficients: [i32; 6], src: &[u8], w: usize, h: usize, c: usize) -> Vec<Option<f64>> {
        let k: Vec<f64> = coefficients.iter().map(|&q| f64::from(q) / 65536.0).collect();
        let mut out = Vec::new();
        for gy in 0..GRID_HEIGHT {
            for gx in 0..GRID_WIDTH {
                let (x, y) = (gx as f64 + 0.5, gy as f64 + 0.5);
                let xs = k[0] * x + k[1] * y + k[2];
                let ys = k[3] * x + k[4] * y + k[5];
                if !(0.0..w as f64).contains(&xs) || !(0.0..h as f64).contains(&ys) {
                    out.extend(std::iter::repeat_n(None, c));
                    continue;
                }
                let (u, v) = ((xs - 0.5).clamp(0.0, (w - 1) as f64), (ys - 0.5).clamp(0.0, (h - 1) as f64));
                let (i0, j0) = (u.floor() as usize, v.floor() as usize);
                let (i1, j1) = ((i0 + 1).min(w - 1), (j0 + 1).min(h - 1));
                let (fx, fy) = (u - i0 as f64, v - j0 as f64);
                for ch in 0..c {
                    let p = |i: usize, j: usize| f64::from(src[(j * w + i) * c + ch]);
                    let top = p(i0, j0) * (1.0 - fx) + p(i1, j0) * fx;
                    let bottom = p(i0, j1) * (1.0 - fx) + p(i1, j1) * fx;
                    out.push(Some(top * (1.0 - fy) + bottom * fy));
                }
            }
        }
        out
    }

    /// Every output byte within ±1 of the reference (or FILL where it has none).
    fn assert_close(out: &[u8], reference: &[Option<f64>]) {
        assert_eq!(out.len(), reference.len());
        for (k, (&o, r)) in out.iter().zip(reference).enumerate() {
            match r {
                None => assert_eq!(o, FILL, "byte {k}: expected fill"),
                Some(r) => assert!((f64::from(o) - r).abs() <= 1.0, "byte {k}: {o} vs {r}"),
            }
        }
    }

    #[test]
    fn identity_reproduces_the_source_exactly() -> Result<(), RegisterError> {
        let map = RegistrationMap::identity();
        let src = image(GRID_PIXELS * 3, 1);
        let mut out = vec![0u8; GRID_PIXELS * 3];
        register_rgb(&map, &src, GRID_WIDTH, GRID_HEIGHT, &mut out)?;
        assert_eq!(out, src);
        let grey = image(GRID_PIXELS, 2);
        let mut out = vec![0u8; GRID_PIXELS];
        register_grey(&map, &grey, GRID_WIDTH, GRID_HEIGHT, &mut out)?;
        assert_eq!(out, grey);
        assert_eq!(RegistrationMap::from_params(&MapParams::about_centre(1.0, 1.0, 0.0, 80.0, 64.0))?, map);
        Ok(())
    }

    #[test]
    fn scale_by_two_matches_an_f64_box_reference() -> Result<(), RegisterError> {
        // Grid centre (gx + ½)·2 = 2gx + 1: halfway between source pixels
        // 2gx and 2gx + 1, so bilinear sampling is the 2×2 box mean.
        let (w, h) = (2 * GRID_WIDTH, 2 * GRID_HEIGHT);
        let src = image(w * h * 3, 3);
        let map = RegistrationMap::scale(2 * ONE, 2 * ONE)?;
        let mut out = vec![0u8; GRID_PIXELS * 3];
        register_rgb(&map, &src, w, h, &mut out)?;
        for gy in 0..GRID_HEIGHT {
            for gx in 0..GRID_WIDTH {
                for ch in 0..3 {
                    let p = |i: usize, j: usize| f64::from(src[(j * w + i) * 3 + ch]);
                    let (i, j) = (2 * gx, 2 * gy);
                    let mean = (p(i, j) + p(i + 1, j) + p(i, j + 1) + p(i + 1, j + 1)) / 4.0;
                    let got = f64::from(out[(gy * GRID_WIDTH + gx) * 3 + ch]);
                    assert!((got - mean).abs() <= 1.0, "({gx}, {gy}) ch {ch}: {got} vs {mean}");
                }
            }
        }
        assert_close(&out, &reference(map.coefficients(), &src, w, h, 3));
        Ok(())
    }

    #[test]
    fn whole_pixel_translation_shifts_exactly() -> Result<(), RegisterError> {
        let (w, h) = (GRID_WIDTH, GRID_HEIGHT);
        let src = image(w * h, 4);
        for (dx, dy) in [(3i32, -2i32), (-7, 5), (0, 1), (40, 30)] {
            let map = RegistrationMap::translation(dx, dy)?;
            let mut out = vec![0xA5u8; GRID_PIXELS];
            register_grey(&map, &src, w, h, &mut out)?;
            for gy in 0..h as i32 {
                for gx in 0..w as i32 {
                    let (sx, sy) = (gx + dx, gy + dy);
                    let inside = (0..w as i32).contains(&sx) && (0..h as i32).contains(&sy);
                    let want = if inside { src[sy as usize * w + sx as usize] } else { FILL };
                    assert_eq!(out[gy as usize * w + gx as usize], want, "({gx}, {gy}) by ({dx}, {dy})");
                }
            }
        }
        Ok(())
    }

    #[test]
    fn outside_the_source_is_fill_and_the_border_is_exact() -> Result<(), RegisterError> {
        // A 100×64 white source under the identity: the grid's right half
        // and bottom half fall outside it.
        let (w, h) = (100, 64);
        let src = vec![255u8; w * h * 3];
        let mut out = vec![0x5Au8; GRID_PIXELS * 3];
        register_rgb(&RegistrationMap::identity(), &src, w, h, &mut out)?;
        for gy in 0..GRID_HEIGHT {
            for gx in 0..GRID_WIDTH {
                let want = if gx < w && gy < h { 255 } else { FILL };
                assert_eq!(&out[(gy * GRID_WIDTH + gx) * 3..][..3], &[want; 3], "({gx}, {gy})");
            }
        }
        // Far away: everything is fill.
        let far = RegistrationMap::translation(-4096, 4096)?;
        register_rgb(&far, &src, w, h, &mut out)?;
        assert!(out.iter().all(|&b| b == FILL));
        // A half-pixel shift: grid centre x + ½ lands on x_src = gx + 1,
        // inside for gx + 1 < w; the last column samples the edge pixel.
        let half = RegistrationMap::new([ONE, 0, ONE / 2, 0, ONE, 0])?;
        let ramp: Vec<u8> = (0..GRID_PIXELS).map(|k| (k % GRID_WIDTH) as u8).collect();
        let mut grey = vec![0u8; GRID_PIXELS];
        register_grey(&half, &ramp, GRID_WIDTH, GRID_HEIGHT, &mut grey)?;
        for (gx, &got) in grey.iter().enumerate().take(GRID_WIDTH) {
            // Halfway between gx and gx + 1, rounded half up; FILL past the edge.
            let want = if gx + 1 < GRID_WIDTH { (gx + 1) as u8 } else { FILL };
            assert_eq!(got, want, "column {gx}");
        }
        Ok(())
    }

    #[test]
    fn stretch_maps_the_boards_sources_onto_the_grid() -> Result<(), RegisterError> {
        // 200 / 160 = 1.25 and 160 / 128 = 1.25: exact in Q16.16.
        assert_eq!(RegistrationMap::stretch(200, 160)?.coefficients(), [81_920, 0, 0, 0, 81_920, 0]);
        // Lepton: 160 / 160 = 1, 120 / 128 = 0.9375.
        assert_eq!(RegistrationMap::stretch(160, 120)?.coefficients(), [ONE, 0, 0, 0, 61_440, 0]);
        let (w, h) = (200, 160);
        let src = image(w * h * 3, 5);
        let map = RegistrationMap::stretch(w, h)?;
        let mut out = vec![0u8; GRID_PIXELS * 3];
        register_rgb(&map, &src, w, h, &mut out)?;
        assert_close(&out, &reference(map.coefficients(), &src, w, h, 3));
        // The whole source covers the whole grid: no fill.
        let white = vec![255u8; w * h * 3];
        register_rgb(&map, &white, w, h, &mut out)?;
        assert!(out.iter().all(|&b| b == 255));
        assert_eq!(RegistrationMap::stretch(0, 10), Err(RegisterError::SourceSize));
        Ok(())
    }

    #[test]
    fn from_params_rounds_rotates_and_refuses() -> Result<(), RegisterError> {
        let quarter = MapParams {
            scale_x: 1.0,
            scale_y: 2.0,
            rotation: core::f64::consts::FRAC_PI_2,
            offset_x: 300.0,
            offset_y: -1.5,
        };
        // x_src = −2y + 300, y_src = x − 1.5.
        assert_eq!(RegistrationMap::from_params(&quarter)?.coefficients(), [0, -2 * ONE, 300 * ONE, ONE, 0, -98_304]);
        let bad = |p: MapParams| RegistrationMap::from_params(&p);
        assert_eq!(bad(MapParams { scale_x: f64::NAN, ..quarter }), Err(RegisterError::NotFinite));
        assert_eq!(bad(MapParams { offset_y: f64::INFINITY, ..quarter }), Err(RegisterError::NotFinite));
        assert_eq!(bad(MapParams { scale_y: 16.01, ..quarter }), Err(RegisterError::CoefficientRange));
        assert_eq!(bad(MapParams { offset_x: 5000.0, ..quarter }), Err(RegisterError::CoefficientRange));
        assert_eq!(RegistrationMap::new([MAX_LINEAR + 1, 0, 0, 0, ONE, 0]), Err(RegisterError::CoefficientRange));
        assert_eq!(RegistrationMap::new([ONE, 0, 0, 0, ONE, -MAX_OFFSET - 1]), Err(RegisterError::CoefficientRange));
        assert_eq!(RegistrationMap::new([i32::MIN, 0, 0, 0, ONE, 0]), Err(RegisterError::CoefficientRange));
        assert!(
            RegistrationMap::new([-MAX_LINEAR, MAX_LINEAR, -MAX_OFFSET, MAX_LINEAR, -MAX_LINEAR, MAX_OFFSET]).is_ok()
        );
        assert_eq!(RegistrationMap::translation(4097, 0), Err(RegisterError::CoefficientRange));
        Ok(())
    }

    #[test]
    fn wrong_sizes_are_errors_that_write_nothing() -> Result<(), RegisterError> {
        let map = RegistrationMap::identity();
        let src = image(20 * 10 * 3, 6);
        let mut out = vec![0xA5u8; GRID_PIXELS * 3];
        let cases: [(usize, usize, usize, RegisterError); 5] = [
            (20, 10, GRID_PIXELS * 3 - 1, RegisterError::Length),
            (20, 11, GRID_PIXELS * 3, RegisterError::Length),
            (0, 10, GRID_PIXELS * 3, RegisterError::SourceSize),
            (MAX_SOURCE_WIDTH + 1, 1, GRID_PIXELS * 3, RegisterError::SourceSize),
            (1, MAX_SOURCE_HEIGHT + 1, GRID_PIXELS * 3, RegisterError::SourceSize),
        ];
        for (w, h, out_len, err) in cases {
            assert_eq!(register_rgb(&map, &src, w, h, &mut out[..out_len]), Err(err), "{w}×{h}");
            assert!(out.iter().all(|&b| b == 0xA5));
        }
        // Grey with an RGB-sized buffer.
        assert_eq!(register_grey(&map, &src, 20, 10, &mut out), Err(RegisterError::Length));
        assert!(out.iter().all(|&b| b == 0xA5));
        Ok(())
    }

    #[test]
    fn encoding_round_trips_and_refuses_every_truncation_and_bit_flip() -> Result<(), RegisterError> {
        let map = RegistrationMap::new([70_000, -1_234, 12 * ONE + 5, 321, 60_000, -3 * ONE])?;
        let bytes = map.to_bytes();
        assert_eq!(&bytes[..8], b"ORRM\x01\x01\x00\x00");
        assert_eq!(RegistrationMap::from_bytes(&bytes)?, map);
        assert_eq!(RegistrationMap::from_bytes(&RegistrationMap::identity().to_bytes())?, RegistrationMap::identity());
        for n in 0..MAP_LEN {
            assert_eq!(RegistrationMap::from_bytes(&bytes[..n]), Err(RegisterError::MapLength), "length {n}");
        }
        let mut longer = bytes.to_vec();
        longer.push(0);
        assert_eq!(RegistrationMap::from_bytes(&longer), Err(RegisterError::MapLength));
        for bit in 0..MAP_LEN * 8 {
            let mut flipped = bytes;
            flipped[bit / 8] ^= 1 << (bit % 8);
            assert!(RegistrationMap::from_bytes(&flipped).is_err(), "bit {bit}");
        }
        // A well-formed encoding of out-of-range coefficients, or with a
        // reserved byte set, is refused even with a matching CRC.
        let reseal = |mut b: [u8; MAP_LEN]| {
            let crc = CRC32.checksum(&b[..MAP_LEN - 4]);
            b[MAP_LEN - 4..].copy_from_slice(&crc.to_le_bytes());
            b
        };
        let mut wide = bytes;
        wide[8..12].copy_from_slice(&(MAX_LINEAR + 1).to_le_bytes());
        assert_eq!(RegistrationMap::from_bytes(&reseal(wide)), Err(RegisterError::CoefficientRange));
        let mut reserved = bytes;
        reserved[7] = 1;
        assert_eq!(RegistrationMap::from_bytes(&reseal(reserved)), Err(RegisterError::Reserved));
        let mut kind = bytes;
        kind[5] = 2;
        assert_eq!(RegistrationMap::from_bytes(&reseal(kind)), Err(RegisterError::Version));
        Ok(())
    }

    fn coefficient(limit: i32) -> impl Strategy<Value = i32> {
        prop_oneof![Just(-limit), Just(limit), Just(0), -limit..=limit]
    }

    fn valid_map() -> impl Strategy<Value = RegistrationMap> {
        let (lin, off) = (|| coefficient(MAX_LINEAR), || coefficient(MAX_OFFSET));
        (lin(), lin(), off(), lin(), lin(), off()).prop_map(|(a, b, c, d, e, f)| {
            RegistrationMap::new([a, b, c, d, e, f]).unwrap_or(RegistrationMap::identity())
        })
    }

    /// Maps that land on a small source often enough to sample it: scale
    /// within ±2, offsets within ±40 pixels.
    fn near_map() -> impl Strategy<Value = RegistrationMap> {
        let lin = -2 * ONE..=2 * ONE;
        let off = -40 * ONE..=40 * ONE;
        (lin.clone(), lin.clone(), off.clone(), lin.clone(), lin, off).prop_map(|(a, b, c, d, e, f)| {
            RegistrationMap::new([a, b, c, d, e, f]).unwrap_or(RegistrationMap::identity())
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Any valid map, any source size: no panic, no overflow (debug
        /// builds check), and every output byte written (two different
        /// prefills give the same bytes).
        #[test]
        fn any_valid_map_writes_every_pixel(
            map in valid_map(), w in 1usize..48, h in 1usize..40, seed in any::<u32>(), rgb in any::<bool>()
        ) {
            let c = if rgb { 3 } else { 1 };
            let src = image(w * h * c, seed);
            let (mut zeros, mut ones) = (vec![0u8; GRID_PIXELS * c], vec![0xFFu8; GRID_PIXELS * c]);
            for out in [&mut zeros, &mut ones] {
                let r = if rgb { register_rgb(&map, &src, w, h, out) } else { register_grey(&map, &src, w, h, out) };
                prop_assert_eq!(r, Ok(()));
            }
            prop_assert_eq!(&zeros, &ones);
            prop_assert_eq!(RegistrationMap::from_bytes(&map.to_bytes()), Ok(map));
        }

        /// Bilinear sampling within ±1 code of the f64 definition, fill
        /// exactly where the reference falls outside.
        #[test]
        fn sampling_matches_the_f64_reference(map in near_map(), w in 1usize..48, h in 1usize..40, seed in any::<u32>()) {
            let src = image(w * h * 3, seed);
            let mut out = vec![0u8; GRID_PIXELS * 3];
            prop_assert_eq!(register_rgb(&map, &src, w, h, &mut out), Ok(()));
            assert_close(&out, &reference(map.coefficients(), &src, w, h, 3));
        }
    }
}
