//! What one pair shows: the target's pose and the lighting, drawn from the
//! pair's own random stream.
//!
//! - **Orientation**: `rx, ry, rz` each uniform on ±35° (the paper's ≈ 70°
//!   ranges), under core's convention `R = Rz·Ry·Rx`.
//! - **Depth** `z`: uniform on 2–4 m.
//! - **`x, y`**: the body origin's image is uniform over the part of the
//!   image where the target's bounding sphere stays wholly in view (the
//!   principal point when there is no such part).
//! - **Sun**: uniform over the cone of half-angle 75° about the direction
//!   back toward the camera (`−z`), so the camera sees the lit side at a
//!   phase angle of 0–75° and the sun is never in the field of view.
//! - **Earth**: uniform over the sphere, filling with an albedo fraction
//!   uniform on 0–0.3 of the sunlight (visible and IR) and its own 237 W/m²
//!   of IR (IR only).
//!
//! **Multi-object scenes** ([`sample_companions`]) keep all of the above for
//! the target and add the other objects from the pair's own `Objects`
//! stream, one after another: each gets a uniformly random orientation
//! (over all of SO(3): debris tumbles), a depth uniform on the same 2–4 m,
//! and an image position for its body origin that is, with probability
//! [`AIMED_SHARE`], within 0.9 × the sum of its and the target's projected
//! bounding radii of the target's image (so that one hides the other), else
//! uniform; at least half its bounding disc stays in the image. A draw is
//! rejected when its bounding sphere comes within [`CLEARANCE_M`] of an
//! object already placed (so no two objects intersect in 3D), and redrawn
//! up to [`PLACEMENT_TRIES`] times; an object that finds no place is left
//! out of the scene.

use orbpose_core::pose::{Camera, Euler, Mat3, Pose};

use super::mesh::normalize;
use super::rng::{PairRng, Purpose};

/// Half-range of each Euler angle, degrees.
pub const EULER_RANGE_DEG: f64 = 35.0;
/// Depth range, metres.
pub const DEPTH_RANGE_M: (f64, f64) = (2.0, 4.0);
/// Largest angle between the sun and the direction back to the camera, degrees.
pub const SUN_CONE_DEG: f64 = 75.0;
/// Largest Earth-albedo fill, as a fraction of the sunlight.
pub const MAX_EARTH_ALBEDO: f64 = 0.3;
/// Share of the other objects of a multi-object scene aimed at the target.
pub const AIMED_SHARE: f64 = 0.6;
/// Least gap between two objects' bounding spheres, metres.
pub const CLEARANCE_M: f64 = 0.02;
/// Draws per object before it is left out of a multi-object scene.
pub const PLACEMENT_TRIES: u32 = 200;

/// Which part of the data set a pair belongs to. Each split draws from
/// streams keyed by its own tag, so for one master seed no test pair is a
/// training pair (their poses are independent draws).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Split {
    /// Training pairs (2,900 by default).
    Train,
    /// Test pairs (730 by default).
    Test,
}

impl Split {
    /// The name used on the command line, in labels and in the manifest.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Test => "test",
        }
    }

    /// The stream tag (distinct per split).
    pub(crate) fn tag(self) -> u64 {
        match self {
            Self::Train => 0x7472_6169_6e00_0001,
            Self::Test => 0x7465_7374_0000_0002,
        }
    }
}

impl std::str::FromStr for Split {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "train" => Ok(Self::Train),
            "test" => Ok(Self::Test),
            _ => Err(format!("unknown split '{s}' (expected train or test)")),
        }
    }
}

/// Identifies one pair: the master seed, the split and the index in it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PairKey {
    /// Master seed.
    pub seed: u64,
    /// Split.
    pub split: Split,
    /// Index within the split (0-based).
    pub index: u64,
}

impl PairKey {
    pub(crate) fn rng(&self, purpose: Purpose) -> PairRng {
        PairRng::new(self.seed, self.split.tag(), self.index, purpose)
    }
}

