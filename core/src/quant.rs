//! Quantisation arithmetic: TFLite's int8 reference semantics, exactly.
//!
//! A real value `r` is stored as `q` with `r = scale * (q - zero_point)`.
//! Accumulators are `i32`; they are brought back to int8 by a fixed-point
//! multiplier `m` (Q0.31) and a power-of-two `shift`, i.e. an effective scale
//! of `m * 2^(shift - 31)`. [`Requant::apply`] is the *one* definition of
//! that rounding (TFLite's `MultiplyByQuantizedMultiplier`, double rounding);
//! every kernel goes through it.

use crate::KernelError;

/// TFLite's `SaturatingRoundingDoublingHighMul`: the high 32 bits of
/// `2 * a * b`, i.e. `a * b / 2^31`, rounded to nearest with ties toward
/// positive infinity (the nudge is `2^30` for a non-negative product,
/// `1 - 2^30` for a negative one, then the division truncates), saturated
/// for `MIN * MIN`.
#[must_use]
pub const fn saturating_rounding_doubling_high_mul(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    let product = a as i64 * b as i64;
    let nudge: i64 = if product >= 0 { 1 << 30 } else { 1 - (1 << 30) };
    // |product + nudge| < 2^62, and the quotient by 2^31 fits in i32 for
    // every (a, b) except (MIN, MIN), handled above.
    ((product + nudge) / (1i64 << 31)) as i32
}

/// TFLite's `RoundingDivideByPOT`: `x / 2^exponent` rounded half away from
/// zero. `exponent` is taken modulo 32 (callers pass `0..=31`).
#[must_use]
pub const fn rounding_divide_by_pot(x: i32, exponent: u32) -> i32 {
    let exponent = exponent & 31;
    let mask = ((1i64 << exponent) - 1) as i32;
    let remainder = x & mask;
    let threshold = (mask >> 1) + if x < 0 { 1 } else { 0 };
    (x >> exponent) + if remainder > threshold { 1 } else { 0 }
}

/// A validated requantisation: multiplier in `0..=i32::MAX`, shift in
/// `-31..=31`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Requant {
    multiplier: i32,
    shift: i32,
}

impl Requant {
    /// The requantisation that maps every accumulator to 0.
    pub const ZERO: Self = Self { multiplier: 0, shift: 0 };
    /// The requantisation that leaves every accumulator unchanged
    /// (multiplier 0.5 in Q0.31, shift 1).
    pub const IDENTITY: Self = Self { multiplier: 1 << 30, shift: 1 };

    /// Checks `multiplier >= 0` and `-31 <= shift <= 31`.
    pub const fn new(multiplier: i32, shift: i32) -> Result<Self, KernelError> {
        if multiplier < 0 || shift < -31 || shift > 31 {
            return Err(KernelError::BadRequant);
        }
        Ok(Self { multiplier, shift })
    }

    /// The Q0.31 multiplier.
    #[must_use]
    pub const fn multiplier(self) -> i32 {
        self.multiplier
    }

    /// The power-of-two exponent (positive: left shift).
    #[must_use]
    pub const fn shift(self) -> i32 {
        self.shift
    }

    /// TFLite's `MultiplyByQuantizedMultiplier(acc, multiplier, shift)`:
    /// `left = max(shift, 0)`, `right = max(-shift, 0)`,
    /// `RoundingDivideByPOT(SRDHM(acc * 2^left, multiplier), right)`.
    ///
    /// The left shift wraps like the two's-complement `int32` multiply of
    /// TFLite and CMSIS-NN on every target we run on.
    ///
    /// The high multiply is [`saturating_rounding_doubling_high_mul`]'s
    /// value in fewer instructions: for a multiplier that is not
    /// `i32::MIN` (none is, [`Self::new`]) it never saturates, and its
    /// truncated quotient with a sign-dependent nudge equals the floor of
    /// `(a·b + 2^30) / 2^31`. For `p = a·b < 0`, with `q = -p`:
    /// `trunc((p + 1 - 2^30) / 2^31) = -floor((q + 2^30 - 1) / 2^31)
    /// = -ceil((q - 2^30) / 2^31) = floor((2^30 - q) / 2^31)`; for
    /// `p >= 0` both are the same floor. That is CMSIS-NN's
    /// `arm_nn_doubling_high_mult_no_sat`: one `smull`, a 64-bit add and a
    /// shift on the M7, where the nudge's select took a second multiply.
    /// The unit tests check it against the literal form.
    #[must_use]
    pub const fn apply(self, acc: i32) -> i32 {
        let left = if self.shift > 0 { self.shift as u32 } else { 0 };
        let right = if self.shift < 0 { self.shift.unsigned_abs() } else { 0 };
        let product = acc.wrapping_shl(left) as i64 * self.multiplier as i64;
        // |product| <= 2^62 - 2^31, so the sum fits and the quotient is
        // in i32.
        let x = ((product + (1 << 30)) >> 31) as i32;
        rounding_divide_by_pot(x, right)
    }

