//! The portable dot products of the optimised convolutions: the loops a
//! target's compiler vectorises or pipelines. [`dsp`](super::dsp) has the
//! Armv7E-M ones, which fall back on these for a run's last bytes.

/// Sum over `a` and `b` of `(a + a_offset) * b`, as the reference's dot
/// product, in wrapping arithmetic: the caller's depth check
/// ([`check_depth`](crate::quant::check_depth)) proves that it cannot overflow, and wrapping
/// operations compile to the same loop in test builds (overflow checks on)
/// as in flight builds (off), where the checked ones would keep test builds
/// from vectorising it.
#[inline]
pub(super) fn dot(a: &[i8], a_offset: i32, b: &[i8]) -> i32 {
    a.iter()
        .zip(b)
        .fold(0i32, |acc, (&x, &w)| acc.wrapping_add(i32::from(x).wrapping_add(a_offset).wrapping_mul(i32::from(w))))
}

/// [`dot`] of `a` with `b` and with `c`, loading `a` once for both.
#[inline]
pub(super) fn dot2(a: &[i8], a_offset: i32, b: &[i8], c: &[i8]) -> (i32, i32) {
    a.iter().zip(b).zip(c).fold((0i32, 0i32), |(s, t), ((&x, &w), &v)| {
        let x = i32::from(x).wrapping_add(a_offset);
        (s.wrapping_add(x.wrapping_mul(i32::from(w))), t.wrapping_add(x.wrapping_mul(i32::from(v))))
    })
}

/// [`dot`] of two input runs `a` and `b` (two output pixels) with two
/// filters `w` and `v`: `[a·w, a·v, b·w, b·v]`, each filter byte loaded
/// once for both pixels and each input byte once for both filters.
#[inline]
pub(super) fn dot2x2(a: &[i8], b: &[i8], offset: i32, w: &[i8], v: &[i8]) -> [i32; 4] {
    a.iter().zip(b).zip(w.iter().zip(v)).fold([0i32; 4], |[s, t, u, z], ((&x, &y), (&w, &v))| {
        let (x, y, w, v) =
            (i32::from(x).wrapping_add(offset), i32::from(y).wrapping_add(offset), i32::from(w), i32::from(v));
        [
            s.wrapping_add(x.wrapping_mul(w)),
            t.wrapping_add(x.wrapping_mul(v)),
            u.wrapping_add(y.wrapping_mul(w)),
            z.wrapping_add(y.wrapping_mul(v)),
        ]
    })
}