/// Light from the Earth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EarthFill {
    /// Unit vector toward the Earth, camera frame.
    pub direction: [f64; 3],
    /// Reflected sunlight as a fraction of direct sunlight (0–1).
    pub albedo: f64,
    /// Earth's IR flux on a facet facing it, W/m².
    pub ir_flux: f64,
}

/// Everything that decides one pair's images, apart from the target and the
/// render settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scene {
    /// The pair this scene belongs to (keys its noise and stars).
    pub key: PairKey,
    /// Target pose in the camera frame.
    pub pose: Pose,
    /// Unit vector toward the sun, camera frame.
    pub sun: [f64; 3],
    /// Earth fill, if any.
    pub earth: Option<EarthFill>,
    /// Scale of the light reaching the visible camera from the target
    /// (1; near 0 for BVPE-Dark). The thermal state, and so the IR image,
    /// does not depend on it.
    pub visible_light: f64,
}

/// A uniform unit vector within `half_angle` radians of the unit vector `axis`.
fn uniform_in_cone(rng: &mut PairRng, axis: [f64; 3], half_angle: f64) -> [f64; 3] {
    let cos_max = libm::cos(half_angle);
    let cos_t = 1.0 - rng.uniform() * (1.0 - cos_max);
    let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
    let phi = 2.0 * std::f64::consts::PI * rng.uniform();
    let helper = if axis[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let u = normalize(super::mesh::cross(helper, axis));
    let v = super::mesh::cross(axis, u);
    let (s, c) = (libm::sin(phi), libm::cos(phi));
    normalize([
        axis[0] * cos_t + (u[0] * c + v[0] * s) * sin_t,
        axis[1] * cos_t + (u[1] * c + v[1] * s) * sin_t,
        axis[2] * cos_t + (u[2] * c + v[2] * s) * sin_t,
    ])
}

/// The range of an image coordinate that keeps a disc of `r_px` in view.
fn centre_range(size: f64, r_px: f64, principal: f64) -> (f64, f64) {
    if 2.0 * r_px < size { (r_px, size - r_px) } else { (principal, principal) }
}

/// Draws the scene of pair `key` for a target of bounding radius `radius`
/// (metres) seen by `camera`; `earth` enables the Earth fill.
#[must_use]
pub fn sample_scene(key: PairKey, camera: &Camera, radius: f64, earth: bool) -> Scene {
    let mut rng = key.rng(Purpose::Scene);
    let deg = std::f64::consts::PI / 180.0;
    let mut angle = || (rng.uniform_in(-EULER_RANGE_DEG, EULER_RANGE_DEG) * deg) as f32;
    let euler = Euler { rx: angle(), ry: angle(), rz: angle() };
    let z = rng.uniform_in(DEPTH_RANGE_M.0, DEPTH_RANGE_M.1);
    // Projected radius of the bounding sphere, with 5 % margin (a sphere
    // off the axis projects a little larger).
    let apparent = |f: f64| 1.05 * f * radius / (z * z - radius * radius).max(1e-6).sqrt();
    let (fx, fy, cx, cy) = (f64::from(camera.fx), f64::from(camera.fy), f64::from(camera.cx), f64::from(camera.cy));
    let (u_lo, u_hi) = centre_range(f64::from(camera.width), apparent(fx), cx);
    let (v_lo, v_hi) = centre_range(f64::from(camera.height), apparent(fy), cy);
    let u = rng.uniform_in(u_lo, u_hi);
    let v = rng.uniform_in(v_lo, v_hi);
    let translation = [((u - cx) * z / fx) as f32, ((v - cy) * z / fy) as f32, z as f32];
    let sun = uniform_in_cone(&mut rng, [0.0, 0.0, -1.0], SUN_CONE_DEG * deg);
    let earth_direction = uniform_in_cone(&mut rng, [0.0, 0.0, 1.0], std::f64::consts::PI);
    let albedo = rng.uniform_in(0.0, MAX_EARTH_ALBEDO);
    let earth =
        earth.then_some(EarthFill { direction: earth_direction, albedo, ir_flux: super::thermal::EARTH_IR_FLUX });
    Scene { key, pose: Pose { translation, euler }, sun, earth, visible_light: 1.0 }
}

/// A rotation uniform over SO(3) (Shoemake's unit quaternion), as Euler
/// angles in core's convention.
fn uniform_rotation(rng: &mut PairRng) -> Euler {
    let (u1, u2, u3) = (rng.uniform(), rng.uniform(), rng.uniform());
    let tau = 2.0 * std::f64::consts::PI;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let (x, y, z, w) =
        (a * libm::sin(tau * u2), a * libm::cos(tau * u2), b * libm::sin(tau * u3), b * libm::cos(tau * u3));
    let m = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ];
    let m: Mat3 = m.map(|row| row.map(|v| v as f32));
    Euler::from_matrix(&m)
}