    /// The real scale this requantisation represents,
    /// `multiplier * 2^(shift - 31)`.
    #[must_use]
    pub fn real(self) -> f64 {
        f64::from(self.multiplier) * libm::exp2(f64::from(self.shift - 31))
    }
}

/// TFLite's `QuantizeMultiplier`: the (multiplier, shift) whose real value
/// `multiplier * 2^(shift - 31)` is nearest to `real_scale`.
///
/// `real_scale` must be finite and `>= 0`. Scales too small to represent
/// become [`Requant::ZERO`]; scales above `2^30` saturate, as in TFLite.
pub fn quantize_multiplier(real_scale: f64) -> Result<Requant, KernelError> {
    if !real_scale.is_finite() || real_scale < 0.0 {
        return Err(KernelError::BadScale);
    }
    if real_scale == 0.0 {
        return Ok(Requant::ZERO);
    }
    let (fraction, mut shift) = libm::frexp(real_scale);
    // fraction in [0.5, 1): fixed-point value in [2^30, 2^31].
    let mut fixed = libm::round(fraction * (1u64 << 31) as f64) as i64;
    if fixed == 1i64 << 31 {
        fixed /= 2;
        shift += 1;
    }
    if shift < -31 {
        return Ok(Requant::ZERO);
    }
    if shift > 30 {
        return Ok(Requant { multiplier: i32::MAX, shift: 30 });
    }
    // fixed is in [2^30, 2^31) here.
    let multiplier = i32::try_from(fixed).map_err(|_| KernelError::BadScale)?;
    Requant::new(multiplier, shift)
}

/// Lowest value an int8 activation can take.
pub const I8_MIN: i32 = i8::MIN as i32;
/// Highest value an int8 activation can take.
pub const I8_MAX: i32 = i8::MAX as i32;

/// A validated output clamp `[min, max]` within the int8 range (TFLite's
/// fused activation: none, ReLU, ReLU6... all become a clamp).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Activation {
    min: i8,
    max: i8,
}

impl Activation {
    /// No clamp beyond the int8 range.
    pub const NONE: Self = Self { min: i8::MIN, max: i8::MAX };

    /// A clamp to `[min, max]`; both must lie in `-128..=127`, `min <= max`.
    pub const fn new(min: i32, max: i32) -> Result<Self, KernelError> {
        if min < I8_MIN || max > I8_MAX || min > max {
            return Err(KernelError::BadActivation);
        }
        Ok(Self { min: min as i8, max: max as i8 })
    }

    /// ReLU for an output whose zero point is `zero_point`.
    pub const fn relu(zero_point: i32) -> Result<Self, KernelError> {
        Self::new(zero_point, I8_MAX)
    }

    /// Lower bound.
    #[must_use]
    pub const fn min(self) -> i8 {
        self.min
    }

    /// Upper bound.
    #[must_use]
    pub const fn max(self) -> i8 {
        self.max
    }

    /// Clamps any `i32` into `[min, max]`.
    #[must_use]
    pub const fn clamp(self, value: i32) -> i8 {
        if value < self.min as i32 {
            self.min
        } else if value > self.max as i32 {
            self.max
        } else {
            value as i8
        }
    }
}

/// The last step of every quantised operator:
/// `clamp(requant(acc) + output_offset)`.
///
/// The offset is added saturating: since the result is clamped into int8
/// anyway, that equals the exact (unbounded) sum for every input.
#[must_use]
pub const fn finish(acc: i32, requant: Requant, output_offset: i32, activation: Activation) -> i8 {
    activation.clamp(requant.apply(acc).saturating_add(output_offset))
}

/// Checks an input (or filter) offset: `-255..=255` covers `-zero_point` for
/// every int8 zero point with room to spare.
pub const fn check_input_offset(offset: i32) -> Result<(), KernelError> {
    if offset < -255 || offset > 255 {
        return Err(KernelError::BadOffset);
    }
    Ok(())
}

/// Checks an output offset (an output zero point): `-128..=127`.
pub const fn check_output_offset(offset: i32) -> Result<(), KernelError> {
    if offset < I8_MIN || offset > I8_MAX {
        return Err(KernelError::BadOffset);
    }
    Ok(())
}

