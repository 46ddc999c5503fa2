//! Clamp (ReLU and friends) and lookup-table activations (sigmoid, tanh).

use crate::KernelError;
use crate::quant::{Activation, I8_MAX, I8_MIN};

/// `out[i] = clamp(x[i], min, max)`: ReLU is `Activation::relu(zero_point)`.
pub fn clamp(input: &[i8], activation: Activation, out: &mut [i8]) -> Result<(), KernelError> {
    if input.len() != out.len() {
        return Err(KernelError::LengthMismatch);
    }
    for (o, &x) in out.iter_mut().zip(input) {
        *o = activation.clamp(i32::from(x));
    }
    Ok(())
}

/// [`clamp`] in place.
pub fn clamp_in_place(data: &mut [i8], activation: Activation) {
    for x in data {
        *x = activation.clamp(i32::from(*x));
    }
}

/// A requantised 256-entry lookup table: `table[q + 128]` is the int8
/// output for int8 input `q`. This is how TFLite evaluates int8 sigmoid and
/// tanh (`LUTPopulate`): each entry is
/// `clamp(round(f(in_scale * (q - in_zp)) / out_scale) + out_zp)`, rounded
/// half away from zero.
///
/// Tables are built in `f64` with the software `libm`, so the same table
/// comes out on every target.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lut {
    table: [i8; 256],
}

/// Where the entry of int8 `x` sits in a 256-entry table indexed from
/// `i8::MIN`: `x - i8::MIN`, always below 256.
#[must_use]
pub(crate) const fn table_index(x: i8) -> usize {
    (x.cast_unsigned() ^ 0x80) as usize
}

/// Quantisation of a table's input and output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LutQuant {
    /// Input scale (`> 0`).
    pub input_scale: f64,
    /// Input zero point.
    pub input_zero_point: i32,
    /// Output scale (`> 0`).
    pub output_scale: f64,
    /// Output zero point.
    pub output_zero_point: i32,
}

impl Lut {
    /// The table of `f` under `quant`.
    pub fn from_fn(quant: &LutQuant, f: impl Fn(f64) -> f64) -> Result<Self, KernelError> {
        let scale_ok = |s: f64| s.is_finite() && s > 0.0;
        if !scale_ok(quant.input_scale) || !scale_ok(quant.output_scale) {
            return Err(KernelError::BadScale);
        }
        let zp_ok = |z: i32| (I8_MIN..=I8_MAX).contains(&z);
        if !zp_ok(quant.input_zero_point) || !zp_ok(quant.output_zero_point) {
            return Err(KernelError::BadOffset);
        }
        let mut table = [0i8; 256];
        for (slot, q) in table.iter_mut().zip(I8_MIN..=I8_MAX) {
            let real = quant.input_scale * f64::from(q - quant.input_zero_point);
            let scaled = libm::round(f(real) / quant.output_scale);
            // Clamp in f64 first so a NaN or huge value cannot saturate
            // unpredictably; NaN maps to the zero point.
            let q_out = if scaled.is_nan() { 0.0 } else { scaled.clamp(-512.0, 512.0) };
            *slot = Activation::NONE.clamp(q_out as i32 + quant.output_zero_point);
        }
        Ok(Self { table })
    }

    /// The logistic sigmoid `1 / (1 + e^-x)`.
    pub fn sigmoid(quant: &LutQuant) -> Result<Self, KernelError> {
        Self::from_fn(quant, |x| 1.0 / (1.0 + libm::exp(-x)))
    }

    /// The hyperbolic tangent.
    pub fn tanh(quant: &LutQuant) -> Result<Self, KernelError> {
        Self::from_fn(quant, libm::tanh)
    }

    /// A table from its 256 entries (e.g. read from a weights blob).
    #[must_use]
    pub const fn from_table(table: [i8; 256]) -> Self {
        Self { table }
    }

    /// The 256 entries.
    #[must_use]
    pub const fn table(&self) -> &[i8; 256] {
        &self.table
    }

    /// The output for one input.
    #[must_use]
    pub fn lookup(&self, x: i8) -> i8 {
        #[expect(clippy::indexing_slicing, reason = "a u8 always indexes a 256-entry array")]
        self.table[table_index(x)]
    }

    /// `out[i] = table[x[i]]`.
    pub fn apply(&self, input: &[i8], out: &mut [i8]) -> Result<(), KernelError> {
        if input.len() != out.len() {
            return Err(KernelError::LengthMismatch);
        }
        for (o, &x) in out.iter_mut().zip(input) {
            *o = self.lookup(x);
        }
        Ok(())
    }

    /// [`Lut::apply`] in place.
    pub fn apply_in_place(&self, data: &mut [i8]) {
        for x in data {
            *x = self.lookup(*x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_table_matches_tflite_output_quantisation() -> Result<(), KernelError> {
        // TFLite's int8 sigmoid output: scale 1/256, zero point -128.
        let q = LutQuant { input_scale: 0.1, input_zero_point: 0, output_scale: 1.0 / 256.0, output_zero_point: -128 };
        let lut = Lut::sigmoid(&q)?;
        assert_eq!(lut.lookup(0), 0); // sigmoid(0) = 0.5 -> 128 - 128
        assert_eq!(lut.lookup(127), 127); // saturates
        assert_eq!(lut.lookup(-128), -128); // sigmoid(-12.8) ~ 2.8e-6 -> 0 - 128
        assert!(lut.table().windows(2).all(|w| w[0] <= w[1]));
        let bad = LutQuant { input_scale: 0.0, ..q };
        assert_eq!(Lut::sigmoid(&bad), Err(KernelError::BadScale));
        Ok(())
    }

    #[test]
    fn lookup_indexes_by_offset_binary() {
        let mut table = [0i8; 256];
        for (i, t) in table.iter_mut().enumerate() {
            *t = (i as i32 - 128) as i8;
        }
        let lut = Lut::from_table(table);
        for x in i8::MIN..=i8::MAX {
            assert_eq!(lut.lookup(x), x);
        }
    }
}
