//! Rotations from unconstrained network outputs.
//!
//! The implicit-pose network's DP-PnP head regresses nine numbers, a 3×3
//! matrix `M` with no constraint on it. [`special_orthogonalize`] maps it to
//! the rotation nearest to it in the Frobenius norm (Levinson et al., "An
//! Analysis of SVD for Deep Rotation Estimation", NeurIPS 2020):
//!
//! ```text
//! M = U·Σ·Vᵀ (SVD)      R = U·diag(1, 1, det(U·Vᵀ))·Vᵀ
//! ```
//!
//! The sign correction on the smallest singular direction makes `det R = +1`
//! even when `det M < 0`, so the result is always in SO(3).
//!
//! [`gram_schmidt`] is the 6D alternative (Zhou et al., CVPR 2019): the first
//! two columns, orthonormalised in order, and their cross product. It is kept
//! as the reference the SVD projection is tested against and for a plain
//! rotation head.
//!
//! Both run in `f32` on [`nalgebra`]'s fixed-size matrices: no heap, no
//! `std`, every loop bounded (the SVD's sweeps by [`MAX_SWEEPS`]).
//! Any finite matrix has a result, rank-deficient ones included (one of
//! their nearest rotations).

use nalgebra::{Matrix3, RealField, Vector3};

use crate::pose::Mat3;

/// Sweeps of the Jacobi eigendecomposition behind the SVD; a 3×3 matrix
/// converges to working precision in about five.
pub const MAX_SWEEPS: usize = 16;

/// Why a matrix could not be mapped to a rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RotationError {
    /// An entry is NaN or infinite.
    NonFinite,
    /// The two columns Gram–Schmidt starts from are zero or parallel.
    Degenerate,
}

impl core::fmt::Display for RotationError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NonFinite => "a matrix entry is not finite",
            Self::Degenerate => "columns are zero or parallel",
        })
    }
}

impl core::error::Error for RotationError {}

fn to_matrix(m: &Mat3) -> Matrix3<f32> {
    let [[a, b, c], [d, e, f], [g, h, i]] = *m;
    Matrix3::new(a, b, c, d, e, f, g, h, i)
}

fn from_matrix(m: &Matrix3<f32>) -> Mat3 {
    // nalgebra stores columns; the transpose's columns are the rows.
    m.transpose().data.0
}

/// The 9D network output (rows first) as a matrix.
#[must_use]
pub fn from_nine(v: &[f32; 9]) -> Mat3 {
    let [a, b, c, d, e, f, g, h, i] = *v;
    [[a, b, c], [d, e, f], [g, h, i]]
}

/// The rotation nearest to `m` in the Frobenius norm,
/// `U·diag(1, 1, det(U·Vᵀ))·Vᵀ` (see the [module docs](self)).
///
/// A matrix of rank 2 or less has no unique nearest rotation; the result is
/// then one of them, still a rotation.
///
/// # Errors
/// [`RotationError::NonFinite`] if an entry is NaN or infinite (the only
/// failure: every finite matrix has a result).
pub fn special_orthogonalize(m: &Mat3) -> Result<Mat3, RotationError> {
    nearest_rotation(&to_matrix(m)).map(|r| from_matrix(&r))
}

