//! The query step of an implicit feature pyramid (I-FPN): a feature map
//! read at a finer grid through its four nearest points and their
//! positionally encoded offsets, ready for the decoding MLP (1×1
//! convolutions).
//!
//! Implicit-pose (Sensors 2024, 24(17) 5721) replaces the upsampling of a
//! feature pyramid by a learned query, after LIIF (Chen et al., "Learning
//! Continuous Image Representation with Local Implicit Image Function",
//! CVPR 2021): for a query point `x_q` of the finer grid, take the four
//! nearest points `x_n` of the coarser map, encode each offset
//! `δ = x_q − x_n` as `(δ, sin ω₁δ, cos ω₁δ, …, sin ω_Kδ, cos ω_Kδ)` per
//! axis, concatenate with the latent codes `z(x_n)` and decode with an MLP.
//!
//! # Geometry
//!
//! The finer grid is the input's `factor` times, pixel centres aligned as
//! in every resampling of this crate: output index `i` sits at input
//! coordinate `p = (i + ½)/factor − ½`, its two neighbours on that axis are
//! `n_a = clamp(⌊p⌋ + a, 0, len − 1)` for `a ∈ {0, 1}`, and
//! `δ_a = p − n_a`, in input pixels.
//!
//! # Channels
//!
//! Per output pixel, for the neighbours `(a, b)` = (row, column) in the
//! order `(0,0), (0,1), (1,0), (1,1)`: the `C` latent channels of input
//! pixel `(n_a, n_b)`, requantised to the output's scale, then the `E`
//! codes of the row offset `δ_a`, then the `E` codes of the column offset
//! `δ_b`, where `E = 1 + 2K` ([`encoding_len`]). The output has
//! `4·(C + 2E)` channels.
//!
//! # Integer evaluation
//!
//! The offsets depend only on the geometry, so their codes are computed
//! once, at preparation, in `f64` through `libm` ([`query_axis`]), and
//! quantised to the output's scale: an [`AxisTable`] per axis. The kernel
//! itself only copies, requantises and looks up, so it gives the same bytes
//! on every target.

use crate::KernelError;
use crate::layout::{Tensor, TensorMut};
use crate::quant::{self, Requant};

/// Most Fourier frequencies per axis.
pub const MAX_FREQUENCIES: usize = 16;

/// Codes per offset for `frequencies` frequencies: `δ` and a sine and a
/// cosine for each.
#[must_use]
pub const fn encoding_len(frequencies: usize) -> usize {
    1 + 2 * frequencies
}

/// Output channels of a query of `channels` latent channels with
/// `frequencies` frequencies.
#[must_use]
pub const fn output_channels(channels: usize, frequencies: usize) -> usize {
    4 * (channels + 2 * encoding_len(frequencies))
}

/// The two neighbours of output index `i` on an axis of `in_len` input
/// points read `factor` times finer, with their offsets `δ` in input pixels
/// (see the [module docs](self)): the geometry the float model and
/// [`query_axis`] share. `factor` 0 reads as 1.
#[must_use]
pub fn neighbours(i: usize, factor: usize, in_len: usize) -> [(usize, f64); 2] {
    let p = (i as f64 + 0.5) / factor.max(1) as f64 - 0.5;
    let base = libm::floor(p);
    [0.0, 1.0].map(|a| {
        let n = (base + a).clamp(0.0, in_len.saturating_sub(1) as f64);
        (n as usize, p - n)
    })
}

