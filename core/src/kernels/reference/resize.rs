//! Bilinear upsampling by an integer factor per axis.
//!
//! TFLite `RESIZE_BILINEAR` int8 semantics with `half_pixel_centers = true`
//! and `align_corners = false`, along the integer path of TFLite's
//! reference kernel (`reference_ops::ResizeBilinearInteger` and
//! `ComputeInterpolationValuesInteger` in
//! `tensorflow/lite/kernels/internal/reference/resize_bilinear.h`, default
//! rounding, i.e. without `TFLITE_SINGLE_ROUNDING`). The raw int8 values
//! are interpolated, so the output keeps the input's quantisation: the
//! weights sum to one, zero point included.
//!
//! # Fixed point
//!
//! Per axis, with `n` input and `m = factor · n` output indices, all
//! coordinates in input pixels with 10 fractional bits:
//!
//! - the scale `n / m`, rounded: `s = ⌊(2¹⁰·n + ⌊m/2⌋) / m⌋`;
//! - output index `i` sits at `(i + ½)·s − ½`:
//!   `v = i·s + ⌊s/2⌋ − 2⁹`;
//! - its neighbours are `i₀ = clamp(trunc(v / 2¹⁰), 0, n − 1)` and
//!   `i₁ = min(trunc((v + 2¹⁰ − 1) / 2¹⁰), n − 1)`, at offset
//!   `d = v − 2¹⁰·i₀` from the first.
//!
//! With `dy`, `dx` the offsets of the row and the column, each channel is
//!
//! ```text
//! acc = x(y₀,x₀)·(2¹⁰−dy)·(2¹⁰−dx) + x(y₁,x₀)·dy·(2¹⁰−dx)
//!     + x(y₀,x₁)·(2¹⁰−dy)·dx       + x(y₁,x₁)·dy·dx          (i64)
//! out = (acc + sign(acc)·2¹⁹) / 2²⁰                          (truncating)
//! ```
//!
//! that is, `acc / 2²⁰` rounded half away from zero (a zero `acc` takes the
//! negative nudge, which truncates to 0 all the same).
//!
//! # Against the ideal grid
//!
//! For a factor that is a power of two, `s = 2¹⁰/factor` exactly and every
//! output is the half-pixel bilinear value at its exact position, rounded
//! half away from zero. For any other factor the rounded `s` drifts: by
//! output index `i` the position is off by about `i·|s − 2¹⁰/factor| / 2¹⁰`
//! pixels. That drift is TFLite's and is kept.
//!
//! # One departure from TFLite
//!
//! TFLite does not clamp `i₀` above. For some geometries the drift carries
//! the last positions to or past `n` (factor 6 from `n = 299` on, factor 5
//! from `n = 615`, …) and TFLite then reads past the end of the input. Here
//! `i₀` is clamped to `n − 1` as well: then `i₀ = i₁`, `d ≥ 2¹⁰`, the two
//! weights on the axis still sum to `2¹⁰`, and the output is the edge value
//! — the value TFLite gives for every position in `[n − 1, n)`. Wherever
//! TFLite reads inside the input, the two agree bit for bit.

use crate::KernelError;
use crate::layout::{MAX_WINDOW, Tensor, TensorMut};

/// Upsampling factors of a bilinear resize. The resize keeps the input's
/// quantisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ResizeBilinearParams {
    /// Output rows per input row, `1..=MAX_WINDOW`.
    pub factor_h: usize,
    /// Output columns per input column, `1..=MAX_WINDOW`.
    pub factor_w: usize,
}

/// One in fixed point: 10 fractional bits.
const ONE: i64 = 1 << 10;

/// The two neighbours of one output index on one axis, and the offset of
/// the position from the first, with 10 fractional bits.
#[derive(Debug, Clone, Copy)]
struct Tap {
    lo: usize,
    hi: usize,
    offset: i64,
}