/// [`special_orthogonalize`] on a nalgebra matrix of any float type (the
/// PnP solver's `f64` alignment uses it).
///
/// Computed as nalgebra's own 3×3 SVD is (McAdams et al.: `V` from the
/// symmetric eigenproblem of `MᵀM`, then the columns of `B = M·V`, which
/// are `σᵢ·uᵢ`), but without a step that can fail: `V` by cyclic Jacobi
/// rotations (`symmetric_eigen`: orthogonal after any number of sweeps),
/// and `U` built from `B` as `u₁ = b₁/‖b₁‖`, `u₂` the unit part of `b₂`
/// orthogonal to `u₁` (any unit vector orthogonal to `u₁` when there is
/// none: rank one), `u₃ = u₁ × u₂`. The third column never needs `b₃`
/// (which vanishes at rank two): with this right-handed `U`,
/// `U·diag(1, 1, det V)·Vᵀ` equals `U_svd·diag(1, 1, det(U_svd·Vᵀ))·Vᵀ` for
/// either sign of `U_svd`'s third column. (nalgebra's SVD and symmetric
/// eigendecomposition both give NaN on some rank-deficient matrices, which
/// the fuzzer found.)
///
/// # Errors
/// [`RotationError::NonFinite`] if an entry is NaN or infinite.
pub fn nearest_rotation<T: RealField + Copy>(m: &Matrix3<T>) -> Result<Matrix3<T>, RotationError> {
    if !m.iter().all(|x| x.is_finite()) {
        return Err(RotationError::NonFinite);
    }
    // Scale to unit size so that the tolerances are relative; then σ₁ ≥ 1.
    let scale = m.amax();
    if scale == T::zero() {
        return Ok(Matrix3::identity());
    }
    let a = m / scale;
    let (values, vectors) = symmetric_eigen(&(a.transpose() * a));
    // Right singular vectors by descending singular value.
    let mut pairs = [
        (values.x, vectors.column(0).into_owned()),
        (values.y, vectors.column(1).into_owned()),
        (values.z, vectors.column(2).into_owned()),
    ];
    pairs.sort_unstable_by(|p, q| q.0.partial_cmp(&p.0).unwrap_or(core::cmp::Ordering::Equal));
    let [(_, v1), (_, v2), (_, v3)] = pairs;
    let v = Matrix3::from_columns(&[v1, v2, v3]);
    let b = a * v;
    let tiny = T::default_epsilon() * nalgebra::convert(16.0);
    // ‖bᵢ‖² is the i-th diagonal value, and they sum to ‖A‖²_F ≥ 1
    // (max |aᵢⱼ| = 1): ‖b₁‖ ≥ 1/√3, so this normalisation is defined.
    let u1 = b.column(0).normalize();
    let b2 = b.column(1) - u1 * u1.dot(&b.column(1));
    let u2 = b2.try_normalize(tiny).unwrap_or_else(|| {
        // Rank one: any direction orthogonal to u₁, from the axis least
        // aligned with it.
        u1.cross(&Vector3::ith(u1.iamin(), T::one())).normalize()
    });
    let sign = if v.determinant() < T::zero() { -T::one() } else { T::one() };
    Ok(Matrix3::from_columns(&[u1, u2, u1.cross(&u2) * sign]) * v.transpose())
}

/// The eigenvalues and eigenvectors (columns) of a symmetric 3×3 matrix
/// by cyclic Jacobi rotations: at most [`MAX_SWEEPS`] sweeps of the three
/// off-diagonal entries, each zeroed by one plane rotation (the rotation
/// angle as Numerical Recipes' `jacobi` takes it, which neither overflows
/// nor divides by zero). The vectors are a product of rotations, so
/// orthonormal however far the sweeps got.
fn symmetric_eigen<T: RealField + Copy>(s: &Matrix3<T>) -> (Vector3<T>, Matrix3<T>) {
    // The diagonal, the upper triangle (the lower is its mirror) and the
    // columns of V, as named values: every plane is a fixed set of them.
    let (mut d1, mut d2, mut d3) = (s.m11, s.m22, s.m33);
    let (mut e12, mut e13, mut e23) = (s.m12, s.m13, s.m23);
    let (mut v1, mut v2, mut v3) = (Vector3::<T>::x(), Vector3::<T>::y(), Vector3::<T>::z());
    let (zero, one, two) = (T::zero(), T::one(), nalgebra::convert::<f64, T>(2.0));
    for _ in 0..MAX_SWEEPS {
        let off = e12.abs() + e13.abs() + e23.abs();
        if off <= T::default_epsilon() * (d1.abs() + d2.abs() + d3.abs()) {
            break;
        }
        for plane in 0..3 {
            // (a_pp, a_qq, a_pq, a_rp, a_rq, v_p, v_q) for the plane (p, q)
            // and the third index r.
            let (app, aqq, apq, arp, arq, vp, vq) = match plane {
                0 => (&mut d1, &mut d2, &mut e12, &mut e13, &mut e23, &mut v1, &mut v2),
                1 => (&mut d1, &mut d3, &mut e13, &mut e12, &mut e23, &mut v1, &mut v3),
                _ => (&mut d2, &mut d3, &mut e23, &mut e12, &mut e13, &mut v2, &mut v3),
            };
            if *apq == zero {
                continue;
            }
            // tan of the rotation angle, the smaller root of t² + 2θt − 1.
            let theta = (*aqq - *app) / (two * *apq);
            let t = if theta.abs() > nalgebra::convert(1e15) {
                // θ² would lose everything (or overflow): t ≈ 1/(2θ).
                one / (two * theta)
            } else {
                let t = one / (theta.abs() + (theta * theta + one).sqrt());
                if theta < zero { -t } else { t }
            };
            let c = one / (t * t + one).sqrt();
            let sn = t * c;
            // A ← JᵀAJ for the rotation J in the plane, which zeroes a_pq;
            // V ← VJ.
            *app -= t * *apq;
            *aqq += t * *apq;
            *apq = zero;
            (*arp, *arq) = (c * *arp - sn * *arq, sn * *arp + c * *arq);
            (*vp, *vq) = (*vp * c - *vq * sn, *vp * sn + *vq * c);
        }
    }
    (Vector3::new(d1, d2, d3), Matrix3::from_columns(&[v1, v2, v3]))
}