/// Fills one axis's table: for each of the `factor · in_len` output
/// indices and each of its two neighbours, the neighbour's input index in
/// `index` and the `E` codes of its offset in `codes`, quantised as
/// `clamp(round(v / scale) + zero_point)`.
///
/// # Errors
/// [`KernelError::BadStride`] if `factor` is 0 or over
/// [`crate::layout::MAX_WINDOW`]; [`KernelError::DimensionOutOfRange`] if
/// `in_len` is 0 or does not fit a `u16` index; [`KernelError::BadWindow`]
/// for more than [`MAX_FREQUENCIES`] frequencies or one that is not finite;
/// [`KernelError::BadRequant`] for a scale that is not finite and positive;
/// [`KernelError::BadOffset`] for a zero point outside `i8`;
/// [`KernelError::LengthMismatch`] if `index` is not `2·factor·in_len` long
/// or `codes` not `E` times that.
pub fn query_axis(
    in_len: usize,
    factor: usize,
    frequencies: &[f32],
    scale: f32,
    zero_point: i32,
    index: &mut [i32],
    codes: &mut [i8],
) -> Result<(), KernelError> {
    if factor == 0 || factor > crate::layout::MAX_WINDOW {
        return Err(KernelError::BadStride);
    }
    if in_len == 0 || in_len > usize::from(u16::MAX) {
        return Err(KernelError::DimensionOutOfRange);
    }
    if frequencies.len() > MAX_FREQUENCIES || !frequencies.iter().all(|w| w.is_finite()) {
        return Err(KernelError::BadWindow);
    }
    if !(scale.is_finite() && scale > 0.0) {
        return Err(KernelError::BadRequant);
    }
    quant::check_output_offset(zero_point)?;
    let e = encoding_len(frequencies.len());
    let out_len = in_len * factor;
    if index.len() != 2 * out_len || codes.len() != 2 * out_len * e {
        return Err(KernelError::LengthMismatch);
    }
    let q = |v: f64| (libm::round(v / f64::from(scale)) + f64::from(zero_point)).clamp(-128.0, 127.0) as i8;
    let mut slots = index.iter_mut().zip(codes.chunks_exact_mut(e));
    for i in 0..out_len {
        for (n, delta) in neighbours(i, factor, in_len) {
            let (slot, code) = slots.next().ok_or(KernelError::LengthMismatch)?;
            *slot = i32::try_from(n).map_err(|_| KernelError::DimensionOutOfRange)?;
            let mut values = code.iter_mut();
            if let Some(v) = values.next() {
                *v = q(delta);
            }
            for &w in frequencies {
                let arg = f64::from(w) * delta;
                if let Some(v) = values.next() {
                    *v = q(libm::sin(arg));
                }
                if let Some(v) = values.next() {
                    *v = q(libm::cos(arg));
                }
            }
        }
    }
    Ok(())
}

/// One axis of a query, built by [`query_axis`].
#[derive(Debug, Clone, Copy)]
pub struct AxisTable<'a> {
    /// Two input indices per output index.
    pub index: &'a [i32],
    /// `E` codes per entry of `index`.
    pub codes: &'a [i8],
}

/// Parameters of [`implicit_query`].
#[derive(Debug, Clone, Copy)]
pub struct ImplicitQueryParams<'a> {
    /// Rows of the output per input row (and columns per column).
    pub factor: usize,
    /// Codes per offset, `E` = [`encoding_len`] of the frequencies.
    pub encoding: usize,
    /// The row table (`2 · factor · H` entries).
    pub rows: AxisTable<'a>,
    /// The column table (`2 · factor · W` entries).
    pub cols: AxisTable<'a>,
    /// Minus the input's zero point.
    pub input_offset: i32,
    /// `input_scale / output_scale`.
    pub requant: Requant,
    /// The output's zero point.
    pub output_offset: i32,
}

fn check_axis(t: &AxisTable<'_>, out_len: usize, in_len: usize, e: usize) -> Result<(), KernelError> {
    if t.index.len() != 2 * out_len || t.codes.len() != 2 * out_len * e {
        return Err(KernelError::LengthMismatch);
    }
    if t.index.iter().any(|&n| usize::try_from(n).map_or(true, |n| n >= in_len)) {
        return Err(KernelError::ShapeMismatch);
    }
    Ok(())
}

/// The I-FPN query (see the [module docs](self)): `input` `[N, H, W, C]`
/// read at `[N, factor·H, factor·W, 4·(C + 2E)]`.
///
/// # Errors
/// [`KernelError::OutputShape`] if the output is not that shape;
/// [`KernelError::LengthMismatch`] if a table has the wrong length;
/// [`KernelError::ShapeMismatch`] if a table names an index outside the
/// input; [`KernelError::BadOffset`] for an offset out of range.
pub fn implicit_query(
    input: Tensor<'_>,
    params: &ImplicitQueryParams<'_>,
    output: TensorMut<'_>,
) -> Result<(), KernelError> {
    implicit_query_mapped(input, params, output, |v| params.latent(v))
}

impl ImplicitQueryParams<'_> {
    /// A latent value `v` of the input at the output's quantisation.
    #[must_use]
    pub(crate) fn latent(&self, v: i8) -> i8 {
        quant::finish(i32::from(v) + self.input_offset, self.requant, self.output_offset, quant::Activation::NONE)
    }
}

