//! Window geometry shared by convolutions and pools: stride, padding,
//! dilation, and the checks that keep every tap coordinate in range.

use core::ops::Range;

use crate::KernelError;
use crate::layout::MAX_WINDOW;

/// Stride, padding (before) and dilation along height and width.
///
/// Padding is given for the top/left edge; the bottom/right padding is
/// implied by the output size and may exceed it by one (TFLite `SAME` with
/// an odd total padding).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Geometry {
    /// Vertical stride.
    pub stride_h: usize,
    /// Horizontal stride.
    pub stride_w: usize,
    /// Rows of padding above the input.
    pub pad_h: usize,
    /// Columns of padding left of the input.
    pub pad_w: usize,
    /// Vertical dilation.
    pub dilation_h: usize,
    /// Horizontal dilation.
    pub dilation_w: usize,
}

impl Geometry {
    /// Stride 1, no padding, no dilation.
    pub const UNIT: Self = Self { stride_h: 1, stride_w: 1, pad_h: 0, pad_w: 0, dilation_h: 1, dilation_w: 1 };

    /// Stride `s` and padding `p` on both axes, no dilation.
    #[must_use]
    pub const fn strided(stride: usize, pad: usize) -> Self {
        Self { stride_h: stride, stride_w: stride, pad_h: pad, pad_w: pad, dilation_h: 1, dilation_w: 1 }
    }

    /// The height axis for a window of `window` taps.
    #[must_use]
    pub const fn height(&self, window: usize) -> Axis {
        Axis { window, stride: self.stride_h, pad: self.pad_h, dilation: self.dilation_h }
    }

    /// The width axis for a window of `window` taps.
    #[must_use]
    pub const fn width(&self, window: usize) -> Axis {
        Axis { window, stride: self.stride_w, pad: self.pad_w, dilation: self.dilation_w }
    }
}

/// One spatial axis of a windowed operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Axis {
    /// Taps in the window (filter extent).
    pub window: usize,
    /// Step between windows.
    pub stride: usize,
    /// Padding before the first input element.
    pub pad: usize,
    /// Step between taps.
    pub dilation: usize,
}

impl Axis {
    fn check_params(&self) -> Result<usize, KernelError> {
        if self.stride == 0 || self.stride > MAX_WINDOW || self.dilation == 0 || self.dilation > MAX_WINDOW {
            return Err(KernelError::BadStride);
        }
        if self.window == 0 || self.window > MAX_WINDOW {
            return Err(KernelError::BadWindow);
        }
        // Span of the dilated window: (window - 1) * dilation + 1 <= 2^20.
        let span = (self.window - 1) * self.dilation + 1;
        if self.pad >= span || self.pad > MAX_WINDOW {
            return Err(KernelError::BadPadding);
        }
        Ok(span)
    }

    /// Checks a forward window (convolution, pool): parameters in range,
    /// padding smaller than the dilated window, and the last window starting
    /// inside the padded input: `(output - 1) * stride <= input - 1 + pad`.
    /// Extents are already known to be in `1..=MAX_DIM`.
    pub fn check_forward(&self, input: usize, output: usize) -> Result<(), KernelError> {
        self.check_params()?;
        if (output - 1) * self.stride > input - 1 + self.pad {
            return Err(KernelError::OutputShape);
        }
        Ok(())
    }

    /// Checks a transposed window: the output may extend past the last tap
    /// of the last input by less than one stride (TFLite `SAME` gives
    /// `output = input * stride`), `output + pad <= input * stride + span - 1`.
    pub fn check_transposed(&self, input: usize, output: usize) -> Result<(), KernelError> {
        let span = self.check_params()?;
        if output + self.pad > input * self.stride + span - 1 {
            return Err(KernelError::OutputShape);
        }
        Ok(())
    }

    /// Input coordinate of tap `k` of output `o` in a forward window, if it
    /// lies inside `0..input`.
    #[must_use]
    pub fn forward_tap(&self, o: usize, k: usize, input: usize) -> Option<usize> {
        (o * self.stride + k * self.dilation).checked_sub(self.pad).filter(|&i| i < input)
    }

    /// The taps of output `o` in a forward window whose input coordinate
    /// lies inside `0..input`: exactly the `k` for which
    /// [`forward_tap`](Self::forward_tap) is `Some`. They are one range,
    /// since the coordinate `o*stride + k*dilation - pad` grows with `k`.
    /// (A dilation of 0, which [`check_forward`](Self::check_forward)
    /// refuses, is taken as 1.)
    #[must_use]
    pub fn forward_taps(&self, o: usize, input: usize) -> Range<usize> {
        let (base, dilation) = (o * self.stride, self.dilation.max(1));
        let end = (input + self.pad).saturating_sub(base).div_ceil(dilation).min(self.window);
        let start = self.pad.saturating_sub(base).div_ceil(dilation).min(end);
        start..end
    }

