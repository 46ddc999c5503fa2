//! 2-D convolution with the window's geometry worked out once per output
//! pixel instead of once per tap and output channel.

use crate::KernelError;
use crate::kernels::Axis;
use crate::kernels::reference::conv::{ConvParams, ConvWeights, Direction, check_dense};
use crate::layout::{Shape, Tensor, TensorMut};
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
    output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let (ay, ax, channels) = check_dense(&input, weights, params, &output, Direction::Forward)?;
    // On the DSP extension, any window that fits the packed buffer but a
    // pointwise layer of fewer than `PACKED_POINTWISE` input × output
    // channels (its own loop below does those better).
    #[cfg(all(feature = "arm-dsp", target_arch = "arm"))]
    {
        let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
        if let Some(pad) = im2col_pad(weights, params)
            && (!is_pointwise(is, fs, os, (&ay, &ax)) || is.c * os.c >= PACKED_POINTWISE)
        {
            return im2col(input, weights, params, output, (&ay, &ax), &channels, pad);
        }
    }
    windowed(input, weights, params, output, (ay, ax), channels)
}

/// One input pixel per output pixel, in order: 1 × 1, stride 1, no padding.
fn is_pointwise(is: Shape, fs: Shape, os: Shape, (ay, ax): (&Axis, &Axis)) -> bool {
    (fs.h, fs.w, ay.stride, ax.stride, ay.pad, ax.pad, os.h, os.w) == (1, 1, 1, 1, 0, 0, is.h, is.w)
}

/// [`conv2d`]'s windowed loops, after its checks.
fn windowed(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    mut output: TensorMut<'_>,
    (ay, ax): (Axis, Axis),
    channels: ChannelParams<'_>,
) -> Result<(), KernelError> {
    let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
    // A window cut into more runs than a `Window` holds (a kernel of more
    // than MAX_RUNS rows, or a dilated one of more than MAX_RUNS taps)
    // takes the reference kernel; no description has one (tested below).
    if forward_runs(fs.h, fs.w, ax.dilation) > MAX_RUNS {
        return crate::kernels::reference::conv2d(input, weights, params, output);
    }
    if is_pointwise(is, fs, os, (&ay, &ax)) {
        return pointwise(input.data(), is.c, weights, &channels, params, output.data_mut(), os.c);
    }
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
                let mut window = Window::new(if ax.dilation == 1 { col_count * ic } else { ic });
                for (j, ky) in rows.clone().enumerate() {
                    let x_row = (top + j * ay.dilation) * row_len + left * ic;
                    let w_row = ky * filter_row_len + first_col * ic;
                    if ax.dilation == 1 {
                        window.push(x_row, w_row)?;
                    } else {
                        for i in 0..col_count {
                            window.push(x_row + i * ax.dilation * ic, w_row + i * ic)?;
                        }
                    }
                }
                let out = pixels.next().ok_or(KernelError::LengthMismatch)?;
                if paired {
                    let next = pixels.next().ok_or(KernelError::LengthMismatch)?;
                    output_pixel_pair([out, next], image, ax.stride * ic, weights, &channels, params, &window)?;
                    ox += 2;
                } else {
                    output_pixel(out, image, weights, &channels, params, &window)?;
                    ox += 1;
                }
            }
        }
    }
    Ok(())
}

/// Most taps (filter rows × columns × input channels) of a window that
/// [`conv2d_im2col`] packs; a larger window takes [`conv2d`]'s windowed
/// loops. The widest shipped window (3 × 3 × 64 channels) sets it (tested
/// below); the two pixels' bytes and their packed lanes take
/// `6 × MAX_IM2COL_TAPS` bytes of stack.
pub const MAX_IM2COL_TAPS: usize = 576;

