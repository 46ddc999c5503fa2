//! The convolutions' dot products on the Armv7E-M DSP extension (Cortex-M4,
//! M7): two 16-bit products and their sum with the accumulator in one
//! `smlad`, after `sxtab16` / `sxtb16` have sign-extended the even and odd
//! bytes of a word into two 16-bit lanes (adding the input offset on the
//! way). Four input bytes are one load, against one load and one `mla` per
//! byte in the portable loop.
//!
//! The firmware of a DSP-capable core turns this on with the `arm-dsp`
//! feature (rustc gives no stable `target_feature` for it), and
//! [`conv2d`](super::conv2d) and [`transpose_conv2d`](super::transpose_conv2d)
//! then run [`dot`], [`dot2`] and [`dot2x2`] from here. Built for any other target,
//! the four instructions are their definitions in the Arm Architecture
//! Reference Manual written in Rust, so the host's property tests (below)
//! run the same lane arithmetic the board does; the QEMU runs, bit-exact
//! with the host over whole networks, check the instructions themselves.
//!
//! Exactness: every lane sum `x + offset` is in `-255..=255` (an int8 plus
//! an offset in `-127..=128`, which the blob validator holds), so it fits
//! 16 bits; every product and sum is then an exact integer and the int32
//! accumulator wraps as the portable one does (`smlad`'s saturation flag is
//! never read).

/// `offset` in both 16-bit lanes of a word: the first operand of
/// [`sxtab16`].
#[inline]
fn lanes_of(offset: i32) -> u32 {
    // Only the low 16 bits of the offset (in `-127..=128`) are kept.
    (offset.cast_unsigned() & 0xffff) * 0x1_0001
}

/// The portable loop's `dot` on the DSP extension: the same sum, four bytes
/// a step, the last `len % 4` by the portable loop. Runs of unequal length
/// are cut to the shortest, as `zip` cuts them there.
#[inline]
#[must_use]
pub fn dot(a: &[i8], a_offset: i32, b: &[i8]) -> i32 {
    let n = a.len().min(b.len());
    let (a, b) = (a.get(..n).unwrap_or_default(), b.get(..n).unwrap_or_default());
    let offset = lanes_of(a_offset);
    let ((aw, ar), (bw, br)) = (a.as_chunks::<4>(), b.as_chunks::<4>());
    let mut s = 0i32;
    for (x, w) in aw.iter().zip(bw) {
        let (x, w) = (word(x), word(w));
        s = smlad(sxtab16(offset, x), sxtb16(w), s);
        s = smlad(sxtab16_ror8(offset, x), sxtb16_ror8(w), s);
    }
    s.wrapping_add(super::dot::dot(ar, a_offset, br))
}

/// The portable loop's `dot2` on the DSP extension: `a`'s lanes are
/// extended once for both filters.
#[inline]
#[must_use]
pub fn dot2(a: &[i8], a_offset: i32, b: &[i8], c: &[i8]) -> (i32, i32) {
    let n = a.len().min(b.len()).min(c.len());
    let (a, b, c) = (a.get(..n).unwrap_or_default(), b.get(..n).unwrap_or_default(), c.get(..n).unwrap_or_default());
    let offset = lanes_of(a_offset);
    let ((aw, ar), (bw, br), (cw, cr)) = (a.as_chunks::<4>(), b.as_chunks::<4>(), c.as_chunks::<4>());
    let (mut s, mut t) = (0i32, 0i32);
    for ((x, w), v) in aw.iter().zip(bw).zip(cw) {
        let x = word(x);
        // Bytes 0 and 2 of `x`, then bytes 1 and 3, each plus the offset.
        let (even, odd) = (sxtab16(offset, x), sxtab16_ror8(offset, x));
        let w = word(w);
        s = smlad(even, sxtb16(w), s);
        s = smlad(odd, sxtb16_ror8(w), s);
        let v = word(v);
        t = smlad(even, sxtb16(v), t);
        t = smlad(odd, sxtb16_ror8(v), t);
    }
    let (s2, t2) = super::dot::dot2(ar, a_offset, br, cr);
    (s.wrapping_add(s2), t.wrapping_add(t2))
}