/// The largest `|q + offset|` over all int8 `q`.
#[must_use]
pub const fn max_abs_offset_value(offset: i32) -> i64 {
    let low = (I8_MIN as i64 + offset as i64).abs();
    let high = (I8_MAX as i64 + offset as i64).abs();
    if low > high { low } else { high }
}

/// Checks that `depth` products of offset int8 values (each at most
/// `max_abs_offset_value(a) * max_abs_offset_value(b)`) cannot overflow an
/// `i32` accumulator.
pub const fn check_depth(depth: usize, a_offset: i32, b_offset: i32) -> Result<(), KernelError> {
    let per_term = max_abs_offset_value(a_offset) * max_abs_offset_value(b_offset);
    let depth = depth as i64;
    // depth <= 2^63 / per_term guards the product itself.
    if per_term != 0 && depth > i32::MAX as i64 / per_term {
        return Err(KernelError::AccumulatorOverflow);
    }
    Ok(())
}

/// Per-output-channel requantisation: one [`Requant`] for all channels, or
/// one (multiplier, shift) pair per channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Requantization<'a> {
    /// One multiplier and shift for the whole tensor.
    PerTensor(Requant),
    /// One multiplier and shift per output channel (TFLite per-channel
    /// quantisation); both slices have one entry per channel.
    PerChannel {
        /// Q0.31 multipliers.
        multipliers: &'a [i32],
        /// Shifts.
        shifts: &'a [i32],
    },
}

impl<'a> Requantization<'a> {
    /// Validates the parameters for `channels` output channels.
    pub fn validate(self, channels: usize) -> Result<ChannelRequant<'a>, KernelError> {
        if let Self::PerChannel { multipliers, shifts } = self {
            if multipliers.len() != channels || shifts.len() != channels {
                return Err(KernelError::ChannelParams);
            }
            for (&m, &s) in multipliers.iter().zip(shifts) {
                Requant::new(m, s)?;
            }
        }
        Ok(ChannelRequant { inner: self, channels })
    }
}

/// [`Requantization`] checked against a channel count.
#[derive(Debug, Clone, Copy)]
pub struct ChannelRequant<'a> {
    inner: Requantization<'a>,
    channels: usize,
}

impl ChannelRequant<'_> {
    /// One [`Requant`] per channel, exactly `channels` of them.
    pub fn iter(&self) -> impl Iterator<Item = Requant> + '_ {
        let (per_tensor, multipliers, shifts) = match self.inner {
            Requantization::PerTensor(r) => (Some(r), &[][..], &[][..]),
            Requantization::PerChannel { multipliers, shifts } => (None, multipliers, shifts),
        };
        let per_channel = multipliers.iter().zip(shifts).map(|(&multiplier, &shift)| Requant { multiplier, shift });
        per_tensor.into_iter().cycle().take(self.channels).chain(per_channel)
    }
}

/// Bias and requantisation of each output channel, validated together.
#[derive(Debug, Clone, Copy)]
pub struct ChannelParams<'a> {
    bias: Option<&'a [i32]>,
    requant: ChannelRequant<'a>,
}

impl<'a> ChannelParams<'a> {
    /// Checks the bias length (if any) and requantisation against
    /// `channels`.
    pub fn new(bias: Option<&'a [i32]>, requant: Requantization<'a>, channels: usize) -> Result<Self, KernelError> {
        if bias.is_some_and(|b| b.len() != channels) {
            return Err(KernelError::ChannelParams);
        }
        Ok(Self { bias, requant: requant.validate(channels)? })
    }

    /// `(bias, requant)` for each output channel in order.
    pub fn iter(&self) -> impl Iterator<Item = (i32, Requant)> + '_ {
        let given = self.bias.unwrap_or(&[]).iter().copied();
        let zeros = core::iter::repeat_n(0, if self.bias.is_some() { 0 } else { self.requant.channels });
        given.chain(zeros).zip(self.requant.iter())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srdhm_matches_tflite_examples() {
        assert_eq!(saturating_rounding_doubling_high_mul(i32::MIN, i32::MIN), i32::MAX);
        assert_eq!(saturating_rounding_doubling_high_mul(1 << 30, 1 << 30), 1 << 29);
        // 2*3*2^30 / 2^31 = 3 exactly.
        // 3 * 2^30 / 2^31 = 1.5 -> 2; -1.5 -> -1 (ties toward +inf).
        assert_eq!(saturating_rounding_doubling_high_mul(3, 1 << 30), 2);
        assert_eq!(saturating_rounding_doubling_high_mul(-3, 1 << 30), -1);
        assert_eq!(saturating_rounding_doubling_high_mul(1, 1 << 30), 1);
        assert_eq!(saturating_rounding_doubling_high_mul(-1, 1 << 30), 0);
        assert_eq!(saturating_rounding_doubling_high_mul(-5, 1 << 30), -2);
    }