/// Input × output channels from which a pointwise layer on the DSP
/// extension runs [`conv2d_im2col`] rather than its own loop: measured on
/// the M7 over the shipped pose network's nineteen pointwise layers, the
/// packed loop took fewer instructions for every layer at or above it (32 ×
/// 32 channels: level) and more for every layer below (32 × 16 and 18 × 32:
/// 3 % and 6 % more; 3 × 32, 32 × 3 and 32 × 1: 16 to 96 % more, where the
/// packing is most of the work).
#[cfg(all(feature = "arm-dsp", target_arch = "arm"))]
const PACKED_POINTWISE: usize = 1024;

/// 2-D convolution through a packed window per output pixel pair
/// (CMSIS-NN's im2col): [`conv2d`]'s signature, checks and outputs, bit for
/// bit, and what `conv2d` runs where the `arm-dsp` feature is on, for every
/// layer but a pointwise one of fewer than `PACKED_POINTWISE` (1,024) input
/// × output channels (elsewhere its lane arithmetic is the Arm definitions
/// in Rust, which the tests run).
///
/// For two neighbouring output pixels, the window's bytes (filter order:
/// rows, columns, channels; a tap outside the input reads the input zero
/// point, `-input_offset`, so that it adds 0, as the reference's skipped
/// taps do) are gathered once and widened once into 16-bit lanes with the
/// offset added ([`dsp::pack2`](super::dsp::pack2)); every output channel
/// pair then takes one contiguous dot product over the whole window with
/// its two filter rows ([`dsp::dot2x2_packed`](super::dsp::dot2x2_packed)),
/// where the windowed loops widen every input byte again for each channel
/// pair and set up each of the window's runs apart. A window's last
/// `taps % 4` bytes are one short loop; an odd last pixel or channel is
/// computed as a pair with itself. Taps outside the input are multiplied
/// (by 0) rather than skipped, so the edges do a full window's work. A
/// window of more than [`MAX_IM2COL_TAPS`], or an input offset whose
/// negation is not an int8 (no blob has one), takes [`conv2d`]'s other
/// loops. On the M7 it took the shipped pose network 84.5 → 67.9 M
/// instructions (the 3 × 3 layers 2.4–2.5 → 1.7–1.8 a MAC), the VIPE
/// frame's two networks 277.9 → 219.9 M.
pub fn conv2d_im2col(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let (ay, ax, channels) = check_dense(&input, weights, params, &output, Direction::Forward)?;
    match im2col_pad(weights, params) {
        Some(pad) => im2col(input, weights, params, output, (&ay, &ax), &channels, pad),
        None => conv2d(input, weights, params, output),
    }
}

/// The byte a tap outside the input reads in [`conv2d_im2col`] (the input
/// zero point), or `None` where it takes the other loops.
fn im2col_pad(weights: &ConvWeights<'_>, params: &ConvParams) -> Option<i8> {
    let pad = i8::try_from(-params.input_offset).ok()?;
    (weights.filter.shape().item_len() <= MAX_IM2COL_TAPS).then_some(pad)
}