/// The 6D (Gram–Schmidt) rotation of `m`'s first two columns `a₁, a₂`:
/// `b₁ = a₁/‖a₁‖`, `b₂ = (a₂ − (b₁·a₂)b₁)/‖·‖`, `b₃ = b₁ × b₂`.
///
/// # Errors
/// [`RotationError::NonFinite`] if an entry of the two columns is NaN or
/// infinite; [`RotationError::Degenerate`] if they are zero or parallel.
pub fn gram_schmidt(m: &Mat3) -> Result<Mat3, RotationError> {
    let a = to_matrix(m);
    let (a1, a2) = (a.column(0).into_owned(), a.column(1).into_owned());
    if !a1.iter().chain(a2.iter()).all(|x| x.is_finite()) {
        return Err(RotationError::NonFinite);
    }
    let b1 = a1.try_normalize(f32::MIN_POSITIVE).ok_or(RotationError::Degenerate)?;
    let b2 = (a2 - b1 * b1.dot(&a2)).try_normalize(f32::EPSILON * a2.norm()).ok_or(RotationError::Degenerate)?;
    let b3 = b1.cross(&b2);
    Ok(from_matrix(&Matrix3::from_columns(&[b1, b2, b3])))
}

/// `‖RᵀR − I‖_max` and `det R`: how far `r` is from a rotation.
#[must_use]
pub fn orthonormality(r: &Mat3) -> (f32, f32) {
    let m = to_matrix(r);
    ((m.transpose() * m - Matrix3::identity()).amax(), m.determinant())
}

