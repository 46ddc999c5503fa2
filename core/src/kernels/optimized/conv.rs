//! 2-D convolution with the window's geometry worked out once per output
//! pixel instead of once per tap and output channel.

use crate::KernelError;
use crate::kernels::reference::conv::{ConvParams, ConvWeights, Direction, check_dense};
use crate::layout::{Tensor, TensorMut};
use crate::quant::{self, ChannelParams};

// The dot products: on the DSP extension where the firmware turns it on,
// else the portable loops.
#[cfg(not(all(feature = "arm-dsp", target_arch = "arm")))]
use super::dot::{dot, dot2, dot2x2};
#[cfg(all(feature = "arm-dsp", target_arch = "arm"))]
use super::dsp::{dot, dot2, dot2x2};

/// 2-D convolution: [`reference::conv2d`](crate::kernels::reference::conv2d)'s
/// signature, checks (its own, so the same error for the same bad input,
/// before anything is written) and outputs, bit for bit.
///
/// The reference finds each tap's input pixel through the window geometry
/// for every output channel. Here the taps of an output pixel that fall
/// inside the input are one range of filter rows and one of filter columns
/// ([`Axis::forward_taps`](crate::kernels::Axis::forward_taps)), found once
/// for all its channels; with a dilation of 1 along the width, the columns
/// of one filter row are a single run of `columns × channels` bytes both in
/// the NHWC input and in the OHWI filter, so each filter row is one dot
/// product. Two neighbouring output pixels whose windows reach the same
/// taps (every pair away from the padded edges) are computed together,
/// their runs `stride × channels` bytes apart in the input, so that each
/// filter byte is loaded once for both (CMSIS-NN's 2 × 2 blocking: two
/// output channels by two pixels). The accumulator is the same integer:
/// every partial sum is bounded by the depth check
/// ([`quant::check_depth`]), so no grouping of the products overflows and
/// int32 addition is exact.
pub fn conv2d(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    mut output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
    let (ay, ax, channels) = check_dense(&input, weights, params, &output, Direction::Forward)?;

    let ic = is.c;
    let (row_len, filter_row_len) = (is.w * ic, fs.w * ic);
    let mut pixels = output.data_mut().chunks_exact_mut(os.c);
    // Extents are at least 1 (`Shape::elements`), so no chunk length is 0.
    for image in input.data().chunks_exact(is.h * row_len) {
        for oy in 0..os.h {
            let rows = ay.forward_taps(oy, is.h);
            // The input row of the first tap row inside the input.
            let top = (oy * ay.stride + rows.start * ay.dilation).saturating_sub(ay.pad);
            let mut ox = 0;
            while ox < os.w {
                let cols = ax.forward_taps(ox, is.w);
                // The next pixel's window reaches the same taps, `stride`
                // input columns on.
                let paired = ox + 1 < os.w && ax.forward_taps(ox + 1, is.w) == cols;
                let (first_col, col_count) = (cols.start, cols.len());
                let left = (ox * ax.stride + first_col * ax.dilation).saturating_sub(ax.pad);
                // The window's runs: (input start, filter start, length).
                let runs = || {
                    rows.clone().enumerate().flat_map(move |(j, ky)| {
                        let x_row = (top + j * ay.dilation) * row_len + left * ic;
                        let w_row = ky * filter_row_len + first_col * ic;
                        let (count, len) = if ax.dilation == 1 { (1, col_count * ic) } else { (col_count, ic) };
                        (0..count).map(move |i| (x_row + i * ax.dilation * ic, w_row + i * ic, len))
                    })
                };
                let out = pixels.next().ok_or(KernelError::LengthMismatch)?;
                if paired {
                    let next = pixels.next().ok_or(KernelError::LengthMismatch)?;
                    output_pixel_pair([out, next], image, ax.stride * ic, weights, &channels, params, runs)?;
                    ox += 2;
                } else {
                    output_pixel(out, image, weights, &channels, params, runs)?;
                    ox += 1;
                }
            }
        }
    }
    Ok(())
}

/// Transposed 2-D convolution:
/// [`reference::transpose_conv2d`](crate::kernels::reference::transpose_conv2d)'s
/// signature, checks (its own) and outputs, bit for bit.
///
/// The reference tries every tap of the window for every output channel of
/// an output pixel, with a division and a remainder each. With a dilation
/// of 1 (the only one the blob format gives a transposed convolution) the
/// taps that reach an output pixel are every `stride`-th one along each
/// axis ([`Axis::transposed_taps`](crate::kernels::Axis::transposed_taps)),
/// each reading one input pixel: a 2×2 stride-2 layer has one tap per
/// output pixel, a 1×1 stride-1 layer is a 1×1 convolution. Another
/// dilation runs the reference kernel.
pub fn transpose_conv2d(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    mut output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
    let (ay, ax, channels) = check_dense(&input, weights, params, &output, Direction::Transposed)?;
    let (Some(_), Some(_)) = (ay.transposed_taps(0, is.h), ax.transposed_taps(0, is.w)) else {
        return crate::kernels::reference::transpose_conv2d(input, weights, params, output);
    };
    let ic = is.c;
    let row_len = is.w * ic;
    let mut pixels = output.data_mut().chunks_exact_mut(os.c);
    for image in input.data().chunks_exact(is.h * row_len) {
        for oy in 0..os.h {
            let rows = ay.transposed_taps(oy, is.h).ok_or(KernelError::BadStride)?;
            for ox in 0..os.w {
                let cols = ax.transposed_taps(ox, is.w).ok_or(KernelError::BadStride)?;
                let runs = || {
                    let cols = cols.clone();
                    rows.clone().flat_map(move |(ky, iy)| {
                        cols.clone().map(move |(kx, ix)| ((iy * is.w + ix) * ic, (ky * fs.w + kx) * ic, ic))
                    })
                };
                let out = pixels.next().ok_or(KernelError::LengthMismatch)?;
                output_pixel(out, image, weights, &channels, params, runs)?;
            }
        }
    }
    Ok(())
}