/// [`conv2d_im2col`] after its checks.
fn im2col(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    mut output: TensorMut<'_>,
    axes: (&Axis, &Axis),
    channels: &ChannelParams<'_>,
    pad: i8,
) -> Result<(), KernelError> {
    use super::dsp::{dot2x2_packed, pack2};

    let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
    let (offset, taps) = (params.input_offset, fs.item_len());
    let whole = taps - taps % 4;
    let finish = |acc: i32, bias: i32, requant| {
        quant::finish(acc.wrapping_add(bias), requant, params.output_offset, params.activation)
    };
    let mut raw = [[0i8; MAX_IM2COL_TAPS]; 2];
    let mut packed = [0u32; MAX_IM2COL_TAPS];
    // Four words (two lanes each) per four taps: both pixels' even and odd
    // bytes.
    let xy = packed.get_mut(..whole).ok_or(KernelError::LengthMismatch)?;
    let geometry = Gather { height: is.h, width: is.w, channels: is.c, rows: fs.h, cols: fs.w, pad };
    let pointwise = is_pointwise(is, fs, os, axes);
    let mut pixels = output.data_mut().chunks_exact_mut(os.c);
    // Extents are at least 1 (`Shape::elements`), so no chunk length is 0.
    for image in input.data().chunks_exact(is.h * is.w * is.c) {
        for oy in 0..os.h {
            let mut ox = 0;
            while ox < os.w {
                let paired = ox + 1 < os.w;
                let (x, y): (&[i8], &[i8]) = if pointwise {
                    // The window is the pixel itself.
                    let at = (oy * is.w + ox) * taps;
                    let x = run(image, at, taps)?;
                    (x, if paired { run(image, at + taps, taps)? } else { x })
                } else {
                    let [x, y] = &mut raw;
                    let x = x.get_mut(..taps).ok_or(KernelError::LengthMismatch)?;
                    let y = y.get_mut(..taps).ok_or(KernelError::LengthMismatch)?;
                    geometry.window(x, image, axes, (oy, ox))?;
                    if paired {
                        geometry.window(y, image, axes, (oy, ox + 1))?;
                    } else {
                        y.copy_from_slice(x);
                    }
                    (x, y)
                };
                let ((xw, xt), (yw, yt)) = (x.split_at(whole), y.split_at(whole));
                pack2(xw, yw, offset, xy);
                let out = pixels.next().ok_or(KernelError::LengthMismatch)?;
                let mut out2 = if paired { pixels.next() } else { None };
                let mut filters = weights.filter.data().chunks_exact(taps);
                let mut params_of = channels.iter();
                let mut o = 0;
                while let (Some(f), Some((bias, requant))) = (filters.next(), params_of.next()) {
                    let second = filters.next().zip(params_of.next());
                    let (g, (bias2, requant2)) = second.unwrap_or((f, (bias, requant)));
                    let [mut s, mut t, mut u, mut z] = dot2x2_packed(xy, f, g);
                    // The last `taps % 4` bytes, one product at a time. (The
                    // windowed loops' `dot2x2` computes the same; called
                    // here it cost the M7 0.8 to 1.3 % more per network,
                    // measured: its word loop's setup, for 0 to 3 bytes.)
                    let (ft, gt) = (f.get(whole..).unwrap_or_default(), g.get(whole..).unwrap_or_default());
                    for ((&a, &b), (&c, &d)) in xt.iter().zip(yt).zip(ft.iter().zip(gt)) {
                        let (a, b, c, d) = (i32::from(a) + offset, i32::from(b) + offset, i32::from(c), i32::from(d));
                        s = s.wrapping_add(a * c);
                        t = t.wrapping_add(a * d);
                        u = u.wrapping_add(b * c);
                        z = z.wrapping_add(b * d);
                    }
                    set(out, o, finish(s, bias, requant))?;
                    if let Some(out2) = out2.as_deref_mut() {
                        set(out2, o, finish(u, bias, requant))?;
                    }
                    if second.is_some() {
                        set(out, o + 1, finish(t, bias2, requant2))?;
                        if let Some(out2) = out2.as_deref_mut() {
                            set(out2, o + 1, finish(z, bias2, requant2))?;
                        }
                    }
                    o += 2;
                }
                ox += if paired { 2 } else { 1 };
            }
        }
    }
    Ok(())
}

/// `pixel[o] = value`, or a [`KernelError::LengthMismatch`] (unreachable:
/// the checks matched the lengths).
#[inline]
fn set(pixel: &mut [i8], o: usize, value: i8) -> Result<(), KernelError> {
    *pixel.get_mut(o).ok_or(KernelError::LengthMismatch)? = value;
    Ok(())
}

/// How [`conv2d_im2col`] gathers an output pixel's window from an NHWC
/// image.
struct Gather {
    height: usize,
    width: usize,
    channels: usize,
    rows: usize,
    cols: usize,
    pad: i8,
}

