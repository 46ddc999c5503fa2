//! Frames, units and the Euler-angle convention: defined once, here, and
//! used by the renderer, training, evaluation and the on-board decoder.
//!
//! - **Camera frame** (OpenCV): `+x` right, `+y` down, `+z` forward along the
//!   optical axis; origin at the visible camera's centre of projection. The
//!   IR image is registered to the visible one, so both share it.
//! - **Target pose**: a point `p_body` of the target's body frame is at
//!   `p_cam = R · p_body + t` in the camera frame. `t = (x, y, z)` in metres
//!   here (labels files give millimetres); `z` is the depth.
//! - **Euler angles** `(rx, ry, rz)` in radians (labels: degrees):
//!   `R = Rz(rz) · Ry(ry) · Rx(rx)`, i.e. rotate the body about the camera's
//!   `x` axis first, then `y`, then `z` (extrinsic x-y-z). Each `R?(a)` is
//!   the right-handed rotation by `a` about that axis. Unique for
//!   `|ry| < 90°`, which the ±35° training ranges keep well inside.

/// A 3×3 matrix, rows first.
pub type Mat3 = [[f32; 3]; 3];

/// Euler angles in radians under the convention above.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Euler {
    /// Rotation about the camera `x` axis (applied first).
    pub rx: f32,
    /// Rotation about the camera `y` axis.
    pub ry: f32,
    /// Rotation about the camera `z` axis (applied last).
    pub rz: f32,
}

impl Euler {
    /// The rotation matrix `Rz(rz) · Ry(ry) · Rx(rx)`.
    #[must_use]
    pub fn to_matrix(self) -> Mat3 {
        let (sx, cx) = (libm::sinf(self.rx), libm::cosf(self.rx));
        let (sy, cy) = (libm::sinf(self.ry), libm::cosf(self.ry));
        let (sz, cz) = (libm::sinf(self.rz), libm::cosf(self.rz));
        [
            [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
            [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
            [-sy, cy * sx, cy * cx],
        ]
    }

    /// The angles of a rotation matrix (`ry` in `[-90°, 90°]`).
    #[must_use]
    pub fn from_matrix(r: &Mat3) -> Self {
        let [[r00, _, _], [r10, _, _], [r20, r21, r22]] = *r;
        let ry = libm::asinf((-r20).clamp(-1.0, 1.0));
        let rx = libm::atan2f(r21, r22);
        let rz = libm::atan2f(r10, r00);
        Self { rx, ry, rz }
    }
}

/// The pose of the target in the camera frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Pose {
    /// `t = (x, y, z)`, metres.
    pub translation: [f32; 3],
    /// Orientation.
    pub euler: Euler,
}

impl Pose {
    /// `R · p + t`.
    #[must_use]
    pub fn transform(&self, p: [f32; 3]) -> [f32; 3] {
        let r = self.euler.to_matrix();
        let t = self.translation;
        let row = |i: usize| {
            let [a, b, c] = r.get(i).copied().unwrap_or([0.0; 3]);
            a * p[0] + b * p[1] + c * p[2]
        };
        [row(0) + t[0], row(1) + t[1], row(2) + t[2]]
    }
}

/// A rigid transform `p ↦ R·p + t`: a pose held as a rotation matrix (the
/// implicit-pose family's output and the PnP solvers'), not Euler angles.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RigidPose {
    /// `R`, rows first.
    pub rotation: Mat3,
    /// `t`, metres.
    pub translation: [f32; 3],
}

impl RigidPose {
    /// The identity transform.
    pub const IDENTITY: Self =
        Self { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] };

    /// `R · p + t`.
    #[must_use]
    pub fn transform(&self, p: [f32; 3]) -> [f32; 3] {
        let [r0, r1, r2] = self.rotation;
        let t = self.translation;
        let dot = |r: [f32; 3]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2];
        [dot(r0) + t[0], dot(r1) + t[1], dot(r2) + t[2]]
    }
}

impl From<Pose> for RigidPose {
    fn from(p: Pose) -> Self {
        Self { rotation: p.euler.to_matrix(), translation: p.translation }
    }
}

