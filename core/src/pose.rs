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
    fn projection_of_the_optical_axis_is_the_principal_point() {
        let cam = Camera::VIPE_1920.resampled(640, 512);
        let [u, v] = cam.project([0.0, 0.0, 3.0]).unwrap_or([f32::NAN; 2]);
        assert!(close(u, cam.cx) && close(v, cam.cy));
        assert!(cam.project([0.0, 0.0, -1.0]).is_none());
    }
}
