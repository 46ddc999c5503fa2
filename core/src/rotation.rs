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
//! `std`, every loop bounded (the SVD's iterations by [`MAX_ITERATIONS`]).

use nalgebra::{Matrix3, RealField, Vector3};

use crate::pose::Mat3;

/// Iteration limit of the SVD; a 3×3 `f32` matrix converges in a few dozen.
pub const MAX_ITERATIONS: usize = 200;

/// Why a matrix could not be mapped to a rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum RotationError {
    /// An entry is NaN or infinite.
    NonFinite,
    /// The SVD did not converge within [`MAX_ITERATIONS`].
    NoConvergence,
    /// The two columns Gram–Schmidt starts from are zero or parallel.
    Degenerate,
}

impl core::fmt::Display for RotationError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NonFinite => "a matrix entry is not finite",
            Self::NoConvergence => "SVD did not converge",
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
/// [`RotationError::NonFinite`] if an entry is NaN or infinite;
/// [`RotationError::NoConvergence`] if the SVD does not converge.
pub fn special_orthogonalize(m: &Mat3) -> Result<Mat3, RotationError> {
    if !m.iter().flatten().all(|x| x.is_finite()) {
        return Err(RotationError::NonFinite);
    }
    nearest_rotation(&to_matrix(m)).map(|r| from_matrix(&r))
}

/// [`special_orthogonalize`] on a nalgebra matrix of any float type (the
/// PnP solver's `f64` alignment uses it). `m` must be finite.
///
/// # Errors
/// [`RotationError::NoConvergence`] if the SVD does not converge.
pub fn nearest_rotation<T: RealField + Copy>(m: &Matrix3<T>) -> Result<Matrix3<T>, RotationError> {
    // Scale to unit size so that the SVD's absolute tolerance is relative.
    let scale = m.amax();
    if scale == T::zero() {
        return Ok(Matrix3::identity());
    }
    let svd =
        (m / scale).try_svd(true, true, T::default_epsilon(), MAX_ITERATIONS).ok_or(RotationError::NoConvergence)?;
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(RotationError::NoConvergence);
    };
    // nalgebra does not sort the singular values: flip the direction of the
    // smallest one.
    let smallest = svd.singular_values.imin();
    let flip = (u * v_t).determinant() < T::zero();
    let d = Vector3::from_fn(|i, _| if flip && i == smallest { -T::one() } else { T::one() });
    Ok(u * Matrix3::from_diagonal(&d) * v_t)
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
    let rel = to_matrix(a).transpose() * to_matrix(b);
    libm::acosf(((rel.trace() - 1.0) / 2.0).clamp(-1.0, 1.0))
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
    fn nine_numbers_are_rows_first() {
        assert_eq!(from_nine(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])[1], [4.0, 5.0, 6.0]);
    }
}