impl Tap {
    /// TFLite's `ComputeInterpolationValuesInteger` with half-pixel centres,
    /// `i₀` clamped above as well (see the [module docs](self)). `scale` is
    /// [`scale_10`] of the axis; `index < m <= MAX_DIM` and
    /// `1 <= len <= MAX_DIM`, so every product stays far inside `i64`.
    fn new(index: usize, scale: i64, len: usize) -> Self {
        let last = len as i64 - 1;
        let v = index as i64 * scale + scale / 2 - ONE / 2;
        // `/` truncates toward zero, as C's does.
        let lo = (v / ONE).clamp(0, last);
        let hi = ((v + ONE - 1) / ONE).min(last);
        // `v > -2¹⁰`, so `hi >= 0`; both are in `0..len`.
        Self { lo: lo as usize, hi: hi.max(0) as usize, offset: v - ONE * lo }
    }
}

/// TFLite's `scale_10` of an axis of `input` indices resized to `output`:
/// `⌊(2¹⁰·input + ⌊output/2⌋) / output⌋`. Both are in `1..=MAX_DIM`.
fn scale_10(input: usize, output: usize) -> i64 {
    let (n, m) = (input as i64, output as i64);
    (ONE * n + m / 2) / m
}

/// Bilinear upsampling `[N, H, W, C] -> [N, factor_h·H, factor_w·W, C]`,
/// TFLite `RESIZE_BILINEAR` int8 semantics with half-pixel centres (see the
/// [module docs](self) for the fixed-point formula).
///
/// # Errors
/// [`KernelError::BadStride`] if a factor is 0 or over [`MAX_WINDOW`];
/// [`KernelError::OutputShape`] if the output is not
/// `[N, factor_h·H, factor_w·W, C]`. Nothing is written on an error.
pub fn resize_bilinear(
    input: Tensor<'_>,
    params: &ResizeBilinearParams,
    mut output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let (fh, fw) = (params.factor_h, params.factor_w);
    if fh == 0 || fh > MAX_WINDOW || fw == 0 || fw > MAX_WINDOW {
        return Err(KernelError::BadStride);
    }
    let (is, os) = (input.shape(), output.shape());
    if os.n != is.n || Some(os.h) != is.h.checked_mul(fh) || Some(os.w) != is.w.checked_mul(fw) || os.c != is.c {
        return Err(KernelError::OutputShape);
    }
    // Both shapes are validated tensors: every extent is in 1..=MAX_DIM.
    let (scale_h, scale_w) = (scale_10(is.h, os.h), scale_10(is.w, os.w));

    let mut pixels = output.data_mut().chunks_exact_mut(os.c);
    for n in 0..os.n {
        for oy in 0..os.h {
            let ty = Tap::new(oy, scale_h, is.h);
            let (wy0, wy1) = (ONE - ty.offset, ty.offset);
            for ox in 0..os.w {
                let tx = Tap::new(ox, scale_w, is.w);
                let (wx0, wx1) = (ONE - tx.offset, tx.offset);
                let at = |y: usize, x: usize| input.pixel(n, y, x).ok_or(KernelError::LengthMismatch);
                let (p00, p10) = (at(ty.lo, tx.lo)?, at(ty.hi, tx.lo)?);
                let (p01, p11) = (at(ty.lo, tx.hi)?, at(ty.hi, tx.hi)?);
                let (w00, w10, w01, w11) = (wy0 * wx0, wy1 * wx0, wy0 * wx1, wy1 * wx1);
                let out = pixels.next().ok_or(KernelError::LengthMismatch)?;
                let taps = p00.iter().zip(p10).zip(p01.iter().zip(p11));
                for (slot, ((&a, &b), (&c, &d))) in out.iter_mut().zip(taps) {
                    let acc = i64::from(a) * w00 + i64::from(b) * w10 + i64::from(c) * w01 + i64::from(d) * w11;
                    let round = if acc > 0 { 1 << 19 } else { -(1 << 19) };
                    // The weights on distinct pixels are non-negative and sum
                    // to 2²⁰ (a negative or over-one offset only arises with
                    // lo == hi), so the quotient is already an i8; the clamp
                    // never acts.
                    *slot = ((acc + round) / (1 << 20)).clamp(-128, 127) as i8;
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    extern crate std;

    use std::vec;
    use std::vec::Vec;

    use super::*;
    use crate::layout::Shape;

    /// A tiny deterministic generator (xorshift32).
    struct Rng(u32);

    impl Rng {
        fn next(&mut self) -> u32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 17;
            self.0 ^= self.0 << 5;
            self.0
        }

        /// Uniform-enough in `lo..=hi` for tests.
        fn range(&mut self, lo: usize, hi: usize) -> usize {
            lo + self.next() as usize % (hi - lo + 1)
        }

        fn values(&mut self, len: usize) -> Vec<i8> {
            (0..len).map(|_| (self.next() >> 24) as u8 as i8).collect()
        }
    }

    fn params(factor_h: usize, factor_w: usize) -> ResizeBilinearParams {
        ResizeBilinearParams { factor_h, factor_w }
    }

    /// Runs the kernel into a fresh output of the upsampled shape.
    fn resize(input: &[i8], shape: Shape, factor_h: usize, factor_w: usize) -> Vec<i8> {
        let out_shape = Shape::new(shape.n, shape.h * factor_h, shape.w * factor_w, shape.c);
        let mut out = vec![0i8; out_shape.elements().unwrap()];
        resize_bilinear(
            Tensor::new(shape, input).unwrap(),
            &params(factor_h, factor_w),
            TensorMut::new(out_shape, &mut out).unwrap(),
        )
        .unwrap();
        out
    }

    /// Position of output index `i` on the ideal half-pixel grid.
    fn ideal(i: usize, factor: usize, _len: usize) -> f64 {
        (i as f64 + 0.5) / factor as f64 - 0.5
    }

    /// Position of output index `i` on TFLite's grid, `v / 2¹⁰`.
    fn tflite(i: usize, factor: usize, len: usize) -> f64 {
        let s = scale_10(len, len * factor);
        (i as f64 * s as f64 + (s / 2) as f64 - 512.0) / 1024.0
    }

    /// Bilinear resampling from the definition, in f64: output index `i`
    /// of an axis of `len` inputs reads at `pos(i, factor, len)` clamped to
    /// `[0, len − 1]`, between `⌊p⌋` and `min(⌊p⌋ + 1, len − 1)`.
    fn reference(input: &[i8], s: Shape, fh: usize, fw: usize, pos: impl Fn(usize, usize, usize) -> f64) -> Vec<f64> {
        let axis = |i: usize, f: usize, len: usize| {
            let p = pos(i, f, len).clamp(0.0, (len - 1) as f64);
            let lo = p.floor() as usize;
            (lo, (lo + 1).min(len - 1), p - lo as f64)
        };
        let x = |n: usize, y: usize, w: usize, c: usize| f64::from(input[s.offset(n, y, w, c)]);
        let mut out = Vec::new();
        for n in 0..s.n {
            for oy in 0..s.h * fh {
                let (y0, y1, fy) = axis(oy, fh, s.h);
                for ox in 0..s.w * fw {
                    let (x0, x1, fx) = axis(ox, fw, s.w);
                    for c in 0..s.c {
                        let top = x(n, y0, x0, c) * (1.0 - fx) + x(n, y0, x1, c) * fx;
                        let bottom = x(n, y1, x0, c) * (1.0 - fx) + x(n, y1, x1, c) * fx;
                        out.push(top * (1.0 - fy) + bottom * fy);
                    }
                }
            }
        }
        out
    }

    /// Largest distance between the clamped TFLite and ideal positions on
    /// an axis.
    fn drift(len: usize, factor: usize) -> f64 {
        let clamp = |p: f64| p.clamp(0.0, (len - 1) as f64);
        (0..len * factor)
            .map(|i| (clamp(tflite(i, factor, len)) - clamp(ideal(i, factor, len))).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn a_row_doubles_to_the_quarter_points() {
        // Two pixels, two channels: (0, 0) and (10, −10). At ×2 the columns
        // sit at −¼ (clamped to 0), ¼, ¾ and 1¼ (clamped to 1): 2.5 and 7.5
        // round half away from zero.
        let out = resize(&[0, 0, 10, -10], Shape::new(1, 1, 2, 2), 1, 2);
        assert_eq!(out, [0, 0, 3, -3, 8, -8, 10, -10]);
    }

    #[test]
    fn a_square_doubles_along_both_axes() {
        // x(y, x) = 80·y + 40·x is linear, so bilinear reproduces it at the
        // clamped positions 0, ¼, ¾, 1 on each axis.
        let out = resize(&[0, 40, 80, 120], Shape::new(1, 2, 2, 1), 2, 2);
        let along = [0.0, 0.25, 0.75, 1.0];
        let want: Vec<i8> =
            along.iter().flat_map(|py| along.iter().map(move |px| (80.0 * py + 40.0 * px) as i8)).collect();
        assert_eq!(out, want);
    }

    #[test]
    fn tflite_scale_for_three() {
        // n = 2, m = 6: s = ⌊(2048 + 3)/6⌋ = 341, v = 341·i + 170 − 512.
        // i = 2: v = 340 → x0 + (x1 − x0)·340/1024 = 100·340/1024 = 33.2 → 33.
        // i = 3: v = 681 → 66.5039 → 67; i = 5: v = 1363, both neighbours 1.
        let out = resize(&[0, 100], Shape::new(1, 1, 2, 1), 1, 3);
        assert_eq!(out, [0, 0, 33, 67, 100, 100]);
    }

    #[test]
    fn a_constant_image_stays_constant() {
        let mut rng = Rng(7);
        for value in [-128i8, -1, 0, 42, 127] {
            for (fh, fw) in [(1, 1), (2, 3), (5, 7), (6, 1), (13, 4), (MAX_WINDOW, 1)] {
                let shape = Shape::new(rng.range(1, 2), rng.range(1, 5), rng.range(1, 5), rng.range(1, 3));
                let input = vec![value; shape.elements().unwrap()];
                assert!(resize(&input, shape, fh, fw).iter().all(|&v| v == value), "{value} at ×({fh}, {fw})");
            }
        }
    }

    #[test]
    fn factor_one_is_the_identity() {
        let mut rng = Rng(11);
        for _ in 0..20 {
            let shape = Shape::new(rng.range(1, 2), rng.range(1, 9), rng.range(1, 9), rng.range(1, 4));
            let input = rng.values(shape.elements().unwrap());
            assert_eq!(resize(&input, shape, 1, 1), input);
        }
    }

    #[test]
    fn edges_clamp_to_the_border_pixels() {
        // At ×4 the first two and last two indices of each axis lie outside
        // [0, n − 1] (−⅜, −⅛ and n − ⅞, n − ⅝): they take the edge values.
        let shape = Shape::new(1, 3, 3, 1);
        let input = Rng(3).values(9);
        let out = resize(&input, shape, 4, 4);
        let at = |y: usize, x: usize| out[y * 12 + x];
        for (ys, iy) in [(0..2, 0), (10..12, 2)] {
            for (xs, ix) in [(0..2, 0), (10..12, 2)] {
                for y in ys.clone() {
                    for x in xs.clone() {
                        assert_eq!(at(y, x), input[iy * 3 + ix], "corner ({y}, {x})");
                    }
                }
            }
        }
        // Along the top edge rows 0 and 1 are row 0 resampled on one axis.
        let top = resize(&input[..3], Shape::new(1, 1, 3, 1), 1, 4);
        assert_eq!(&out[..12], top.as_slice());
        assert_eq!(&out[12..24], top.as_slice());
    }

    #[test]
    fn drift_past_the_input_takes_the_edge_value() {
        // Factor 6 from 299 rows: s = 171 (2¹⁰/6 ≈ 170.7), and the last
        // index reaches v = 299·2¹⁰, where TFLite reads row 299. Here it is
        // the last row, which the f64 model of TFLite's grid agrees with.
        let shape = Shape::new(1, 299, 1, 2);
        assert_eq!(scale_10(299, 6 * 299), 171);
        assert_eq!(Tap::new(6 * 299 - 1, 171, 299).lo, 298);
        let input = Rng(5).values(shape.elements().unwrap());
        let out = resize(&input, shape, 6, 1);
        assert_eq!(&out[out.len() - 2..], &input[input.len() - 2..]);
        let want = reference(&input, shape, 6, 1, tflite);
        assert!(out.iter().zip(&want).all(|(&q, &v)| q == v.round() as i8));
    }

    #[test]
    fn bad_parameters_are_errors_and_write_nothing() {
        let input = [1i8, 2, 3, 4, 5, 6];
        let tensor = || Tensor::new(Shape::new(1, 1, 3, 2), &input).unwrap();
        let run = |p: ResizeBilinearParams, shape: Shape| {
            let mut out = vec![99i8; shape.elements().unwrap()];
            let result = resize_bilinear(tensor(), &p, TensorMut::new(shape, &mut out).unwrap());
            if result.is_err() {
                assert!(out.iter().all(|&v| v == 99), "written before an error");
            }
            result
        };
        assert_eq!(run(params(2, 2), Shape::new(1, 2, 6, 2)), Ok(()));
        assert_eq!(run(params(0, 2), Shape::new(1, 1, 6, 2)), Err(KernelError::BadStride));
        assert_eq!(run(params(2, 0), Shape::new(1, 2, 3, 2)), Err(KernelError::BadStride));
        // The output 1 × (MAX_WINDOW + 1) is a valid tensor: the factor
        // itself is what is refused.
        assert_eq!(run(params(MAX_WINDOW + 1, 1), Shape::new(1, MAX_WINDOW + 1, 3, 2)), Err(KernelError::BadStride));
        assert_eq!(
            run(params(1, MAX_WINDOW + 1), Shape::new(1, 1, 3 * (MAX_WINDOW + 1), 2)),
            Err(KernelError::BadStride)
        );
        assert_eq!(run(params(MAX_WINDOW, 1), Shape::new(1, MAX_WINDOW, 3, 2)), Ok(()));
        for wrong in [
            Shape::new(2, 2, 6, 2), // batch
            Shape::new(1, 3, 6, 2), // height
            Shape::new(1, 2, 5, 2), // width
            Shape::new(1, 2, 6, 1), // channels
            Shape::new(1, 1, 3, 2), // not upsampled at all
        ] {
            assert_eq!(run(params(2, 2), wrong), Err(KernelError::OutputShape), "{wrong:?}");
        }
    }

    /// Random shapes and factors against the f64 definition. On TFLite's
    /// own grid the kernel is exact (the fixed-point sum is the f64 value
    /// times 2²⁰, and both round half away from zero). Against the ideal
    /// half-pixel grid it is exact for power-of-two factors, and otherwise
    /// off by at most rounding plus the grid drift times the largest step
    /// between neighbours (255).
    #[test]
    fn matches_f64_half_pixel_bilinear() {
        let mut rng = Rng(0x2545_f491);
        for case in 0..400 {
            let shape = Shape::new(rng.range(1, 2), rng.range(1, 8), rng.range(1, 8), rng.range(1, 3));
            let (fh, fw) = (rng.range(1, 8), rng.range(1, 8));
            let input = rng.values(shape.elements().unwrap());
            let out = resize(&input, shape, fh, fw);
            let on_grid = reference(&input, shape, fh, fw, tflite);
            let exact = reference(&input, shape, fh, fw, ideal);
            let bound = 0.5 + 255.0 * (drift(shape.h, fh) + drift(shape.w, fw)) + 1e-9;
            for ((&q, &g), &e) in out.iter().zip(&on_grid).zip(&exact) {
                assert_eq!(q, g.round() as i8, "case {case}: {shape:?} ×({fh}, {fw}) on TFLite's grid");
                if fh.is_power_of_two() && fw.is_power_of_two() {
                    assert_eq!(q, e.round() as i8, "case {case}: {shape:?} ×({fh}, {fw}) on the ideal grid");
                } else {
                    assert!((f64::from(q) - e).abs() <= bound, "case {case}: {shape:?} ×({fh}, {fw}): {q} vs {e}");
                }
            }
        }
    }
}