/// One output pixel of a dense convolution: for each output channel, the
/// sum over the window's `runs` (input start in `image`, filter start,
/// length) of their dot products, plus bias, requantised. Two output
/// channels at a time share each input load.
#[inline]
fn output_pixel<R: Iterator<Item = (usize, usize, usize)>>(
    out: &mut [i8],
    image: &[i8],
    weights: &ConvWeights<'_>,
    channels: &ChannelParams<'_>,
    params: &ConvParams,
    runs: impl Fn() -> R,
) -> Result<(), KernelError> {
    let offset = params.input_offset;
    let finish = |acc: i32, bias: i32, requant| {
        quant::finish(acc.wrapping_add(bias), requant, params.output_offset, params.activation)
    };
    let mut filters = weights.filter.data().chunks_exact(weights.filter.shape().item_len());
    let mut params_of = channels.iter();
    let mut slots = out.iter_mut();
    while let (Some(slot), Some(filter), Some((bias, requant))) = (slots.next(), filters.next(), params_of.next()) {
        if let (Some(slot2), Some(filter2), Some((bias2, requant2))) = (slots.next(), filters.next(), params_of.next())
        {
            let (mut acc, mut acc2) = (0i32, 0i32);
            for (x, w, len) in runs() {
                let (a, b) = dot2(run(image, x, len)?, offset, run(filter, w, len)?, run(filter2, w, len)?);
                (acc, acc2) = (acc.wrapping_add(a), acc2.wrapping_add(b));
            }
            (*slot, *slot2) = (finish(acc, bias, requant), finish(acc2, bias2, requant2));
        } else {
            let mut acc = 0i32;
            for (x, w, len) in runs() {
                acc = acc.wrapping_add(dot(run(image, x, len)?, offset, run(filter, w, len)?));
            }
            *slot = finish(acc, bias, requant);
        }
    }
    Ok(())
}

/// Two output pixels of a dense convolution whose windows' runs are the
/// same but `step` bytes further on in `image` for the second: as
/// [`output_pixel`] for each, with two output channels by two pixels per
/// [`dot2x2`].
#[inline]
fn output_pixel_pair<R: Iterator<Item = (usize, usize, usize)>>(
    [out, out2]: [&mut [i8]; 2],
    image: &[i8],
    step: usize,
    weights: &ConvWeights<'_>,
    channels: &ChannelParams<'_>,
    params: &ConvParams,
    runs: impl Fn() -> R,
) -> Result<(), KernelError> {
    let offset = params.input_offset;
    let finish = |acc: i32, bias: i32, requant| {
        quant::finish(acc.wrapping_add(bias), requant, params.output_offset, params.activation)
    };
    let mut filters = weights.filter.data().chunks_exact(weights.filter.shape().item_len());
    let mut params_of = channels.iter();
    let mut slots = out.iter_mut().zip(out2.iter_mut());
    while let (Some((a, b)), Some(filter), Some((bias, requant))) = (slots.next(), filters.next(), params_of.next()) {
        if let (Some((a2, b2)), Some(filter2), Some((bias2, requant2))) =
            (slots.next(), filters.next(), params_of.next())
        {
            let (mut s, mut t, mut u, mut z) = (0i32, 0i32, 0i32, 0i32);
            for (x, w, len) in runs() {
                let [ds, dt, du, dz] = dot2x2(
                    run(image, x, len)?,
                    run(image, x + step, len)?,
                    offset,
                    run(filter, w, len)?,
                    run(filter2, w, len)?,
                );
                (s, t, u, z) = (s.wrapping_add(ds), t.wrapping_add(dt), u.wrapping_add(du), z.wrapping_add(dz));
            }
            (*a, *a2) = (finish(s, bias, requant), finish(t, bias2, requant2));
            (*b, *b2) = (finish(u, bias, requant), finish(z, bias2, requant2));
        } else {
            let (mut acc, mut acc2) = (0i32, 0i32);
            for (x, w, len) in runs() {
                let f = run(filter, w, len)?;
                acc = acc.wrapping_add(dot(run(image, x, len)?, offset, f));
                acc2 = acc2.wrapping_add(dot(run(image, x + step, len)?, offset, f));
            }
            (*a, *b) = (finish(acc, bias, requant), finish(acc2, bias, requant));
        }
    }
    Ok(())
}

/// `len` bytes of `data` from `start`, or a [`KernelError::LengthMismatch`]:
/// the checks above prove every run in bounds, so the error is unreachable
/// but still a value rather than a panic.
#[inline]
fn run(data: &[i8], start: usize, len: usize) -> Result<&[i8], KernelError> {
    data.get(start..start + len).ok_or(KernelError::LengthMismatch)
}