/// Poses of the other objects of pair `key`'s multi-object scene (see the
/// module docs): `radii[k]` is the bounding radius of the `k`-th of them,
/// `target` and `target_radius` the target's pose and radius (from
/// [`sample_scene`]). `None` for an object that found no place.
#[must_use]
pub fn sample_companions(
    key: PairKey,
    camera: &Camera,
    target: &Pose,
    target_radius: f64,
    radii: &[f64],
) -> Vec<Option<Pose>> {
    let mut rng = key.rng(Purpose::Objects);
    let (fx, fy, cx, cy) = (f64::from(camera.fx), f64::from(camera.fy), f64::from(camera.cx), f64::from(camera.cy));
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let centre = target.translation.map(f64::from);
    let target_px = fx * target_radius / centre[2].max(1e-6);
    let target_uv = [fx * centre[0] / centre[2].max(1e-6) + cx, fy * centre[1] / centre[2].max(1e-6) + cy];
    let mut placed: Vec<([f64; 3], f64)> = vec![(centre, target_radius)];
    let mut poses = Vec::with_capacity(radii.len());
    for &radius in radii {
        let mut found = None;
        for _ in 0..PLACEMENT_TRIES {
            let euler = uniform_rotation(&mut rng);
            let z = rng.uniform_in(DEPTH_RANGE_M.0, DEPTH_RANGE_M.1);
            let aimed = rng.uniform() < AIMED_SHARE;
            let (p, q, phi) = (rng.uniform(), rng.uniform(), rng.uniform());
            let r_px = fx * radius / z;
            let (u_lo, u_hi) = centre_range(w, 0.5 * r_px, cx);
            let (v_lo, v_hi) = centre_range(h, 0.5 * r_px, cy);
            let (u, v) = if aimed {
                let reach = 0.9 * (target_px + r_px) * p.sqrt();
                let angle = 2.0 * std::f64::consts::PI * phi;
                (target_uv[0] + reach * libm::cos(angle), target_uv[1] + reach * libm::sin(angle))
            } else {
                (u_lo + (u_hi - u_lo) * p, v_lo + (v_hi - v_lo) * q)
            };
            if !(u_lo..=u_hi).contains(&u) || !(v_lo..=v_hi).contains(&v) {
                continue;
            }
            let t = [(u - cx) * z / fx, (v - cy) * z / fy, z];
            let clear = placed.iter().all(|&(c, r)| {
                let d = [t[0] - c[0], t[1] - c[1], t[2] - c[2]];
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() >= r + radius + CLEARANCE_M
            });
            if clear {
                let translation = t.map(|v| v as f32);
                // Keep the check on the f32 position actually rendered.
                placed.push((translation.map(f64::from), radius + 1e-6));
                found = Some(Pose { translation, euler });
                break;
            }
        }
        poses.push(found);
    }
    poses
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_scenes_stay_in_their_ranges() {
        let camera = Camera::VIPE_1920.resampled(640, 512);
        let mut seen_negative_rx = false;
        for index in 0..500 {
            let key = PairKey { seed: 3, split: Split::Train, index };
            let scene = sample_scene(key, &camera, 0.75, true);
            let e = scene.pose.euler;
            for a in [e.rx, e.ry, e.rz] {
                assert!(f64::from(a).abs() <= EULER_RANGE_DEG.to_radians() + 1e-6);
            }
            seen_negative_rx |= e.rx < -0.5;
            let [x, y, z] = scene.pose.translation.map(f64::from);
            assert!((2.0..=4.0).contains(&z));
            // The body origin projects inside the image, at least 0.75 m of
            // margin (in pixels) from every edge.
            let u = f64::from(camera.fx) * x / z + f64::from(camera.cx);
            let v = f64::from(camera.fy) * y / z + f64::from(camera.cy);
            let r = f64::from(camera.fx) * 0.75 / z;
            assert!(u >= r && u <= 640.0 - r && v >= r && v <= 512.0 - r, "{u} {v} {r}");
            // Sun within 75° of −z.
            assert!(-scene.sun[2] >= SUN_CONE_DEG.to_radians().cos() - 1e-12);
            assert!((scene.sun.iter().map(|c| c * c).sum::<f64>() - 1.0).abs() < 1e-12);
            assert!(scene.earth.is_some_and(|e| (0.0..0.3).contains(&e.albedo)));
        }
        assert!(seen_negative_rx);
    }

    #[test]
    fn companions_are_reproducible_in_view_and_never_intersect() {
        let camera = Camera::VIPE_1920.resampled(640, 512);
        let radii = [0.62, 0.39];
        let mut placed = 0;
        for index in 0..300 {
            let key = PairKey { seed: 5, split: Split::Train, index };
            let scene = sample_scene(key, &camera, 0.76, true);
            let poses = sample_companions(key, &camera, &scene.pose, 0.76, &radii);
            assert_eq!(poses, sample_companions(key, &camera, &scene.pose, 0.76, &radii));
            let mut spheres = vec![(scene.pose.translation.map(f64::from), 0.76)];
            for (pose, &r) in poses.iter().zip(&radii) {
                let Some(pose) = pose else { continue };
                placed += 1;
                let [x, y, z] = pose.translation.map(f64::from);
                assert!((2.0..=4.0).contains(&z));
                let u = f64::from(camera.fx) * x / z + f64::from(camera.cx);
                let v = f64::from(camera.fy) * y / z + f64::from(camera.cy);
                assert!((0.0..=640.0).contains(&u) && (0.0..=512.0).contains(&v), "{u} {v}");
                for &(c, rc) in &spheres {
                    let d = ((x - c[0]).powi(2) + (y - c[1]).powi(2) + (z - c[2]).powi(2)).sqrt();
                    assert!(d >= r + rc + CLEARANCE_M - 1e-6, "pair {index}: spheres {d} m apart");
                }
                spheres.push(([x, y, z], r));
            }
        }
        // Nearly every object finds a place.
        assert!(placed >= 590, "only {placed} of 600 placed");
    }

    #[test]
    fn splits_and_indices_draw_different_scenes() {
        let camera = Camera::VIPE_1920.resampled(640, 512);
        let scene = |split, index| sample_scene(PairKey { seed: 9, split, index }, &camera, 0.75, false).pose;
        assert_eq!(scene(Split::Test, 4), scene(Split::Test, 4));
        assert_ne!(scene(Split::Test, 4), scene(Split::Train, 4));
        assert_ne!(scene(Split::Test, 4), scene(Split::Test, 5));
        assert_eq!("test".parse(), Ok(Split::Test));
        assert!("validation".parse::<Split>().is_err());
    }
}