/// The rotation `Q` that takes the optical axis `+z` to the ray through
/// `t` by the shortest arc (the identity for `t` on the axis, or for a `t`
/// that is zero or not finite).
///
/// A crop around an object looks the same for every ray it is seen along
/// when the *allocentric* rotation `Qᵀ·R` is the same (Kundu et al. 2018;
/// GDR-Net): the pose network reads that from a crop, and
/// [`egocentric`] turns it back.
#[must_use]
pub fn ray_rotation(t: [f32; 3]) -> Mat3 {
    // Scaled to its largest component first: the squares of a very small
    // or very large `t` would underflow or overflow, and the direction lose
    // its unit length (the fuzzer found a non-orthonormal `Q` that way).
    let m = t.iter().fold(0.0f32, |m, &v| m.max(libm::fabsf(v)));
    if !(m.is_finite() && m > 0.0) || t.iter().any(|v| v.is_nan()) {
        return RigidPose::IDENTITY.rotation;
    }
    let u = [t[0] / m, t[1] / m, t[2] / m];
    let n = libm::sqrtf(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    let d = [u[0] / n, u[1] / n, u[2] / n];
    // Axis e_z × d = (−d_y, d_x, 0), |axis| = sin θ, cos θ = d_z.
    let (ax, ay) = (-d[1], d[0]);
    let s = libm::sqrtf(ax * ax + ay * ay);
    let c = d[2];
    if s < 1e-7 {
        return if c > 0.0 {
            RigidPose::IDENTITY.rotation
        } else {
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
        };
    }
    let (kx, ky) = (ax / s, ay / s);
    // Rodrigues with k = (kx, ky, 0): R = I + sin θ K + (1 − cos θ) K².
    let v = 1.0 - c;
    [[1.0 - v * ky * ky, v * kx * ky, s * ky], [v * kx * ky, 1.0 - v * kx * kx, -s * kx], [-s * ky, s * kx, c]]
}

fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0f32; 3]; 3];
    for (row, a_row) in out.iter_mut().zip(a) {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a_row.iter().zip(b).map(|(x, b_row)| x * b_row.get(j).copied().unwrap_or(0.0)).sum();
        }
    }
    out
}

fn transpose(a: &Mat3) -> Mat3 {
    let [[a0, a1, a2], [b0, b1, b2], [c0, c1, c2]] = *a;
    [[a0, b0, c0], [a1, b1, c1], [a2, b2, c2]]
}

/// The allocentric rotation `Qᵀ·R` of an object at `t` with (egocentric)
/// rotation `r`; see [`ray_rotation`].
#[must_use]
pub fn allocentric(r: &Mat3, t: [f32; 3]) -> Mat3 {
    mat_mul(&transpose(&ray_rotation(t)), r)
}

/// The egocentric rotation `Q·R_allo` of an object at `t`; the inverse of
/// [`allocentric`].
#[must_use]
pub fn egocentric(r_allo: &Mat3, t: [f32; 3]) -> Mat3 {
    mat_mul(&ray_rotation(t), r_allo)
}