impl Gather {
    /// The window of output pixel `(oy, ox)` into `raw` (`rows × cols ×
    /// channels` bytes, filter order): each filter row's taps inside the
    /// image copied from it, the rest `pad`.
    fn window(
        &self,
        raw: &mut [i8],
        image: &[i8],
        (ay, ax): (&Axis, &Axis),
        (oy, ox): (usize, usize),
    ) -> Result<(), KernelError> {
        let (rows, cols) = (ay.forward_taps(oy, self.height), ax.forward_taps(ox, self.width));
        if rows.len() < self.rows || cols.len() < self.cols {
            raw.fill(self.pad);
        }
        let (c, row_len) = (self.channels, self.cols * self.channels);
        let (first, count) = (cols.start, cols.len());
        for ky in rows {
            let iy = (oy * ay.stride + ky * ay.dilation).saturating_sub(ay.pad);
            let ix = (ox * ax.stride + first * ax.dilation).saturating_sub(ax.pad);
            let at = |ix: usize| (iy * self.width + ix) * c;
            let dst = ky * row_len + first * c;
            if ax.dilation == 1 {
                let src = run(image, at(ix), count * c)?;
                raw.get_mut(dst..dst + count * c).ok_or(KernelError::LengthMismatch)?.copy_from_slice(src);
            } else {
                for i in 0..count {
                    let src = run(image, at(ix + i * ax.dilation), c)?;
                    let d = dst + i * c;
                    raw.get_mut(d..d + c).ok_or(KernelError::LengthMismatch)?.copy_from_slice(src);
                }
            }
        }
        Ok(())
    }
}

/// A pointwise convolution (1 × 1, stride 1, no padding) of the pixels
/// of `input` (`in_channels` each) into those of `out` (`out_channels`
/// each): a product of the pixel matrix by the filter matrix. Output
/// channel pairs are the outer loop, so that a pair's two filters, biases
/// and requantisations stay put while every pixel pair passes through one
/// [`dot2x2`] (an odd last channel through [`dot`], an odd last pixel
/// through [`dot2`]). Kept out of [`conv2d`]: inlined there, the M7's
/// windowed loops took 0.5 % more instructions (measured).
#[inline(never)]
fn pointwise(
    input: &[i8],
    in_channels: usize,
    weights: &ConvWeights<'_>,
    channels: &ChannelParams<'_>,
    params: &ConvParams,
    out: &mut [i8],
    out_channels: usize,
) -> Result<(), KernelError> {
    let (offset, ic, oc) = (params.input_offset, in_channels, out_channels);
    let finish = |acc: i32, bias: i32, requant| {
        quant::finish(acc.wrapping_add(bias), requant, params.output_offset, params.activation)
    };
    // `check_dense` has matched the lengths: one filter of `ic` bytes per
    // output channel, as many output pixels as input pixels.
    let mut filters = weights.filter.data().chunks_exact(ic);
    let mut params_of = channels.iter();
    let mut o = 0;
    while let (Some(f), Some((bias, requant))) = (filters.next(), params_of.next()) {
        if let (Some(g), Some((bias2, requant2))) = (filters.next(), params_of.next()) {
            let mut pairs = input.chunks_exact(2 * ic);
            let mut outs = out.chunks_exact_mut(2 * oc);
            for (x, y) in (&mut pairs).zip(&mut outs) {
                let (x, x2) = x.split_at(ic);
                let (y, y2) = y.split_at_mut(oc);
                let [s, t, u, z] = dot2x2(x, x2, offset, f, g);
                set(y, o, finish(s, bias, requant))?;
                set(y, o + 1, finish(t, bias2, requant2))?;
                set(y2, o, finish(u, bias, requant))?;
                set(y2, o + 1, finish(z, bias2, requant2))?;
            }
            if let ([_, ..], y) = (pairs.remainder(), outs.into_remainder()) {
                let (s, t) = dot2(pairs.remainder(), offset, f, g);
                set(y, o, finish(s, bias, requant))?;
                set(y, o + 1, finish(t, bias2, requant2))?;
            }
            o += 2;
        } else {
            for (x, y) in input.chunks_exact(ic).zip(out.chunks_exact_mut(oc)) {
                set(y, o, finish(dot(x, offset, f), bias, requant))?;
            }
            o += 1;
        }
    }
    Ok(())
}