    /// The taps of output `o` in a transposed window with a dilation of 1,
    /// each with the input coordinate it reads: exactly the `(k, i)` with
    /// [`transposed_tap`](Self::transposed_tap)`(o, k, input) == Some(i)`,
    /// in increasing `k`. They are every `stride`-th tap from
    /// `(o + pad) % stride`, as far as the window and the input reach.
    /// `None` for another dilation (or a stride of 0, which
    /// [`check_transposed`](Self::check_transposed) refuses).
    #[must_use]
    pub fn transposed_taps(&self, o: usize, input: usize) -> Option<impl Iterator<Item = (usize, usize)> + Clone> {
        if self.dilation != 1 || self.stride == 0 {
            return None;
        }
        let (stride, t) = (self.stride, o + self.pad);
        let (first, last_input) = (t % stride, t / stride);
        // Tap first + j*stride reads input last_input - j.
        let end = self.window.saturating_sub(first).div_ceil(stride).min(last_input + 1);
        let start = (last_input + 1).saturating_sub(input).min(end);
        Some((start..end).map(move |j| (first + j * stride, last_input - j)))
    }

    /// Input coordinate that tap `k` scatters onto output `o` in a
    /// transposed window (`o = i * stride - pad + k * dilation`), if any.
    #[must_use]
    pub fn transposed_tap(&self, o: usize, k: usize, input: usize) -> Option<usize> {
        let t = (o + self.pad).checked_sub(k * self.dilation)?;
        if t % self.stride != 0 {
            return None;
        }
        Some(t / self.stride).filter(|&i| i < input)
    }
}

/// The output extent of a forward window with symmetric padding `pad`:
/// `(input + 2*pad - span) / stride + 1`, or `None` if the window does not
/// fit.
#[must_use]
pub const fn forward_output_len(
    input: usize,
    window: usize,
    stride: usize,
    pad: usize,
    dilation: usize,
) -> Option<usize> {
    if window == 0 || stride == 0 || dilation == 0 {
        return None;
    }
    let span = (window - 1) * dilation + 1;
    let padded = input + 2 * pad;
    if padded < span {
        return None;
    }
    Some((padded - span) / stride + 1)
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;

    #[test]
    fn same_padding_with_odd_total_is_accepted() {
        // conv_3 of the CMSIS-NN vectors: in 49, k 10, stride 2, pad 4, out 25.
        assert_eq!(Axis { window: 10, stride: 2, pad: 4, dilation: 1 }.check_forward(49, 25), Ok(()));
        assert_eq!(Axis { window: 10, stride: 2, pad: 4, dilation: 1 }.check_forward(49, 27), Ok(()));
        assert_eq!(
            Axis { window: 10, stride: 2, pad: 4, dilation: 1 }.check_forward(49, 28),
            Err(KernelError::OutputShape)
        );
        assert_eq!(
            Axis { window: 3, stride: 1, pad: 3, dilation: 1 }.check_forward(5, 5),
            Err(KernelError::BadPadding)
        );
        assert_eq!(forward_output_len(7, 3, 2, 1, 1), Some(4));
    }

    #[test]
    fn forward_taps_are_the_taps_inside_the_input() {
        for window in 1..=5 {
            for stride in 1..=3 {
                for dilation in 1..=3 {
                    for pad in 0..(window - 1) * dilation + 1 {
                        for input in 1..=7 {
                            let a = Axis { window, stride, pad, dilation };
                            for o in 0..(input - 1 + pad) / stride + 1 {
                                let inside: std::vec::Vec<usize> =
                                    (0..window).filter(|&k| a.forward_tap(o, k, input).is_some()).collect();
                                let taps: std::vec::Vec<usize> = a.forward_taps(o, input).collect();
                                assert_eq!(taps, inside, "{a:?} o {o} input {input}");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn transposed_taps_are_the_taps_that_reach_the_output() {
        for window in 1..=5 {
            for stride in 1..=3 {
                for pad in 0..window {
                    for input in 1..=6 {
                        let a = Axis { window, stride, pad, dilation: 1 };
                        for o in 0..input * stride + window {
                            let reach: std::vec::Vec<(usize, usize)> =
                                (0..window).filter_map(|k| a.transposed_tap(o, k, input).map(|i| (k, i))).collect();
                            let taps: std::vec::Vec<(usize, usize)> = a.transposed_taps(o, input).unwrap().collect();
                            assert_eq!(taps, reach, "{a:?} o {o} input {input}");
                        }
                    }
                }
            }
        }
        assert!(Axis { window: 3, stride: 1, pad: 0, dilation: 2 }.transposed_taps(0, 4).is_none());
    }

    #[test]
    fn transposed_taps() {
        let a = Axis { window: 3, stride: 2, pad: 1, dilation: 1 };
        // o = i*2 - 1 + k
        assert_eq!(a.transposed_tap(0, 1, 4), Some(0));
        assert_eq!(a.transposed_tap(1, 0, 4), Some(1));
        assert_eq!(a.transposed_tap(1, 1, 4), None);
        assert_eq!(a.check_transposed(4, 9), Ok(()));
        assert_eq!(a.check_transposed(4, 10), Err(KernelError::OutputShape));
    }
}
