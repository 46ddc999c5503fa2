//! Elementwise add and multiply (TFLite int8 semantics), and multiply with
//! broadcasting of the second operand (channel or spatial gating).

use crate::KernelError;
use crate::layout::{Shape, Tensor, TensorMut};
use crate::quant::{self, Activation, Requant};

/// Quantisation of an elementwise add (TFLite `ADD` int8).
///
/// Both inputs are brought to a common scale: `(x + offset) * 2^left_shift`
/// requantised by each input's own [`Requant`]; the sum is requantised by
/// `output`, offset and clamped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AddParams {
    /// Minus the first input's zero point.
    pub input1_offset: i32,
    /// First input's rescale to the common scale.
    pub input1: Requant,
    /// Minus the second input's zero point.
    pub input2_offset: i32,
    /// Second input's rescale to the common scale.
    pub input2: Requant,
    /// Headroom shift applied to both inputs first (TFLite uses 20).
    pub left_shift: u32,
    /// Rescale of the sum to the output scale.
    pub output: Requant,
    /// The output zero point.
    pub output_offset: i32,
    /// Output clamp.
    pub activation: Activation,
}

/// Largest `left_shift`: `383 * 2^22 < 2^31`, so the shifted inputs fit.
pub const MAX_ADD_LEFT_SHIFT: u32 = 22;

impl AddParams {
    pub(crate) fn check(&self) -> Result<(), KernelError> {
        quant::check_input_offset(self.input1_offset)?;
        quant::check_input_offset(self.input2_offset)?;
        quant::check_output_offset(self.output_offset)?;
        if self.left_shift > MAX_ADD_LEFT_SHIFT {
            return Err(KernelError::BadRequant);
        }
        Ok(())
    }

    /// One element of [`add`], after [`Self::check`].
    #[inline]
    pub(crate) fn apply(&self, a: i8, b: i8) -> i8 {
        self.finish(self.scaled_first(a).wrapping_add(self.scaled_second(b)))
    }

    /// The first input's value at the common scale.
    #[inline]
    pub(crate) fn scaled_first(&self, x: i8) -> i32 {
        self.input1.apply((i32::from(x) + self.input1_offset) << self.left_shift)
    }

    /// The second input's value at the common scale.
    #[inline]
    pub(crate) fn scaled_second(&self, x: i8) -> i32 {
        self.input2.apply((i32::from(x) + self.input2_offset) << self.left_shift)
    }

    /// The sum of the two scaled inputs, requantised, offset and clamped.
    #[inline]
    pub(crate) fn finish(&self, sum: i32) -> i8 {
        quant::finish(sum, self.output, self.output_offset, self.activation)
    }
}

/// `out[i] = a[i] + b[i]` in the quantised domain; all three slices have
/// the same length.
pub fn add(a: &[i8], b: &[i8], params: &AddParams, out: &mut [i8]) -> Result<(), KernelError> {
    params.check()?;
    zip_with(a, b, out, |x, y| params.apply(x, y))
}

/// `out[i] = f(a[i], b[i])` after checking the three lengths agree.
fn zip_with(a: &[i8], b: &[i8], out: &mut [i8], f: impl Fn(i8, i8) -> i8) -> Result<(), KernelError> {
    if a.len() != b.len() || a.len() != out.len() {
        return Err(KernelError::LengthMismatch);
    }
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = f(x, y);
    }
    Ok(())
}

/// Quantisation of an elementwise multiply (TFLite `MUL` int8):
/// `clamp(requant((x1 + offset1) * (x2 + offset2)) + output_offset)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MulParams {
    /// Minus the first input's zero point.
    pub input1_offset: i32,
    /// Minus the second input's zero point.
    pub input2_offset: i32,
    /// Rescale of the product to the output scale.
    pub output: Requant,
    /// The output zero point.
    pub output_offset: i32,
    /// Output clamp.
    pub activation: Activation,
}

impl MulParams {
    pub(crate) fn check(&self) -> Result<(), KernelError> {
        quant::check_input_offset(self.input1_offset)?;
        quant::check_input_offset(self.input2_offset)?;
        quant::check_output_offset(self.output_offset)
    }

    /// One element of [`mul`], after [`Self::check`].
    #[inline]
    pub(crate) fn apply(&self, a: i8, b: i8) -> i8 {
        // |product| <= 383^2: no overflow.
        let product = (i32::from(a) + self.input1_offset) * (i32::from(b) + self.input2_offset);
        quant::finish(product, self.output, self.output_offset, self.activation)
    }
}

/// `out[i] = a[i] * b[i]` in the quantised domain; all three slices have
/// the same length.
pub fn mul(a: &[i8], b: &[i8], params: &MulParams, out: &mut [i8]) -> Result<(), KernelError> {
    params.check()?;
    zip_with(a, b, out, |x, y| params.apply(x, y))
}

/// `out = a * b` where each dimension of `b` equals `a`'s or is 1 (numpy
/// broadcasting of the second operand): `[n, 1, 1, c]` scales channels
/// (squeeze-excitation, ECA), `[n, h, w, 1]` scales positions (spatial
/// excitation). `out` has `a`'s shape.
pub fn mul_broadcast(
    a: Tensor<'_>,
    b: Tensor<'_>,
    params: &MulParams,
    mut out: TensorMut<'_>,
) -> Result<(), KernelError> {
    let (sa, sb) = (a.shape(), b.shape());
    let fits = |da: usize, db: usize| db == da || db == 1;
    if out.shape() != sa || !(fits(sa.n, sb.n) && fits(sa.h, sb.h) && fits(sa.w, sb.w) && fits(sa.c, sb.c)) {
        return Err(KernelError::ShapeMismatch);
    }
    params.check()?;
    let pick = |i: usize, d: usize| if d == 1 { 0 } else { i };
    let mut slots = out.data_mut().iter_mut().zip(a.data());
    for n in 0..sa.n {
        for y in 0..sa.h {
            for x in 0..sa.w {
                let bp = b.pixel(pick(n, sb.n), pick(y, sb.h), pick(x, sb.w)).ok_or(KernelError::LengthMismatch)?;
                for c in 0..sa.c {
                    let (slot, &va) = slots.next().ok_or(KernelError::LengthMismatch)?;
                    let vb = super::get(bp, pick(c, sb.c))?;
                    *slot = params.apply(va, vb);
                }
            }
        }
    }
    Ok(())
}

/// The shape `[n, 1, 1, c]` of a per-channel gate for `shape`.
#[must_use]
pub const fn channel_gate_shape(shape: Shape) -> Shape {
    Shape::new(shape.n, 1, 1, shape.c)
}

/// The shape `[n, h, w, 1]` of a per-position gate for `shape`.
#[must_use]
pub const fn spatial_gate_shape(shape: Shape) -> Shape {
    Shape::new(shape.n, shape.h, shape.w, 1)
}