/// A pinhole camera (no distortion: the registered images are rectified).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Camera {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels (pixel centres at integer + 0.5 from the
    /// image's left edge).
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Camera {
    /// The VIPE paper's visible camera at 1920×1080.
    pub const VIPE_1920: Self =
        Self { fx: 1764.245, fy: 1762.718, cx: 975.3085, cy: 531.5116, width: 1920, height: 1080 };

    /// The same camera resampled to `width × height` (focal lengths and
    /// principal point scale with each axis).
    #[must_use]
    pub fn resampled(&self, width: u32, height: u32) -> Self {
        let sx = width as f32 / self.width as f32;
        let sy = height as f32 / self.height as f32;
        Self { fx: self.fx * sx, fy: self.fy * sy, cx: self.cx * sx, cy: self.cy * sy, width, height }
    }

    /// The pixel a camera-frame point projects to, if it is in front of the
    /// camera.
    #[must_use]
    pub fn project(&self, p: [f32; 3]) -> Option<[f32; 2]> {
        let [x, y, z] = p;
        (z > 1e-6).then(|| [self.fx * x / z + self.cx, self.fy * y / z + self.cy])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn euler_round_trips_and_composes_x_first() {
        let e = Euler { rx: 0.3, ry: -0.5, rz: 0.6 };
        let back = Euler::from_matrix(&e.to_matrix());
        assert!(close(back.rx, e.rx) && close(back.ry, e.ry) && close(back.rz, e.rz), "{back:?}");
        // A pure rx of 90° takes +y to +z.
        let r = Euler { rx: core::f32::consts::FRAC_PI_2, ry: 0.0, rz: 0.0 }.to_matrix();
        let p = Pose { translation: [0.0; 3], euler: Euler { rx: core::f32::consts::FRAC_PI_2, ..Euler::default() } };
        let q = p.transform([0.0, 1.0, 0.0]);
        assert!(close(q[0], 0.0) && close(q[1], 0.0) && close(q[2], 1.0), "{q:?} {r:?}");
    }

    #[test]
    fn ray_rotation_takes_the_axis_to_the_ray_and_allocentric_round_trips() {
        for t in [[0.3f32, -0.2, 3.0], [-1.0, 0.5, 2.0], [0.0, 0.0, 4.0], [1e-9, 0.0, 1.0], [0.0, 0.0, -2.0]] {
            let q = ray_rotation(t);
            let n = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
            // Q e_z = the third column = t / |t|.
            for (row, &ti) in q.iter().zip(&t) {
                assert!((row[2] - ti / n).abs() < 1e-6, "{q:?} {t:?}");
            }
            let qq = mat_mul(&transpose(&q), &q);
            for (i, row) in qq.iter().enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    assert!((v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-6, "QᵀQ {qq:?}");
                }
            }
            let r = Euler { rx: 0.4, ry: -0.3, rz: 1.1 }.to_matrix();
            let back = egocentric(&allocentric(&r, t), t);
            for (a, b) in back.iter().flatten().zip(r.iter().flatten()) {
                assert!((a - b).abs() < 1e-6);
            }
        }
        // Shortest arc: a ray in the x-z plane rotates about y only.
        let q = ray_rotation([1.0, 0.0, 1.0]);
        assert!(q[1][1] > 0.999_999 && q[0][1].abs() < 1e-7 && q[2][1].abs() < 1e-7, "{q:?}");
        assert_eq!(ray_rotation([f32::NAN, 0.0, 1.0]), RigidPose::IDENTITY.rotation);
        assert_eq!(ray_rotation([f32::INFINITY, 0.0, 1.0]), RigidPose::IDENTITY.rotation);
        assert_eq!(ray_rotation([0.0; 3]), RigidPose::IDENTITY.rotation);
        // Tiny and huge rays, whose squares underflow or overflow, still
        // give a rotation taking the axis to them.
        for t in [[1e-25f32, 1e-25, 1e-30], [3e-39, -1e-39, 2e-39], [1e25, -2e25, 3e20], [3e38, 3e38, 1.0]] {
            let q = ray_rotation(t);
            let qq = mat_mul(&transpose(&q), &q);
            for (i, row) in qq.iter().enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    assert!((v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-6, "{t:?}: QᵀQ {qq:?}");
                }
            }
            let m = t.iter().fold(0.0f32, |m, &v| m.max(v.abs()));
            let n = t.iter().map(|v| f64::from(v / m).powi(2)).sum::<f64>().sqrt();
            for (row, &ti) in q.iter().zip(&t) {
                assert!((f64::from(row[2]) - f64::from(ti / m) / n).abs() < 1e-6, "{q:?} {t:?}");
            }
        }
    }

    #[test]
    fn projection_of_the_optical_axis_is_the_principal_point() {
        let cam = Camera::VIPE_1920.resampled(640, 512);
        let [u, v] = cam.project([0.0, 0.0, 3.0]).unwrap_or([f32::NAN; 2]);
        assert!(close(u, cam.cx) && close(v, cam.cy));
        assert!(cam.project([0.0, 0.0, -1.0]).is_none());
    }
}