    #[test]
    fn rdbp_rounds_half_away_from_zero() {
        assert_eq!(rounding_divide_by_pot(5, 1), 3);
        assert_eq!(rounding_divide_by_pot(-5, 1), -3);
        assert_eq!(rounding_divide_by_pot(4, 1), 2);
        assert_eq!(rounding_divide_by_pot(-4, 2), -1);
        assert_eq!(rounding_divide_by_pot(-6, 2), -2);
        assert_eq!(rounding_divide_by_pot(7, 0), 7);
        assert_eq!(rounding_divide_by_pot(i32::MIN, 31), -1);
        assert_eq!(rounding_divide_by_pot(i32::MAX, 31), 1);
    }

    /// `Requant::apply` against TFLite's literal composition.
    fn literal(r: Requant, acc: i32) -> i32 {
        let left = r.shift().max(0) as u32;
        let right = (-r.shift()).max(0) as u32;
        rounding_divide_by_pot(saturating_rounding_doubling_high_mul(acc.wrapping_shl(left), r.multiplier()), right)
    }

    #[test]
    fn apply_is_tflites_composition() -> Result<(), KernelError> {
        let edges = [i32::MIN, i32::MIN + 1, -(1 << 30) - 1, -(1 << 30), -3, -2, -1, 0, 1, 2, 3, 1 << 30, i32::MAX];
        let multipliers = [0, 1, 2, 3, (1 << 30) - 1, 1 << 30, (1 << 30) + 1, 1_518_500_250, i32::MAX - 1, i32::MAX];
        for &m in &multipliers {
            for shift in -31..=31 {
                let r = Requant::new(m, shift)?;
                for &acc in &edges {
                    assert_eq!(r.apply(acc), literal(r, acc), "acc {acc} multiplier {m} shift {shift}");
                }
            }
        }
        // A linear congruential walk over every operand (Numerical
        // Recipes' constants): deterministic, no dependency.
        let mut state = 0x2545_f491_u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            state
        };
        for _ in 0..200_000 {
            let acc = next().cast_signed() >> (next() % 24);
            let m = (next() >> 1).cast_signed() >> (next() % 8);
            let shift = (next() % 63) as i32 - 31;
            let r = Requant::new(m, shift)?;
            assert_eq!(r.apply(acc), literal(r, acc), "acc {acc} multiplier {m} shift {shift}");
        }
        Ok(())
    }

    #[test]
    fn identity_requant_is_identity() {
        for v in -100_000..100_000 {
            assert_eq!(Requant::IDENTITY.apply(v), v);
        }
    }

    #[test]
    fn quantize_multiplier_round_trips() -> Result<(), KernelError> {
        for &scale in &[1e-9, 0.0003, 0.25, 0.5, 0.7, 1.0, 1.5, 3.0, 1000.0] {
            let r = quantize_multiplier(scale)?;
            assert!((r.real() - scale).abs() <= scale * 1e-9, "{scale} -> {r:?}");
            assert!(r.multiplier() >= 1 << 30);
        }
        assert_eq!(quantize_multiplier(0.0), Ok(Requant::ZERO));
        assert_eq!(quantize_multiplier(1e-20), Ok(Requant::ZERO));
        assert_eq!(quantize_multiplier(-1.0), Err(KernelError::BadScale));
        assert_eq!(quantize_multiplier(f64::NAN), Err(KernelError::BadScale));
        // 0.5 is exactly 2^30 * 2^(0 - 31).
        assert_eq!(quantize_multiplier(0.5)?, Requant::new(1 << 30, 0)?);
        Ok(())
    }

    #[test]
    fn channel_params_iterate_per_channel() -> Result<(), KernelError> {
        let m = [1 << 30, 1 << 30, 1 << 30];
        let s = [0, 1, 2];
        let p = ChannelParams::new(Some(&[7, 8, 9]), Requantization::PerChannel { multipliers: &m, shifts: &s }, 3)?;
        assert_eq!(p.iter().count(), 3);
        for (i, (b, r)) in p.iter().enumerate() {
            assert_eq!(b, 7 + i as i32);
            assert_eq!(r.shift(), i as i32);
        }
        let p = ChannelParams::new(None, Requantization::PerTensor(Requant::IDENTITY), 4)?;
        assert_eq!(p.iter().count(), 4);
        assert!(p.iter().all(|(b, r)| b == 0 && r == Requant::IDENTITY));
        assert_eq!(
            ChannelParams::new(Some(&[1]), Requantization::PerTensor(Requant::IDENTITY), 2).err(),
            Some(KernelError::ChannelParams)
        );
        Ok(())
    }
}