/// Most runs of one output pixel's window ([`Window`]): a 3 × 3 dilated
/// kernel's taps.
const MAX_RUNS: usize = 9;

/// Runs of a forward window of `rows × cols` taps: one per row when the
/// columns are contiguous (dilation 1 along the width), else one per tap.
const fn forward_runs(rows: usize, cols: usize, width_dilation: usize) -> usize {
    if width_dilation == 1 { rows } else { rows * cols }
}

/// Taps of a transposed window of `window` along one axis at `stride`
/// that reach one output: every `stride`-th.
const fn transposed_runs(window: usize, stride: usize) -> usize {
    window.div_ceil(if stride == 0 { 1 } else { stride })
}

/// The taps of one output pixel's window that fall inside the input, as
/// runs of `len` bytes alike in the NHWC input and the OHWI filter: each
/// run's start in the image and in a filter item. Found once per pixel,
/// read for every output channel.
struct Window {
    starts: [(usize, usize); MAX_RUNS],
    runs: usize,
    len: usize,
}

impl Window {
    const fn new(len: usize) -> Self {
        Self { starts: [(0, 0); MAX_RUNS], runs: 0, len }
    }

    /// Appends the run at `x` in the image and `w` in the filter item; the
    /// callers' MAX_RUNS checks make a full window unreachable, but it is
    /// still an error value.
    fn push(&mut self, x: usize, w: usize) -> Result<(), KernelError> {
        let slot = self.starts.get_mut(self.runs).ok_or(KernelError::LengthMismatch)?;
        *slot = (x, w);
        self.runs += 1;
        Ok(())
    }