/// [`implicit_query`] with each latent value mapped by `latent`, which
/// must be [`ImplicitQueryParams::latent`]'s values (the optimised kernel
/// reads them from a table).
pub(crate) fn implicit_query_mapped(
    input: Tensor<'_>,
    params: &ImplicitQueryParams<'_>,
    mut output: TensorMut<'_>,
    latent: impl Fn(i8) -> i8,
) -> Result<(), KernelError> {
    let (is, os) = (input.shape(), output.shape());
    let (f, e) = (params.factor, params.encoding);
    let want_c = 4usize
        .checked_mul(
            is.c.checked_add(e.checked_mul(2).ok_or(KernelError::OutputShape)?).ok_or(KernelError::OutputShape)?,
        )
        .ok_or(KernelError::OutputShape)?;
    if os.n != is.n || Some(os.h) != is.h.checked_mul(f) || Some(os.w) != is.w.checked_mul(f) || os.c != want_c {
        return Err(KernelError::OutputShape);
    }
    quant::check_input_offset(params.input_offset)?;
    quant::check_output_offset(params.output_offset)?;
    check_axis(&params.rows, os.h, is.h, e)?;
    check_axis(&params.cols, os.w, is.w, e)?;
    let mut pixels = output.data_mut().chunks_exact_mut(os.c);
    for n in 0..os.n {
        let rows = params.rows.index.chunks_exact(2).zip(params.rows.codes.chunks_exact(2 * e));
        for (row_index, row_codes) in rows {
            let cols = params.cols.index.chunks_exact(2).zip(params.cols.codes.chunks_exact(2 * e));
            for (col_index, col_codes) in cols {
                let mut slots = pixels.next().ok_or(KernelError::LengthMismatch)?.iter_mut();
                for (&ny, ry) in row_index.iter().zip(row_codes.chunks_exact(e)) {
                    for (&nx, cx) in col_index.iter().zip(col_codes.chunks_exact(e)) {
                        let (ny, nx) = (usize::try_from(ny), usize::try_from(nx));
                        let (Ok(ny), Ok(nx)) = (ny, nx) else { return Err(KernelError::ShapeMismatch) };
                        let z = input.pixel(n, ny, nx).ok_or(KernelError::ShapeMismatch)?;
                        for (&v, slot) in z.iter().zip(slots.by_ref()) {
                            *slot = latent(v);
                        }
                        for (&c, slot) in ry.iter().chain(cx).zip(slots.by_ref()) {
                            *slot = c;
                        }
                    }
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

    /// Tables for one axis as owned vectors.
    fn axis(in_len: usize, factor: usize, freqs: &[f32], scale: f32, zp: i32) -> (Vec<i32>, Vec<i8>) {
        let e = encoding_len(freqs.len());
        let (mut index, mut codes) = (vec![0i32; 2 * in_len * factor], vec![0i8; 2 * in_len * factor * e]);
        query_axis(in_len, factor, freqs, scale, zp, &mut index, &mut codes).unwrap();
        (index, codes)
    }

    /// Parameters over two tables with identity requantisation and no
    /// offsets (raw offsets only: `E = 1`).
    fn plain<'a>(
        factor: usize,
        rows: &'a (Vec<i32>, Vec<i8>),
        cols: &'a (Vec<i32>, Vec<i8>),
    ) -> ImplicitQueryParams<'a> {
        ImplicitQueryParams {
            factor,
            encoding: 1,
            rows: AxisTable { index: &rows.0, codes: &rows.1 },
            cols: AxisTable { index: &cols.0, codes: &cols.1 },
            input_offset: 0,
            requant: Requant::IDENTITY,
            output_offset: 0,
        }
    }

    #[test]
    fn offsets_follow_the_centre_aligned_grid() {
        // 2 input columns at factor 2: p = −0.25, 0.25, 0.75, 1.25.
        let (index, codes) = axis(2, 2, &[], 1.0 / 64.0, 0);
        assert_eq!(index, [0, 0, 0, 1, 0, 1, 1, 1]);
        // δ = p − n, ×64: (−0.25, −0.25), (0.25, −0.75), (0.75, −0.25), (0.25, 0.25).
        assert_eq!(codes, [-16, -16, 16, -48, 48, -16, 16, 16]);
    }

    #[test]
    fn fourier_codes_are_sine_and_cosine_of_the_offset() {
        // ω = π, δ = 0.25 (second output index, first neighbour): sin = cos = √½.
        let (_, codes) = axis(2, 2, &[core::f32::consts::PI], 1.0 / 100.0, 3);
        let e = encoding_len(1);
        let entry = &codes[2 * e..3 * e];
        assert_eq!(entry, [25 + 3, 71 + 3, 71 + 3]);
        // δ = −0.75 (its second neighbour): sin(−0.75π) = −√½, cos = −√½.
        assert_eq!(&codes[3 * e..4 * e], [-75 + 3, -71 + 3, -71 + 3]);
    }

    #[test]
    fn the_query_gathers_the_four_neighbours_and_their_codes() {
        // Input 1×1×2×2 (one row, two columns, two channels); factor 2.
        let input = [10i8, 11, 20, 21];
        let (rows, cols) = (axis(1, 2, &[], 1.0 / 64.0, 0), axis(2, 2, &[], 1.0 / 64.0, 0));
        let params = plain(2, &rows, &cols);
        let c = output_channels(2, 0);
        assert_eq!(c, 16);
        let mut out = vec![0i8; 2 * 4 * c];
        implicit_query(
            Tensor::new(Shape::new(1, 1, 2, 2), &input).unwrap(),
            &params,
            TensorMut::new(Shape::new(1, 2, 4, c), &mut out).unwrap(),
        )
        .unwrap();
        // Output (row 1, column 1): rows p = 0.25 → neighbours 0, 0 (clamped),
        // δ = 0.25, 0.25; columns p = 0.25 → neighbours 0, 1, δ = 0.25, −0.75.
        let px = &out[(4 + 1) * c..(4 + 2) * c];
        assert_eq!(
            px,
            [
                10, 11, 16, 16, // (0,0): z(0,0), δy, δx
                20, 21, 16, -48, // (0,1): z(0,1)
                10, 11, 16, 16, // (1,0): row neighbour clamped to 0
                20, 21, 16, -48, // (1,1)
            ]
        );
    }

    #[test]
    fn latents_are_requantised_to_the_output_scale() {
        let input = [100i8, -100];
        let (rows, cols) = (axis(1, 1, &[], 0.5, 0), axis(1, 1, &[], 0.5, 0));
        let params = ImplicitQueryParams {
            input_offset: 4,
            requant: quant::quantize_multiplier(0.25).unwrap(),
            output_offset: -3,
            ..plain(1, &rows, &cols)
        };
        let c = output_channels(2, 0);
        let mut out = vec![0i8; c];
        implicit_query(
            Tensor::new(Shape::new(1, 1, 1, 2), &input).unwrap(),
            &params,
            TensorMut::new(Shape::new(1, 1, 1, c), &mut out).unwrap(),
        )
        .unwrap();
        // (100 + 4)·0.25 − 3 = 23; (−100 + 4)·0.25 − 3 = −27; δ = 0 at factor 1.
        assert_eq!(&out[..4], [23, -27, 0, 0]);
    }

    #[test]
    fn bad_parameters_are_errors() {
        let mut index = vec![0i32; 4];
        let mut codes = vec![0i8; 4];
        assert_eq!(query_axis(1, 0, &[], 1.0, 0, &mut index, &mut codes), Err(KernelError::BadStride));
        assert_eq!(query_axis(0, 2, &[], 1.0, 0, &mut index, &mut codes), Err(KernelError::DimensionOutOfRange));
        assert_eq!(query_axis(1, 2, &[f32::NAN], 1.0, 0, &mut index, &mut codes), Err(KernelError::BadWindow));
        assert_eq!(query_axis(1, 2, &[], 0.0, 0, &mut index, &mut codes), Err(KernelError::BadRequant));
        assert_eq!(query_axis(1, 2, &[], 1.0, 200, &mut index, &mut codes), Err(KernelError::BadOffset));
        assert_eq!(query_axis(1, 2, &[], 1.0, 0, &mut index[..3], &mut codes), Err(KernelError::LengthMismatch));
        query_axis(1, 2, &[], 1.0, 0, &mut index, &mut codes).unwrap();

        let input = [0i8; 2];
        let tensor = || Tensor::new(Shape::new(1, 1, 1, 2), &input).unwrap();
        let mut bad_index = index.clone();
        bad_index[1] = 1;
        let table = (index.clone(), codes.clone());
        let base = plain(2, &table, &table);
        let c = output_channels(2, 0);
        let mut out = vec![0i8; 4 * c];
        let run = |p: &ImplicitQueryParams<'_>, out: &mut [i8], shape: Shape| {
            implicit_query(tensor(), p, TensorMut::new(shape, out).unwrap())
        };
        assert_eq!(run(&base, &mut out, Shape::new(1, 2, 2, c)), Ok(()));
        assert_eq!(run(&base, &mut out[..2 * c], Shape::new(1, 1, 2, c)), Err(KernelError::OutputShape));
        let wrong = ImplicitQueryParams { rows: AxisTable { index: &bad_index, codes: &codes }, ..base };
        assert_eq!(run(&wrong, &mut out, Shape::new(1, 2, 2, c)), Err(KernelError::ShapeMismatch));
        let short = ImplicitQueryParams { cols: AxisTable { index: &index[..2], codes: &codes }, ..base };
        assert_eq!(run(&short, &mut out, Shape::new(1, 2, 2, c)), Err(KernelError::LengthMismatch));
        let offset = ImplicitQueryParams { input_offset: 300, ..base };
        assert_eq!(run(&offset, &mut out, Shape::new(1, 2, 2, c)), Err(KernelError::BadOffset));
    }
}