/// The portable loop's `dot2x2` on the DSP extension: two output pixels'
/// input runs `a` and `b` against two filters `w` and `v`, each filter
/// word extended once for both pixels and each input word once for both
/// filters (eight `smlad`, 16 MACs, per four bytes).
#[inline(always)]
#[must_use]
pub fn dot2x2(a: &[i8], b: &[i8], a_offset: i32, w: &[i8], v: &[i8]) -> [i32; 4] {
    let n = a.len().min(b.len()).min(w.len()).min(v.len());
    let [a, b, w, v] = [a, b, w, v].map(|x| x.get(..n).unwrap_or_default());
    let offset = lanes_of(a_offset);
    let ((aw, ar), (bw, br), (ww, wr), (vw, vr)) =
        (a.as_chunks::<4>(), b.as_chunks::<4>(), w.as_chunks::<4>(), v.as_chunks::<4>());
    let (mut s, mut t, mut u, mut z) = (0i32, 0i32, 0i32, 0i32);
    for ((x, y), (f, g)) in aw.iter().zip(bw).zip(ww.iter().zip(vw)) {
        let (f, g) = (word(f), word(g));
        let (fe, fo, ge, go) = (sxtb16(f), sxtb16_ror8(f), sxtb16(g), sxtb16_ror8(g));
        let x = word(x);
        let (xe, xo) = (sxtab16(offset, x), sxtab16_ror8(offset, x));
        s = smlad(xo, fo, smlad(xe, fe, s));
        t = smlad(xo, go, smlad(xe, ge, t));
        let y = word(y);
        let (ye, yo) = (sxtab16(offset, y), sxtab16_ror8(offset, y));
        u = smlad(yo, fo, smlad(ye, fe, u));
        z = smlad(yo, go, smlad(ye, ge, z));
    }
    let [s2, t2, u2, z2] = super::dot::dot2x2(ar, br, a_offset, wr, vr);
    [s.wrapping_add(s2), t.wrapping_add(t2), u.wrapping_add(u2), z.wrapping_add(z2)]
}

/// Four bytes as one little-endian word (one `ldr`; the M7 loads unaligned
/// words).
#[inline]
fn word(bytes: &[i8; 4]) -> u32 {
    u32::from_le_bytes(bytes.map(i8::cast_unsigned))
}

#[cfg(all(feature = "arm-dsp", target_arch = "arm"))]
use arm::{smlad, sxtab16, sxtab16_ror8, sxtb16, sxtb16_ror8};
#[cfg(not(all(feature = "arm-dsp", target_arch = "arm")))]
use emulated::{smlad, sxtab16, sxtab16_ror8, sxtb16, sxtb16_ror8};

/// The instructions, one `asm!` each: register operands only, so the
/// compiler allocates registers and schedules around them.
#[cfg(all(feature = "arm-dsp", target_arch = "arm"))]
mod arm {
    use core::arch::asm;

    /// `sxtab16 d, a, b`.
    #[inline(always)]
    pub fn sxtab16(a: u32, b: u32) -> u32 {
        let d: u32;
        // SAFETY: a register-to-register instruction of the DSP extension,
        // which the `arm-dsp` feature is only turned on for; it touches no
        // memory, stack or flags.
        unsafe {
            asm!("sxtab16 {d}, {a}, {b}", d = lateout(reg) d, a = in(reg) a, b = in(reg) b, options(pure, nomem, nostack, preserves_flags))
        };
        d
    }

    /// `sxtab16 d, a, b, ror #8`.
    #[inline(always)]
    pub fn sxtab16_ror8(a: u32, b: u32) -> u32 {
        let d: u32;
        // SAFETY: as `sxtab16`.
        unsafe {
            asm!("sxtab16 {d}, {a}, {b}, ror #8", d = lateout(reg) d, a = in(reg) a, b = in(reg) b, options(pure, nomem, nostack, preserves_flags))
        };
        d
    }

    /// `sxtb16 d, b`.
    #[inline(always)]
    pub fn sxtb16(b: u32) -> u32 {
        let d: u32;
        // SAFETY: as `sxtab16`.
        unsafe {
            asm!("sxtb16 {d}, {b}", d = lateout(reg) d, b = in(reg) b, options(pure, nomem, nostack, preserves_flags))
        };
        d
    }

    /// `sxtb16 d, b, ror #8`.
    #[inline(always)]
    pub fn sxtb16_ror8(b: u32) -> u32 {
        let d: u32;
        // SAFETY: as `sxtab16`.
        unsafe {
            asm!("sxtb16 {d}, {b}, ror #8", d = lateout(reg) d, b = in(reg) b, options(pure, nomem, nostack, preserves_flags))
        };
        d
    }

    /// `smlad d, a, b, acc`.
    #[inline(always)]
    pub fn smlad(a: u32, b: u32, acc: i32) -> i32 {
        let d: i32;
        // SAFETY: as `sxtab16`, except that it may set the sticky Q
        // (saturation) flag, so the flags are not declared preserved;
        // nothing here reads Q.
        unsafe {
            asm!("smlad {d}, {a}, {b}, {acc}", d = lateout(reg) d, a = in(reg) a, b = in(reg) b, acc = in(reg) acc, options(pure, nomem, nostack))
        };
        d
    }
}

/// The instructions as the Arm Architecture Reference Manual (Armv7-M,
/// A7.7) defines them, for every target but a DSP-enabled Arm one.
#[cfg_attr(all(feature = "arm-dsp", target_arch = "arm"), allow(dead_code))]
mod emulated {
    /// The two 16-bit lanes of a word, low first.
    fn lanes(x: u32) -> [i16; 2] {
        [(x as u16).cast_signed(), ((x >> 16) as u16).cast_signed()]
    }