    /// The runs' (image start, filter start).
    fn starts(&self) -> &[(usize, usize)] {
        self.starts.get(..self.runs).unwrap_or(&[])
    }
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
/// output pixel, a 1×1 stride-1 layer is a 1×1 convolution (and runs as
/// one). Two output pixels `stride` apart with the same taps read input
/// pixels one apart, so each row is walked a phase at a time and such
/// pairs take the forward convolution's 2 × 2 blocked loop. Another
/// dilation runs the reference kernel.
pub fn transpose_conv2d(
    input: Tensor<'_>,
    weights: &ConvWeights<'_>,
    params: &ConvParams,
    mut output: TensorMut<'_>,
) -> Result<(), KernelError> {
    let (is, fs, os) = (input.shape(), weights.filter.shape(), output.shape());
    let (ay, ax, channels) = check_dense(&input, weights, params, &output, Direction::Transposed)?;
    // A 1 × 1 window at stride 1 without padding sends each input pixel to
    // the output pixel in its place: a pointwise convolution (VIPE's fusion
    // decoder has two, at 128 × 160; 26.5 M instructions on the M7 through
    // the windowed loop below).
    if is_pointwise(is, fs, os, (&ay, &ax)) {
        return pointwise(input.data(), is.c, weights, &channels, params, output.data_mut(), os.c);
    }
    // More taps reaching one output pixel than a `Window` holds take the
    // reference kernel too.
    let (Some(_), Some(_)) = (ay.transposed_taps(0, is.h), ax.transposed_taps(0, is.w)) else {
        return crate::kernels::reference::transpose_conv2d(input, weights, params, output);
    };
    if transposed_runs(ay.window, ay.stride) * transposed_runs(ax.window, ax.stride) > MAX_RUNS {
        return crate::kernels::reference::transpose_conv2d(input, weights, params, output);
    }
    let ic = is.c;
    let row_len = is.w * ic;
    let taps = |ox: usize| ax.transposed_taps(ox, is.w).ok_or(KernelError::BadStride);
    let mut rows_out = output.data_mut().chunks_exact_mut(os.w * os.c);
    for image in input.data().chunks_exact(is.h * row_len) {
        for oy in 0..os.h {
            let rows = ay.transposed_taps(oy, is.h).ok_or(KernelError::BadStride)?;
            let row = rows_out.next().ok_or(KernelError::LengthMismatch)?;
            // Output pixels `stride` apart whose taps are the same read the
            // input one pixel apart: they are a pair for the 2 × 2 blocked
            // loop. So each phase of the row is walked on its own.
            for phase in 0..ax.stride.min(os.w) {
                let mut ox = phase;
                while ox < os.w {
                    let cols = taps(ox)?;
                    let next = ox + ax.stride;
                    let paired = next < os.w && cols.clone().map(|(k, _)| k).eq(taps(next)?.map(|(k, _)| k));
                    let mut window = Window::new(ic);
                    for (ky, iy) in rows.clone() {
                        for (kx, ix) in cols.clone() {
                            window.push((iy * is.w + ix) * ic, (ky * fs.w + kx) * ic)?;
                        }
                    }
                    let rest = row.get_mut(ox * os.c..).ok_or(KernelError::LengthMismatch)?;
                    let (out, rest) = rest.split_at_mut(os.c.min(rest.len()));
                    if paired {
                        let at = (next - ox - 1) * os.c;
                        let out2 = rest.get_mut(at..at + os.c).ok_or(KernelError::LengthMismatch)?;
                        output_pixel_pair([out, out2], image, ic, weights, &channels, params, &window)?;
                        ox = next + ax.stride;
                    } else {
                        output_pixel(out, image, weights, &channels, params, &window)?;
                        ox = next;
                    }
                }
            }
        }
    }
    Ok(())
}

/// One row of a fully connected layer (`row` its input, `out` its
/// outputs): [`output_pixel`] over one run, the whole row.
pub(super) fn dense_row(
    out: &mut [i8],
    row: &[i8],
    weights: &ConvWeights<'_>,
    channels: &ChannelParams<'_>,
    params: &ConvParams,
) -> Result<(), KernelError> {
    let mut window = Window::new(row.len());
    window.push(0, 0)?;
    output_pixel(out, row, weights, channels, params, &window)
}

/// One output pixel of a dense convolution: for each output channel, the
/// sum over the `window`'s runs of their dot products, plus bias,
/// requantised. Two output channels at a time share each input load.
#[inline]
fn output_pixel(
    out: &mut [i8],
    image: &[i8],
    weights: &ConvWeights<'_>,
    channels: &ChannelParams<'_>,
    params: &ConvParams,
    window: &Window,
) -> Result<(), KernelError> {
    let (offset, len) = (params.input_offset, window.len);
    let finish = |acc: i32, bias: i32, requant| {
        quant::finish(acc.wrapping_add(bias), requant, params.output_offset, params.activation)
    };
    // The input runs, sliced once for every channel.
    let mut inputs = [(&[][..], 0usize); MAX_RUNS];
    for (slot, &(x, w)) in inputs.iter_mut().zip(window.starts()) {
        *slot = (run(image, x, len)?, w);
    }
    let inputs = inputs.get(..window.runs).unwrap_or(&[]);
    let mut filters = weights.filter.data().chunks_exact(weights.filter.shape().item_len());
    let mut params_of = channels.iter();
    let mut slots = out.iter_mut();
    while let (Some(slot), Some(filter), Some((bias, requant))) = (slots.next(), filters.next(), params_of.next()) {
        if let (Some(slot2), Some(filter2), Some((bias2, requant2))) = (slots.next(), filters.next(), params_of.next())
        {
            let (mut acc, mut acc2) = (0i32, 0i32);
            for &(x, w) in inputs {
                let (a, b) = dot2(x, offset, run(filter, w, len)?, run(filter2, w, len)?);
                (acc, acc2) = (acc.wrapping_add(a), acc2.wrapping_add(b));
            }
            (*slot, *slot2) = (finish(acc, bias, requant), finish(acc2, bias2, requant2));
        } else {
            let mut acc = 0i32;
            for &(x, w) in inputs {
                acc = acc.wrapping_add(dot(x, offset, run(filter, w, len)?));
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
fn output_pixel_pair(
    [out, out2]: [&mut [i8]; 2],
    image: &[i8],
    step: usize,
    weights: &ConvWeights<'_>,
    channels: &ChannelParams<'_>,
    params: &ConvParams,
    window: &Window,
) -> Result<(), KernelError> {
    let (offset, len) = (params.input_offset, window.len);
    let finish = |acc: i32, bias: i32, requant| {
        quant::finish(acc.wrapping_add(bias), requant, params.output_offset, params.activation)
    };
    // Both pixels' input runs, sliced once for every channel.
    let mut inputs = [(&[][..], &[][..], 0usize); MAX_RUNS];
    for (slot, &(x, w)) in inputs.iter_mut().zip(window.starts()) {
        *slot = (run(image, x, len)?, run(image, x + step, len)?, w);
    }
    let inputs = inputs.get(..window.runs).unwrap_or(&[]);
    let mut filters = weights.filter.data().chunks_exact(weights.filter.shape().item_len());
    let mut params_of = channels.iter();
    let mut slots = out.iter_mut().zip(out2.iter_mut());
    while let (Some((a, b)), Some(filter), Some((bias, requant))) = (slots.next(), filters.next(), params_of.next()) {
        if let (Some((a2, b2)), Some(filter2), Some((bias2, requant2))) =
            (slots.next(), filters.next(), params_of.next())
        {
            let (mut s, mut t, mut u, mut z) = (0i32, 0i32, 0i32, 0i32);
            for &(x, y, w) in inputs {
                let [ds, dt, du, dz] = dot2x2(x, y, offset, run(filter, w, len)?, run(filter2, w, len)?);
                (s, t, u, z) = (s.wrapping_add(ds), t.wrapping_add(dt), u.wrapping_add(du), z.wrapping_add(dz));
            }
            (*a, *a2) = (finish(s, bias, requant), finish(t, bias2, requant2));
            (*b, *b2) = (finish(u, bias, requant), finish(z, bias2, requant2));
        } else {
            let (mut acc, mut acc2) = (0i32, 0i32);
            for &(x, y, w) in inputs {
                let f = run(filter, w, len)?;
                acc = acc.wrapping_add(dot(x, offset, f));
                acc2 = acc2.wrapping_add(dot(y, offset, f));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{KNOWN, Op};

    /// No layer of a shipped description falls back to the reference
    /// kernel: every window fits a `Window`.
    #[test]
    fn every_description_fits_a_window() {
        for arch in &KNOWN {
            for layer in arch.layers() {
                let runs = match layer.op {
                    Op::Conv2d { kernel, dilation, .. } => forward_runs(kernel.into(), kernel.into(), dilation.into()),
                    Op::TransposeConv2d { kernel, stride, .. } => transposed_runs(kernel.into(), stride.into()).pow(2),
                    _ => continue,
                };
                assert!(runs <= MAX_RUNS, "{}: {:?} needs {runs} runs", arch.name(), layer.op);
            }
        }
    }

    /// Every shipped description's convolution window fits the packed
    /// buffer of `conv2d_im2col` (the widest: VIPE's), so none takes the
    /// windowed loops on the DSP extension.
    #[test]
    fn every_description_fits_the_im2col_buffer() {
        let mut widest = 0;
        for arch in &KNOWN {
            for layer in arch.layers() {
                let (Op::Conv2d { kernel, .. }, Some(&input)) = (layer.op, layer.inputs().first()) else { continue };
                let taps = usize::from(kernel).pow(2) * arch.shape(input).c;
                assert!(taps <= MAX_IM2COL_TAPS, "{}: {:?} has {taps} taps", arch.name(), layer.op);
                widest = widest.max(taps);
            }
        }
        assert_eq!(widest, MAX_IM2COL_TAPS, "the buffer is larger than any window");
    }
}