/// The angle of the rotation `aᵀ·b` between two rotations, radians in
/// `[0, π]`.
#[must_use]
pub fn angle_between(a: &Mat3, b: &Mat3) -> f32 {
    // atan2 of the sine (half the skew part's norm) and the cosine: exact
    // to rounding at every angle, where acos of the cosine alone loses
    // everything below about 5e-4 rad in f32.
    let rel = to_matrix(a).transpose() * to_matrix(b);
    let skew = Vector3::new(rel.m32 - rel.m23, rel.m13 - rel.m31, rel.m21 - rel.m12);
    libm::atan2f(0.5 * skew.norm(), 0.5 * (rel.trace() - 1.0))
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;
    use crate::pose::Euler;
    use proptest::prelude::*;

    fn frobenius(a: &Mat3, b: &Mat3) -> f32 {
        (to_matrix(a) - to_matrix(b)).norm()
    }

    /// The orthogonal polar factor of `m` (det > 0) in `f64` by Newton's
    /// iteration `X ← (X + X⁻ᵀ)/2`: an independent route to `U·Vᵀ`.
    fn polar_f64(m: &Mat3) -> Option<[[f64; 3]; 3]> {
        let mut x = Matrix3::<f64>::from_fn(|r, c| f64::from(m[r][c]));
        for _ in 0..100 {
            let inv_t = x.try_inverse()?.transpose();
            x = (x + inv_t) * 0.5;
        }
        Some(core::array::from_fn(|r| core::array::from_fn(|c| x[(r, c)])))
    }

    fn matrix() -> impl Strategy<Value = Mat3> {
        proptest::array::uniform3(proptest::array::uniform3(-10.0f32..10.0))
    }

    fn euler() -> impl Strategy<Value = Euler> {
        (-3.1f32..3.1, -1.5f32..1.5, -3.1f32..3.1).prop_map(|(rx, ry, rz)| Euler { rx, ry, rz })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn any_matrix_maps_into_so3(m in matrix()) {
            let r = special_orthogonalize(&m).unwrap();
            let (err, det) = orthonormality(&r);
            prop_assert!(err < 1e-5, "RᵀR − I = {err}");
            prop_assert!((det - 1.0).abs() < 1e-5, "det {det}");
        }

        #[test]
        fn rank_one_and_two_matrices_map_into_so3(m in matrix(), n in matrix(), e in euler()) {
            // Outer products of random vectors, and matrices through a
            // rotation with a zero singular value, and the nearest-ness
            // against a random rotation.
            let (a, b, c, d) = (to_matrix(&m).column(0).into_owned(), to_matrix(&m).column(1).into_owned(),
                to_matrix(&n).column(0).into_owned(), to_matrix(&n).column(1).into_owned());
            let r = e.to_matrix();
            let rank2 = to_matrix(&r) * Matrix3::from_diagonal(&Vector3::new(m[0][0], n[0][0], 0.0));
            for k in [a * c.transpose(), a * c.transpose() + b * d.transpose(), rank2] {
                let k = from_matrix(&k);
                let out = special_orthogonalize(&k).unwrap();
                let (err, det) = orthonormality(&out);
                prop_assert!(err < 1e-5 && (det - 1.0).abs() < 1e-5, "{k:?}: {out:?}");
                prop_assert!(frobenius(&out, &k) <= frobenius(&r, &k) + 1e-3);
            }
        }

        #[test]
        fn the_svd_projection_is_nearest(m in matrix(), e in euler()) {
            // Frobenius-nearest among all rotations, so at least as near as
            // Gram–Schmidt's and as a random rotation.
            let r = special_orthogonalize(&m).unwrap();
            let d = frobenius(&r, &m);
            if let Ok(g) = gram_schmidt(&m) {
                prop_assert!(d <= frobenius(&g, &m) + 1e-4, "{d} > {}", frobenius(&g, &m));
            }
            prop_assert!(d <= frobenius(&e.to_matrix(), &m) + 1e-4);
        }

        #[test]
        fn positive_determinant_matches_the_polar_factor(m in matrix()) {
            // det(−M) = −det M: make it positive, away from singular.
            let det = to_matrix(&m).determinant();
            prop_assume!(det.abs() > 1.0);
            let m: Mat3 = if det > 0.0 { m } else { core::array::from_fn(|i| core::array::from_fn(|j| -m[i][j])) };
            let r = special_orthogonalize(&m).unwrap();
            let p = polar_f64(&m).unwrap();
            for (rr, pr) in r.iter().zip(&p) {
                for (a, b) in rr.iter().zip(pr) {
                    prop_assert!((f64::from(*a) - b).abs() < 1e-4, "{r:?} vs {p:?}");
                }
            }
        }

        #[test]
        fn a_rotation_is_its_own_projection(e in euler(), s in 0.01f32..100.0) {
            let r = e.to_matrix();
            let scaled: Mat3 = core::array::from_fn(|i| core::array::from_fn(|j| r[i][j] * s));
            let svd = special_orthogonalize(&scaled).unwrap();
            let gs = gram_schmidt(&scaled).unwrap();
            prop_assert!(angle_between(&svd, &r) < 1e-3);
            prop_assert!(frobenius(&svd, &r) < 1e-5 * 3.0, "{}", frobenius(&svd, &r));
            prop_assert!(frobenius(&gs, &r) < 1e-5 * 3.0, "{}", frobenius(&gs, &r));
        }

        #[test]
        fn noise_moves_svd_and_gram_schmidt_alike(e in euler(), n in matrix()) {
            // Near a rotation the two agree to first order in the noise.
            let r = e.to_matrix();
            let m: Mat3 = core::array::from_fn(|i| core::array::from_fn(|j| r[i][j] + 1e-4 * n[i][j]));
            let (svd, gs) = (special_orthogonalize(&m).unwrap(), gram_schmidt(&m).unwrap());
            prop_assert!(angle_between(&svd, &r) < 5e-3);
            prop_assert!(angle_between(&svd, &gs) < 5e-3);
        }
    }

    #[test]
    fn a_reflection_becomes_a_rotation() {
        // diag(1, 1, −1): the nearest rotation flips the smallest direction;
        // with all singular values equal any single flip is nearest, so check
        // membership of SO(3) and the distance 2 (one column flipped).
        let m = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
        let r = special_orthogonalize(&m).unwrap();
        let (err, det) = orthonormality(&r);
        assert!(err < 1e-6 && (det - 1.0).abs() < 1e-6, "{r:?}");
        assert!((frobenius(&r, &m) - 2.0).abs() < 1e-5, "{}", frobenius(&r, &m));
        // A reflection with a distinct smallest singular value: the flip
        // lands on it.
        let m = [[3.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, -0.5]];
        let r = special_orthogonalize(&m).unwrap();
        let want = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(frobenius(&r, &want) < 1e-6, "{r:?}");
    }

    #[test]
    fn a_known_matrix_gives_the_known_rotation() {
        // M = R_z(90°)·diag(2, 1, 0.5): its nearest rotation is R_z(90°).
        let m = [[0.0, -1.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.5]];
        let r = special_orthogonalize(&m).unwrap();
        let want = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(frobenius(&r, &want) < 1e-6, "{r:?}");
        assert!(
            (angle_between(&r, &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) - core::f32::consts::FRAC_PI_2)
                .abs()
                < 1e-6
        );
    }

    #[test]
    fn bad_input_is_an_error_value() {
        let mut m = [[1.0f32, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        m[1][2] = f32::NAN;
        assert_eq!(special_orthogonalize(&m), Err(RotationError::NonFinite));
        m[1][2] = f32::INFINITY;
        assert_eq!(special_orthogonalize(&m), Err(RotationError::NonFinite));
        assert_eq!(gram_schmidt(&[[0.0; 3]; 3]), Err(RotationError::Degenerate));
        assert_eq!(gram_schmidt(&[[1.0, 2.0, 0.0], [1.0, 2.0, 0.0], [1.0, 2.0, 0.0]]), Err(RotationError::Degenerate));
        // Zero and tiny matrices still give a rotation.
        for s in [0.0f32, 1e-30, 1e30] {
            let r = special_orthogonalize(&[[s, 0.0, 0.0], [0.0, s, 0.0], [0.0, 0.0, s]]).unwrap();
            let (err, det) = orthonormality(&r);
            assert!(err < 1e-5 && (det - 1.0).abs() < 1e-5, "{s}: {r:?}");
        }
    }

    #[test]
    fn rank_deficient_matrices_still_give_a_rotation() {
        // The fuzzer's first find (fuzz/fuzz_targets/implicit.rs): a
        // rank-one matrix of tiny entries gave NaN.
        for m in [
            [[6.162_976_6e-33, 0.0, 2.343_383_4e-38], [0.0; 3], [0.0; 3]],
            [[1.0, 0.0, 3.8e-6], [0.0; 3], [0.0; 3]],
            [[1.0, 0.0, 0.0], [0.0; 3], [0.0; 3]],
            [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0; 3]],
        ] {
            let r = special_orthogonalize(&m).unwrap();
            let (err, det) = orthonormality(&r);
            assert!(err < 1e-5 && (det - 1.0).abs() < 1e-5, "{m:?}: {r:?}");
        }
    }

    #[test]
    fn small_angles_are_measured_exactly() {
        for angle in [0.0f32, 1e-6, 1e-4, 0.01, 1.0, 3.0, core::f32::consts::PI] {
            let r = Euler { rx: 0.0, ry: 0.0, rz: angle }.to_matrix();
            let got = angle_between(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], &r);
            assert!((got - angle).abs() <= 1e-6 * angle.max(1e-3), "{angle}: {got}");
        }
    }

    #[test]
    fn nine_numbers_are_rows_first() {
        assert_eq!(from_nine(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])[1], [4.0, 5.0, 6.0]);
    }
}
