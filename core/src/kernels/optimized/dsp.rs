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
//! then run [`dot`], [`dot2`] and [`dot2x2`] from here, and `conv2d` its
//! packed windows ([`super::conv2d_im2col`]: [`pack2`] and
//! [`dot2x2_packed`], the one loop here in `asm!`). Built for any other target,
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
/// Packs two output pixels' windows (`x`, `y`: the same number of bytes,
/// a multiple of 4; a shorter one or a shorter `out` stops it early) for
/// [`dot2x2_packed`]: per 4 input bytes, 4 words of two 16-bit lanes each,
/// every byte with `a_offset` added (`sxtab16`): `x`'s bytes 0 and 2, its
/// bytes 1 and 3, then `y`'s the same. CMSIS-NN's im2col does the same
/// widening once per output pixel instead of once per output channel.
#[inline]
pub fn pack2(x: &[i8], y: &[i8], a_offset: i32, out: &mut [u32]) {
    let offset = lanes_of(a_offset);
    for ((x, y), o) in x.as_chunks::<4>().0.iter().zip(y.as_chunks::<4>().0).zip(out.as_chunks_mut::<4>().0) {
        let (x, y) = (word(x), word(y));
        *o = [sxtab16(offset, x), sxtab16_ror8(offset, x), sxtab16(offset, y), sxtab16_ror8(offset, y)];
    }
}

/// The four dot products of two packed windows ([`pack2`]'s `xy`) with two
/// filter rows `w` and `v`, over as many whole words as all three hold
/// (4 words of `xy` per 4 filter bytes; a filter's last `len % 4` bytes are
/// the caller's): `[x·w, x·v, y·w, y·v]`.
///
/// On the M7 the loop is hand-scheduled (`asm!`): 19 instructions for 16
/// MACs, in the 12 registers inline assembly may use (r6 and r7 are the
/// compiler's), by loading the first pixel's two words again for the second
/// filter rather than holding them (the compiler's own schedule of the
/// same loop held them and spilled three accumulators: 26). Elsewhere it is
/// the same arithmetic in Rust.
#[inline(always)]
#[must_use]
pub fn dot2x2_packed(xy: &[u32], w: &[i8], v: &[i8]) -> [i32; 4] {
    let steps = (xy.len() / 4).min(w.len() / 4).min(v.len() / 4);
    #[cfg(all(feature = "arm-dsp", target_arch = "arm"))]
    {
        arm::dot2x2_packed(xy, w, v, steps)
    }
    #[cfg(not(all(feature = "arm-dsp", target_arch = "arm")))]
    {
        let (mut s, mut t, mut u, mut z) = (0i32, 0i32, 0i32, 0i32);
        let (xy, w, v) = (xy.as_chunks::<4>().0, w.as_chunks::<4>().0, v.as_chunks::<4>().0);
        for (&[xe, xo, ye, yo], (f, g)) in xy.iter().zip(w.iter().zip(v)).take(steps) {
            let (f, g) = (word(f), word(g));
            let (fe, fo, ge, go) = (sxtb16(f), sxtb16_ror8(f), sxtb16(g), sxtb16_ror8(g));
            s = smlad(xo, fo, smlad(xe, fe, s));
            u = smlad(yo, fo, smlad(ye, fe, u));
            t = smlad(xo, go, smlad(xe, ge, t));
            z = smlad(yo, go, smlad(ye, ge, z));
        }
        [s, t, u, z]
    }
}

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
    /// [`super::dot2x2_packed`]'s loop over its first `steps` steps (each 4
    /// words of `xy`, 4 bytes of `w` and of `v`, all in bounds: the caller's
    /// `steps` is at most each length over 4).
    #[inline(always)]
    pub fn dot2x2_packed(xy: &[u32], w: &[i8], v: &[i8], steps: usize) -> [i32; 4] {
        let (mut s, mut t, mut u, mut z) = (0i32, 0i32, 0i32, 0i32);
        if steps == 0 || xy.len() < 4 * steps || w.len() < 4 * steps || v.len() < 4 * steps {
            return [s, t, u, z];
        }
        // SAFETY: the loop runs `steps` (> 0) times and reads 16 bytes of
        // `xy` (word-aligned: `u32`s; `ldrd` needs it) and 4 of `w` and of
        // `v` a step, from their starts: `4 * steps` words and bytes, which
        // the check above keeps within each slice. Word loads of `w` and `v`
        // may be unaligned, which the M7 does for normal memory (as the
        // other loops here, which the compiler emits as `ldr`). It writes no
        // memory and no stack, and clobbers only its own operands and the
        // flags.
        unsafe {
            asm!(
                "2:",
                "ldr {c}, [{f}], #4",
                "ldrd {a}, {b}, [{xy}]",
                "sxtb16 {d}, {c}",
                "sxtb16 {c}, {c}, ror #8",
                "smlad {s}, {a}, {d}, {s}",
                "smlad {s}, {b}, {c}, {s}",
                "ldrd {a}, {b}, [{xy}, #8]",
                "smlad {u}, {a}, {d}, {u}",
                "smlad {u}, {b}, {c}, {u}",
                "ldr {c}, [{g}], #4",
                "sxtb16 {d}, {c}",
                "sxtb16 {c}, {c}, ror #8",
                "smlad {z}, {a}, {d}, {z}",
                "smlad {z}, {b}, {c}, {z}",
                "ldrd {a}, {b}, [{xy}], #16",
                "smlad {t}, {a}, {d}, {t}",
                "smlad {t}, {b}, {c}, {t}",
                "subs {n}, {n}, #1",
                "bne 2b",
                xy = inout(reg) xy.as_ptr() => _,
                f = inout(reg) w.as_ptr() => _,
                g = inout(reg) v.as_ptr() => _,
                n = inout(reg) steps => _,
                s = inout(reg) s,
                t = inout(reg) t,
                u = inout(reg) u,
                z = inout(reg) z,
                a = out(reg) _,
                b = out(reg) _,
                c = out(reg) _,
                d = out(reg) _,
                options(nostack, readonly),
            );
        }
        [s, t, u, z]
    }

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

        /// Two windows packed once, then dotted with two filters, give the
        /// four dot products over their whole words; filters longer than
        /// the windows stop at the windows' end.
        #[test]
        fn packed_windows_give_the_four_dot_products(
            words in 0usize..12,
            extra in 0usize..6,
            runs in proptest::collection::vec(proptest::collection::vec(any::<i8>(), 48 + 6), 4),
            offset in -127i32..=128,
        ) {
            let n = 4 * words;
            let (a, b) = (&runs[0][..n], &runs[1][..n]);
            let (w, v) = (&runs[2][..n + extra], &runs[3][..n + extra]);
            let mut xy = [0u32; 48];
            super::pack2(a, b, offset, &mut xy[..n]);
            let single = |x: &[i8], f: &[i8]| super::super::dot::dot(x, offset, &f[..n]);
            prop_assert_eq!(super::dot2x2_packed(&xy[..n], w, v), [single(a, w), single(a, v), single(b, w), single(b, v)]);
        }
    }
}