    fn word(lanes: [i16; 2]) -> u32 {
        u32::from(lanes[0].cast_unsigned()) | (u32::from(lanes[1].cast_unsigned()) << 16)
    }

    /// `SXTAB16`: each lane of `a` plus the sign-extended byte 0 (low) and
    /// byte 2 (high) of `b`, modulo 2¹⁶.
    pub fn sxtab16(a: u32, b: u32) -> u32 {
        let [lo, hi] = lanes(a);
        let byte = |k: u32| i16::from(((b >> (8 * k)) as u8).cast_signed());
        word([lo.wrapping_add(byte(0)), hi.wrapping_add(byte(2))])
    }

    /// `SXTAB16` with `b` rotated right by 8 bits: bytes 1 and 3.
    pub fn sxtab16_ror8(a: u32, b: u32) -> u32 {
        sxtab16(a, b.rotate_right(8))
    }

    /// `SXTB16`: `SXTAB16` onto zero lanes.
    pub fn sxtb16(b: u32) -> u32 {
        sxtab16(0, b)
    }

    /// `SXTB16` with `b` rotated right by 8 bits.
    pub fn sxtb16_ror8(b: u32) -> u32 {
        sxtab16_ror8(0, b)
    }

    /// `SMLAD`: `acc` plus the products of the low lanes and of the high
    /// lanes, the exact sum's low 32 bits.
    pub fn smlad(a: u32, b: u32, acc: i32) -> i32 {
        let ([a0, a1], [b0, b1]) = (lanes(a), lanes(b));
        acc.wrapping_add(i32::from(a0) * i32::from(b0)).wrapping_add(i32::from(a1) * i32::from(b1))
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        /// Hand-worked values of each instruction, lane order included.
        #[test]
        fn the_instructions_by_hand() {
            // Bytes (low first) 0x01, 0xff (-1), 0x80 (-128), 0x7f.
            let b = 0x7f80_ff01;
            assert_eq!(sxtb16(b), word([1, -128]));
            assert_eq!(sxtb16_ror8(b), word([-1, 127]));
            assert_eq!(sxtab16(word([10, -10]), b), word([11, -138]));
            assert_eq!(sxtab16_ror8(word([i16::MAX, 5]), b), word([i16::MAX - 1, 132]));
            // Lane sums wrap modulo 2^16.
            assert_eq!(sxtab16(word([i16::MAX, i16::MIN]), 0x00ff_0001), word([i16::MIN, i16::MAX]));
            assert_eq!(smlad(word([3, -4]), word([5, 6]), 100), 100 + 15 - 24);
            // The exact sum's low 32 bits: 2^30 + 2^30 wraps to i32::MIN.
            assert_eq!(smlad(word([i16::MIN, i16::MIN]), word([i16::MIN, i16::MIN]), 0), i32::MIN);
        }
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// The packed dot products equal the portable ones on every length
        /// (whole words and tails), offset and byte, and on runs of unequal
        /// length.
        #[test]
        fn packed_equals_portable(
            a in proptest::collection::vec(any::<i8>(), 0..40),
            b in proptest::collection::vec(any::<i8>(), 0..40),
            c in proptest::collection::vec(any::<i8>(), 0..40),
            offset in -127i32..=128,
        ) {
            prop_assert_eq!(super::dot(&a, offset, &b), super::super::dot::dot(&a, offset, &b));
            prop_assert_eq!(super::dot2(&a, offset, &b, &c), super::super::dot::dot2(&a, offset, &b, &c));
            let n = a.len().min(b.len()).min(c.len());
            let (a, b, c) = (&a[..n], &b[..n], &c[..n]);
            prop_assert_eq!(super::dot2(a, offset, b, c), super::super::dot::dot2(a, offset, b, c));
        }

        /// The two-pixel, two-filter products equal the portable ones, and
        /// each equals the single dot product it stands for.
        #[test]
        fn packed_two_by_two_equals_portable(
            runs in proptest::collection::vec(proptest::collection::vec(any::<i8>(), 0..40), 4),
            offset in -127i32..=128,
        ) {
            let (a, b, w, v) = (&runs[0], &runs[1], &runs[2], &runs[3]);
            let packed = super::dot2x2(a, b, offset, w, v);
            prop_assert_eq!(packed, super::super::dot::dot2x2(a, b, offset, w, v));
            let n = a.len().min(b.len()).min(w.len()).min(v.len());
            let single = |x: &[i8], f: &[i8]| super::super::dot::dot(&x[..n], offset, &f[..n]);
            prop_assert_eq!(packed, [single(a, w), single(a, v), single(b, w), single(b, v)]);
        }
    }
}
