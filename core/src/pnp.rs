//! The pose of a known object from 2D-3D correspondences: EPnP, RANSAC and
//! Gauss–Newton refinement.
//!
//! This is the classical baseline of the implicit-pose family: its network
//! predicts, for each foreground pixel, the model coordinates of the surface
//! seen there; a PnP solver turns those correspondences into `(R, t)`. The
//! learned DP-PnP head does the same in the network and is compared with it.
//!
//! - [`epnp`]: Lepetit, Moreno-Noguer and Fua, "EPnP: An Accurate O(n)
//!   Solution to the PnP Problem" (IJCV 2009). Every point is written in
//!   barycentric coordinates of four control points (the centroid and the
//!   principal axes); the camera-frame control points span the null space
//!   of a 2n×12 system, found from the 12×12 normal matrix's smallest
//!   eigenvectors; the pairwise control-point distances fix the combination
//!   (N = 1, 2, 3 null vectors, each refined by Gauss–Newton), and a 3D-3D
//!   alignment ([`crate::rotation::nearest_rotation`]) gives `(R, t)`. The
//!   solution with the smallest reprojection error wins. Points on a plane
//!   use three control points (the plane's axes), as in the paper.
//! - [`refine`]: Gauss–Newton on the reprojection error in pixels over the
//!   six pose parameters (`R ← exp([ω]×)·R`, `t ← exp([ω]×)·t + τ`), with
//!   step halving whenever a step does not lower the cost.
//! - [`ransac`]: minimal EPnP samples, inliers by reprojection error,
//!   adaptive stopping, then EPnP and refinement on the best consensus set.
//!   Sampling is seeded (PCG), so a run is reproducible on every target.
//!
//! The arithmetic is on [`nalgebra`]'s fixed-size matrices: no heap, every
//! loop bounded by the input length or a configured count (the
//! eigensolvers' too). [`ransac`] is `f32` throughout (its hypotheses, a
//! minimal EPnP each, their inlier counts, the EPnP on the consensus set,
//! the refinement and the reported residual), which the Cortex-M7's
//! single-precision FPU runs in hardware; on noisy data its pose lands
//! within 1e-5 (rad, and of the depth) of ten `f64` Gauss–Newton steps from
//! an `f64` EPnP (a unit test). [`epnp`] and [`refine`] are `f64`
//! throughout.
//! Inputs are validated once at the entry points; degenerate geometry, and
//! an `f32` hypothesis that overflows, are error values, never a panic.

// Every index below is into a fixed-size array or nalgebra matrix (3, 4, 6
// or 12 long) and comes from a constant range over that length, never from
// input; input-sized data is only ever iterated.
#![allow(clippy::indexing_slicing)]

use core::cmp::Ordering;

use nalgebra::{ComplexField, Matrix3, Matrix6, RealField, SMatrix, SVector, SymmetricEigen, Vector3, Vector6};
use rand_core::{Rng, SeedableRng};

use crate::pose::{Camera, RigidPose};
use crate::rotation::nearest_rotation;

/// One 2D-3D correspondence.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Correspondence {
    /// The point in the object's frame (metres).
    pub object: [f32; 3],
    /// Where it is seen in the image (pixels, the [`Camera`]'s convention).
    pub pixel: [f32; 2],
}

/// Why no pose was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum PnpError {
    /// Fewer than [`MIN_POINTS`] correspondences (or inliers).
    TooFewPoints,
    /// A coordinate or a camera parameter is NaN or infinite, or a focal
    /// length is not positive.
    NonFinite,
    /// The object points are all equal or on one line, the solve was
    /// singular, or its pose does not fit `f32`.
    Degenerate,
    /// No RANSAC sample gathered [`MIN_POINTS`] inliers.
    NoConsensus,
    /// The inlier buffer's length differs from the number of points.
    BufferLength,
    /// A [`RansacConfig`] field is out of range.
    BadConfig,
}

impl core::fmt::Display for PnpError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::TooFewPoints => "fewer than 5 correspondences",
            Self::NonFinite => "a coordinate or camera parameter is not finite",
            Self::Degenerate => "degenerate point configuration",
            Self::NoConsensus => "no consensus set of 5 or more inliers",
            Self::BufferLength => "inlier buffer length differs from the point count",
            Self::BadConfig => "RANSAC configuration out of range",
        })
    }
}

impl core::error::Error for PnpError {}

/// The fewest correspondences a pose is computed from. Four points off a
/// plane leave a four-dimensional null space, which the N ≤ 3 cases solved
/// here do not cover; five leave at most two.
pub const MIN_POINTS: usize = 5;
/// The largest RANSAC sample.
pub const MAX_SAMPLE: usize = 8;

type Vec12<T> = SVector<T, 12>;
type Mat12<T> = SMatrix<T, 12, 12>;

/// The two precisions the solver runs in: `f32` for [`ransac`], `f64` for
/// [`epnp`] and [`refine`].
trait Real: RealField + Copy {
    /// A `β` Gauss–Newton step shorter than this ends it.
    const TINY_STEP: Self;
    /// A pose refinement step shorter than this ends it.
    const TINY_POSE_STEP: Self;
    fn of(v: f64) -> Self;
    fn of_f32(v: f32) -> Self;
    fn to_f64(self) -> f64;
    fn total_order(&self, other: &Self) -> Ordering;
}

impl Real for f32 {
    const TINY_STEP: Self = 1e-6;
    const TINY_POSE_STEP: Self = 1e-6;
    fn of(v: f64) -> Self {
        v as f32
    }
    fn of_f32(v: f32) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    fn total_order(&self, other: &Self) -> Ordering {
        self.total_cmp(other)
    }
}

impl Real for f64 {
    const TINY_STEP: Self = 1e-12;
    const TINY_POSE_STEP: Self = 1e-10;
    fn of(v: f64) -> Self {
        v
    }
    fn of_f32(v: f32) -> Self {
        f64::from(v)
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn total_order(&self, other: &Self) -> Ordering {
        self.total_cmp(other)
    }
}

/// Most implicit-QR steps of one symmetric eigendecomposition (12×12 or
/// 3×3 here): a bound only on a matrix that would never converge.
const MAX_EIGEN_STEPS: usize = 1_000;

/// The symmetric eigendecomposition of `m`, `None` where an entry is not
/// finite or the steps run out (nalgebra's `new` loops unbounded and
/// unwraps).
fn eigen<const N: usize, T: Real>(m: SMatrix<T, N, N>) -> Option<SymmetricEigen<T, nalgebra::Const<N>>>
where
    nalgebra::Const<N>: nalgebra::DimSub<nalgebra::U1>,
    nalgebra::DefaultAllocator:
        nalgebra::allocator::Allocator<<nalgebra::Const<N> as nalgebra::DimSub<nalgebra::U1>>::Output>,
{
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    SymmetricEigen::try_new(m, T::default_epsilon(), MAX_EIGEN_STEPS)
}

/// A camera in the solver's precision.
#[derive(Clone, Copy)]
struct Intrinsics<T> {
    fx: T,
    fy: T,
    cx: T,
    cy: T,
}

impl<T: Real> Intrinsics<T> {
    fn new(c: &Camera) -> Result<Self, PnpError> {
        let k = [c.fx, c.fy, c.cx, c.cy];
        if !k.iter().all(|v| v.is_finite()) || c.fx <= 0.0 || c.fy <= 0.0 {
            return Err(PnpError::NonFinite);
        }
        Ok(Self { fx: T::of_f32(c.fx), fy: T::of_f32(c.fy), cx: T::of_f32(c.cx), cy: T::of_f32(c.cy) })
    }

    /// Squared pixel distance between the projection of camera-frame `x`
    /// and `pixel`; `None` behind the camera.
    fn squared_error(&self, x: &Vector3<T>, pixel: [T; 2]) -> Option<T> {
        if x.z <= T::of(1e-9) {
            return None;
        }
        let du = self.fx * x.x / x.z + self.cx - pixel[0];
        let dv = self.fy * x.y / x.z + self.cy - pixel[1];
        Some(du * du + dv * dv)
    }
}

/// A correspondence in the solver's precision.
#[derive(Clone, Copy)]
struct Point<T> {
    object: Vector3<T>,
    pixel: [T; 2],
}

fn point<T: Real>(c: &Correspondence) -> Point<T> {
    let [x, y, z] = c.object.map(T::of_f32);
    Point { object: Vector3::new(x, y, z), pixel: c.pixel.map(T::of_f32) }
}

fn check(points: &[Correspondence]) -> Result<(), PnpError> {
    if points.len() < MIN_POINTS {
        return Err(PnpError::TooFewPoints);
    }
    let finite = points.iter().all(|c| c.object.iter().chain(&c.pixel).all(|v| v.is_finite()));
    if finite { Ok(()) } else { Err(PnpError::NonFinite) }
}

/// A pose in the solver's precision.
#[derive(Clone, Copy)]
struct Transform<T> {
    r: Matrix3<T>,
    t: Vector3<T>,
}

impl<T: Real> Transform<T> {
    fn apply(&self, p: &Vector3<T>) -> Vector3<T> {
        self.r * p + self.t
    }

    /// Sum of squared pixel errors and the number of points in front of
    /// the camera.
    fn cost<I: Iterator<Item = Point<T>>>(&self, k: &Intrinsics<T>, points: I) -> (T, usize) {
        points.fold((T::zero(), 0), |(sum, n), p| match k.squared_error(&self.apply(&p.object), p.pixel) {
            Some(e) => (sum + e, n + 1),
            None => (sum, n),
        })
    }

    fn cast<U: Real>(self) -> Transform<U> {
        let to = |v: T| U::of(v.to_f64());
        Transform { r: self.r.map(to), t: self.t.map(to) }
    }
}

impl Transform<f64> {
    /// The pose in `f32`; [`PnpError::Degenerate`] if it does not fit
    /// (a far-off solve overflows `f32` where `f64` held it).
    fn to_pose(self) -> Result<RigidPose, PnpError> {
        let r = self.r.map(|v| v as f32).transpose().data.0;
        let pose = RigidPose { rotation: r, translation: [self.t.x as f32, self.t.y as f32, self.t.z as f32] };
        if pose.rotation.iter().flatten().chain(&pose.translation).all(|v| v.is_finite()) {
            Ok(pose)
        } else {
            Err(PnpError::Degenerate)
        }
    }

    fn from_pose(p: &RigidPose) -> Self {
        let [[a, b, c], [d, e, f], [g, h, i]] = p.rotation.map(|row| row.map(f64::from));
        let [x, y, z] = p.translation.map(f64::from);
        Self { r: Matrix3::new(a, b, c, d, e, f, g, h, i), t: Vector3::new(x, y, z) }
    }
}

/// The control points of a point set and each point's barycentric
/// coordinates in them.
struct ControlPoints<T> {
    /// Centroid, then the principal axes scaled to the spread.
    c: [Vector3<T>; 4],
    /// Unit axes and their scales (the barycentric solve).
    axes: [Vector3<T>; 3],
    scales: [T; 3],
    /// Three control points (the points lie on a plane) or four.
    planar: bool,
}

impl<T: Real> ControlPoints<T> {
    fn new<I: Iterator<Item = Point<T>> + Clone>(points: I) -> Result<Self, PnpError> {
        let (sum, n) = points.clone().fold((Vector3::zeros(), 0usize), |(s, n), p| (s + p.object, n + 1));
        if n < MIN_POINTS {
            return Err(PnpError::TooFewPoints);
        }
        let count = T::of(n as f64);
        let centroid = sum / count;
        let cov = points.fold(Matrix3::zeros(), |a: Matrix3<T>, p| {
            let d = p.object - centroid;
            a + d * d.transpose()
        });
        // Not finite only where f32 overflows on huge coordinates.
        let eig = eigen(cov / count).ok_or(PnpError::Degenerate)?;
        // Axes by decreasing spread.
        let mut order = [0usize, 1, 2];
        order.sort_unstable_by(|&a, &b| eig.eigenvalues[b].total_order(&eig.eigenvalues[a]));
        let spread = order.map(|i| eig.eigenvalues[i].max(T::zero()).sqrt());
        let axes = order.map(|i| eig.eigenvectors.column(i).into_owned());
        // Equal points or a line: no pose. A plane: three control points.
        if spread[0] <= T::zero() || spread[1] <= T::of(1e-6) * spread[0] {
            return Err(PnpError::Degenerate);
        }
        let planar = spread[2] <= T::of(1e-4) * spread[0];
        let scales = [spread[0], spread[1], if planar { spread[0] } else { spread[2] }];
        let c =
            [centroid, centroid + axes[0] * scales[0], centroid + axes[1] * scales[1], centroid + axes[2] * scales[2]];
        Ok(Self { c, axes, scales, planar })
    }

    /// Barycentric coordinates of `p` (the fourth is 0 when planar).
    fn alphas(&self, p: &Vector3<T>) -> [T; 4] {
        let d = p - self.c[0];
        let a = [0, 1, 2].map(|k| self.axes[k].dot(&d) / self.scales[k]);
        let a3 = if self.planar { T::zero() } else { a[2] };
        [T::one() - a[0] - a[1] - a3, a[0], a[1], a3]
    }

    /// The control-point pairs whose distances constrain the solution.
    fn pairs(&self) -> &'static [(usize, usize)] {
        if self.planar { &[(0, 1), (0, 2), (1, 2)] } else { &[(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)] }
    }
}

fn segment<T: Real>(v: &Vec12<T>, j: usize) -> Vector3<T> {
    Vector3::new(v[3 * j], v[3 * j + 1], v[3 * j + 2])
}

/// Gauss–Newton on the null-space coefficients `β` (N ≤ 3) so that the
/// camera-frame control points keep the object's pairwise distances.
fn refine_betas<T: Real>(cp: &ControlPoints<T>, null: &[Vec12<T>; 3], n: usize, beta: &mut [T; 3]) {
    for _ in 0..10 {
        let (mut jtj, mut jtr) = (Matrix3::<T>::zeros(), Vector3::<T>::zeros());
        for &(a, b) in cp.pairs() {
            let dv: [Vector3<T>; 3] = [0, 1, 2].map(|k| segment(&null[k], a) - segment(&null[k], b));
            let sum: Vector3<T> = (0..n).fold(Vector3::zeros(), |s, k| s + dv[k] * beta[k]);
            let rho = (cp.c[a] - cp.c[b]).norm_squared();
            let r = sum.norm_squared() - rho;
            let j = Vector3::from_fn(|k, _| if k < n { T::of(2.0) * sum.dot(&dv[k]) } else { T::zero() });
            jtj += j * j.transpose();
            jtr += j * r;
        }
        for k in n..3 {
            jtj[(k, k)] = T::one();
        }
        let Some(step) = jtj.lu().solve(&-jtr) else { return };
        for (b, s) in beta.iter_mut().zip(step.iter()) {
            *b += *s;
        }
        if step.norm() < T::TINY_STEP {
            return;
        }
    }
}

/// Least squares for the products `β_k β_l` of the linearised distance
/// equations, then `β` from them (the paper's N = 1, 2, 3 cases).
fn initial_betas<T: Real>(cp: &ControlPoints<T>, null: &[Vec12<T>; 3], n: usize) -> [T; 3] {
    let pairs = cp.pairs();
    let zero = T::zero();
    if n == 1 {
        let (mut num, mut den) = (zero, zero);
        for &(a, b) in pairs {
            let dv = (segment(&null[0], a) - segment(&null[0], b)).norm();
            num += dv * (cp.c[a] - cp.c[b]).norm();
            den += dv * dv;
        }
        return [if den > zero { num / den } else { zero }, zero, zero];
    }
    // Unknowns: β11, β12, β22 (N = 2) or β11, β12, β13, β22, β23, β33.
    let products: &[(usize, usize)] =
        if n == 2 { &[(0, 0), (0, 1), (1, 1)] } else { &[(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)] };
    let (mut ltl, mut ltr) = (Matrix6::<T>::zeros(), Vector6::<T>::zeros());
    for &(a, b) in pairs {
        let dv: [Vector3<T>; 3] = [0, 1, 2].map(|k| segment(&null[k], a) - segment(&null[k], b));
        let row = Vector6::from_fn(|i, _| match products.get(i) {
            Some(&(k, l)) if k == l => dv[k].norm_squared(),
            Some(&(k, l)) => T::of(2.0) * dv[k].dot(&dv[l]),
            None => zero,
        });
        ltl += row * row.transpose();
        ltr += row * (cp.c[a] - cp.c[b]).norm_squared();
    }
    for i in products.len()..6 {
        ltl[(i, i)] = T::one();
    }
    // Too few distance equations for the unknowns (three control points,
    // N = 3) leave the solve singular; the caller then skips this N.
    let Some(x) = ltl.lu().solve(&ltr) else { return [zero; 3] };
    let root = |v: T| ComplexField::abs(v).sqrt();
    let sign = |v: T| if v < zero { -T::one() } else { T::one() };
    if n == 2 {
        [root(x[0]), sign(x[1]) * root(x[2]), zero]
    } else {
        [root(x[0]), sign(x[1]) * root(x[3]), sign(x[2]) * root(x[5])]
    }
}

/// `(R, t)` aligning the object points to their camera-frame positions.
fn align<T: Real, I: Iterator<Item = Point<T>> + Clone>(
    cp: &ControlPoints<T>,
    camera_cp: &[Vector3<T>; 4],
    points: I,
) -> Option<Transform<T>> {
    let camera_point = |p: &Point<T>| {
        let a = cp.alphas(&p.object);
        camera_cp.iter().zip(a).fold(Vector3::zeros(), |s: Vector3<T>, (c, a)| s + c * a)
    };
    let (mut so, mut sc, mut n) = (Vector3::zeros(), Vector3::zeros(), 0usize);
    for p in points.clone() {
        so += p.object;
        sc += camera_point(&p);
        n += 1;
    }
    let count = T::of(n as f64);
    let (mo, mc) = (so / count, sc / count);
    let k = points.fold(Matrix3::zeros(), |k: Matrix3<T>, p| k + (camera_point(&p) - mc) * (p.object - mo).transpose());
    let r = nearest_rotation(&k).ok()?;
    Some(Transform { r, t: mc - r * mo })
}

fn epnp_points<T: Real, I: Iterator<Item = Point<T>> + Clone>(
    k: &Intrinsics<T>,
    points: I,
) -> Result<Transform<T>, PnpError> {
    let cp = ControlPoints::new(points.clone())?;
    let mut mtm = Mat12::<T>::zeros();
    for p in points.clone() {
        let (x, y) = ((p.pixel[0] - k.cx) / k.fx, (p.pixel[1] - k.cy) / k.fy);
        let a = cp.alphas(&p.object);
        let (mut r1, mut r2) = (Vec12::<T>::zeros(), Vec12::<T>::zeros());
        for (j, &aj) in a.iter().enumerate() {
            r1[3 * j] = aj;
            r1[3 * j + 2] = -aj * x;
            r2[3 * j + 1] = aj;
            r2[3 * j + 2] = -aj * y;
        }
        mtm += r1 * r1.transpose() + r2 * r2.transpose();
    }
    if cp.planar {
        // The unused fourth control point: push its directions out of the
        // null space.
        let big = mtm.trace().max(T::one());
        for i in 9..12 {
            mtm[(i, i)] += big;
        }
    }
    let eig = eigen(mtm).ok_or(PnpError::Degenerate)?;
    let mut order = [0usize; 12];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i;
    }
    order.sort_unstable_by(|&a, &b| eig.eigenvalues[a].total_order(&eig.eigenvalues[b]));
    let null: [Vec12<T>; 3] = [0, 1, 2].map(|i| eig.eigenvectors.column(order[i]).into_owned());
    let max_n = if cp.planar { 2 } else { 3 };
    let total = points.clone().count();
    let mut best: Option<(T, Transform<T>)> = None;
    for n in 1..=max_n {
        let mut beta = initial_betas(&cp, &null, n);
        refine_betas(&cp, &null, n, &mut beta);
        let mut camera_cp: [Vector3<T>; 4] =
            [0, 1, 2, 3].map(|j| (0..n).fold(Vector3::zeros(), |s, i| s + segment(&null[i], j) * beta[i]));
        // The null space has no sign: put the points in front.
        if camera_cp[0].z < T::zero() {
            camera_cp = camera_cp.map(|c| -c);
        }
        let Some(t) = align(&cp, &camera_cp, points.clone()) else { continue };
        let (cost, seen) = t.cost(k, points.clone());
        if !cost.is_finite() || seen == 0 {
            continue;
        }
        let cost = cost + T::of(1e12) * T::of((total - seen) as f64);
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            best = Some((cost, t));
        }
    }
    best.map(|(_, t)| t).ok_or(PnpError::Degenerate)
}

/// EPnP on every correspondence (see the [module docs](self)).
///
/// # Errors
/// [`PnpError::TooFewPoints`], [`PnpError::NonFinite`] (points or camera),
/// [`PnpError::Degenerate`] (equal or collinear object points, no
/// solution in front of the camera, or one that overflows `f32`).
pub fn epnp(points: &[Correspondence], camera: &Camera) -> Result<RigidPose, PnpError> {
    check(points)?;
    let k = Intrinsics::<f64>::new(camera)?;
    epnp_points(&k, points.iter().map(point))?.to_pose()
}

/// Gauss–Newton refinement of a pose over `points`: at most `iterations`
/// steps, stopping when a step changes the pose by less than
/// [`Real::TINY_POSE_STEP`].
fn refine_points<T: Real, I: Iterator<Item = Point<T>> + Clone>(
    k: &Intrinsics<T>,
    points: I,
    start: Transform<T>,
    iterations: u32,
) -> Transform<T> {
    let mut pose = start;
    let mut cost = pose.cost(k, points.clone()).0;
    let zero = T::zero();
    for _ in 0..iterations {
        let (mut jtj, mut jtr) = (Matrix6::<T>::zeros(), Vector6::<T>::zeros());
        for p in points.clone() {
            let x = pose.apply(&p.object);
            if x.z <= T::of(1e-9) {
                continue;
            }
            let (iz, iz2) = (T::one() / x.z, T::one() / (x.z * x.z));
            let ru = k.fx * x.x * iz + k.cx - p.pixel[0];
            let rv = k.fy * x.y * iz + k.cy - p.pixel[1];
            // d(u, v)/dX, and dX/d(ω, τ) = [−[X]×, I].
            let du = Vector3::new(k.fx * iz, zero, -k.fx * x.x * iz2);
            let dv = Vector3::new(zero, k.fy * iz, -k.fy * x.y * iz2);
            // Each row: (X × d, d) for the pixel's gradient d.
            let row = |d: Vector3<T>| {
                let c = x.cross(&d);
                Vector6::new(c.x, c.y, c.z, d.x, d.y, d.z)
            };
            let (ju, jv) = (row(du), row(dv));
            jtj += ju * ju.transpose() + jv * jv.transpose();
            jtr += ju * ru + jv * rv;
        }
        let Some(step) = jtj.cholesky().map(|c| c.solve(&-jtr)) else { break };
        // Halve the step until it lowers the cost.
        let mut scale = T::one();
        let mut moved = false;
        for _ in 0..8 {
            let s = step * scale;
            let w = nalgebra::Rotation3::new(Vector3::new(s[0], s[1], s[2])).into_inner();
            let candidate = Transform { r: w * pose.r, t: w * pose.t + Vector3::new(s[3], s[4], s[5]) };
            let c = candidate.cost(k, points.clone()).0;
            if c < cost {
                (pose, cost, moved) = (candidate, c, true);
                break;
            }
            scale *= T::of(0.5);
        }
        if !moved || (step * scale).norm() < T::TINY_POSE_STEP {
            break;
        }
    }
    // Keep the rotation orthonormal after many small updates.
    if let Ok(r) = nearest_rotation(&pose.r) {
        pose.r = r;
    }
    pose
}

/// Gauss–Newton refinement of `start` on the reprojection error of every
/// correspondence, at most `iterations` steps. Returns the refined pose and
/// its root-mean-square reprojection error in pixels.
///
/// # Errors
/// [`PnpError::TooFewPoints`], [`PnpError::NonFinite`] (points, camera or
/// the start pose), [`PnpError::Degenerate`] (a refined pose that
/// overflows `f32`).
pub fn refine(
    points: &[Correspondence],
    camera: &Camera,
    start: &RigidPose,
    iterations: u32,
) -> Result<(RigidPose, f32), PnpError> {
    check(points)?;
    let k = Intrinsics::<f64>::new(camera)?;
    if !start.rotation.iter().flatten().chain(&start.translation).all(|v| v.is_finite()) {
        return Err(PnpError::NonFinite);
    }
    let pose = refine_points(&k, points.iter().map(point), Transform::from_pose(start), iterations);
    let (cost, seen) = pose.cost(&k, points.iter().map(point));
    Ok((pose.to_pose()?, libm::sqrt(cost / seen.max(1) as f64) as f32))
}

/// Settings of [`ransac`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct RansacConfig {
    /// Most hypotheses to try.
    pub iterations: u32,
    /// Correspondences per hypothesis, [`MIN_POINTS`] to [`MAX_SAMPLE`].
    pub sample: usize,
    /// A correspondence is an inlier when it reprojects within this many
    /// pixels.
    pub threshold_px: f32,
    /// Stop once the chance of having missed an all-inlier sample is below
    /// `1 − confidence`.
    pub confidence: f32,
    /// Gauss–Newton steps on the final consensus set.
    pub refine_iterations: u32,
    /// Seed of the sampling.
    pub seed: u64,
}

impl RansacConfig {
    /// 200 hypotheses of 5 points, 2 px, 99.9 %, 10 refinement steps.
    pub const DEFAULT: Self =
        Self { iterations: 200, sample: 5, threshold_px: 2.0, confidence: 0.999, refine_iterations: 10, seed: 0x5eed };
}

impl Default for RansacConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// What [`ransac`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PnpSolution {
    /// The refined pose.
    pub pose: RigidPose,
    /// Correspondences within the threshold of it.
    pub inliers: usize,
    /// Root-mean-square reprojection error of the inliers, pixels.
    pub rms_px: f32,
    /// Hypotheses tried.
    pub hypotheses: u32,
}

/// `sample` distinct indices below `n` (Floyd's algorithm: bounded, no
/// rejection loop).
fn sample_indices(rng: &mut rand_pcg::Pcg32, n: usize, sample: usize, out: &mut [usize; MAX_SAMPLE]) {
    for (len, j) in (n - sample..n).enumerate() {
        let r = (rng.next_u64() % (j as u64 + 1)) as usize;
        out[len] = if out[..len].contains(&r) { j } else { r };
    }
}

/// The correspondences `mask` marks, as solver points.
fn marked<'a, T: Real>(points: &'a [Correspondence], mask: &'a [bool]) -> impl Iterator<Item = Point<T>> + Clone + 'a {
    points.iter().zip(mask).filter(|(_, m)| **m).map(|(c, _)| point(c))
}

/// Marks the inliers of `pose` in `mask` and counts them.
fn mark<T: Real>(
    k: &Intrinsics<T>,
    points: &[Correspondence],
    pose: &Transform<T>,
    threshold2: T,
    mask: &mut [bool],
) -> usize {
    let mut count = 0;
    for (c, m) in points.iter().zip(mask.iter_mut()) {
        let p = point(c);
        *m = k.squared_error(&pose.apply(&p.object), p.pixel).is_some_and(|e| e <= threshold2);
        count += usize::from(*m);
    }
    count
}

/// Robust PnP: RANSAC over minimal EPnP samples, then EPnP and
/// Gauss–Newton on the largest consensus set (see the
/// [module docs](self)). `inliers` (one flag per correspondence) receives
/// the final inlier set.
///
/// # Errors
/// [`PnpError::TooFewPoints`], [`PnpError::NonFinite`],
/// [`PnpError::BufferLength`], [`PnpError::BadConfig`] (sample outside
/// 5..=8 or larger than the point count, threshold or confidence out of
/// range), [`PnpError::NoConsensus`], [`PnpError::Degenerate`] (a pose
/// that overflows `f32`).
pub fn ransac(
    points: &[Correspondence],
    camera: &Camera,
    config: &RansacConfig,
    inliers: &mut [bool],
) -> Result<PnpSolution, PnpError> {
    check(points)?;
    let k32 = Intrinsics::<f32>::new(camera)?;
    if inliers.len() != points.len() {
        return Err(PnpError::BufferLength);
    }
    let good = (MIN_POINTS..=MAX_SAMPLE).contains(&config.sample)
        && config.sample <= points.len()
        && config.threshold_px.is_finite()
        && config.threshold_px > 0.0
        && config.confidence > 0.0
        && config.confidence < 1.0;
    if !good {
        return Err(PnpError::BadConfig);
    }
    let threshold2_f32 = config.threshold_px * config.threshold_px;
    let n = points.len();
    let mut rng = rand_pcg::Pcg32::seed_from_u64(config.seed);
    // Hypotheses and their inlier counts in f32 (the bulk of the work).
    let mut best: Option<(usize, Transform<f32>)> = None;
    let mut needed = u64::from(config.iterations);
    let mut tried = 0u32;
    let mut idx = [0usize; MAX_SAMPLE];
    while u64::from(tried) < needed.min(u64::from(config.iterations)) {
        tried += 1;
        sample_indices(&mut rng, n, config.sample, &mut idx);
        let subset = idx.iter().take(config.sample).filter_map(|&i| points.get(i)).map(point);
        let Ok(hypothesis) = epnp_points(&k32, subset) else { continue };
        let count = mark(&k32, points, &hypothesis, threshold2_f32, inliers);
        if best.as_ref().is_none_or(|(c, _)| count > *c) {
            best = Some((count, hypothesis));
            // Adaptive stopping: samples needed for `confidence`.
            let w = count as f64 / n as f64;
            let all_in = libm::pow(w, config.sample as f64);
            needed = if all_in >= 1.0 {
                0
            } else if all_in <= 0.0 {
                u64::MAX
            } else {
                let k = libm::log(1.0 - f64::from(config.confidence)) / libm::log(1.0 - all_in);
                if k.is_finite() { libm::ceil(k).max(1.0) as u64 } else { u64::MAX }
            };
        }
    }
    let Some((_, hypothesis)) = best.filter(|(c, _)| *c >= MIN_POINTS) else {
        return Err(PnpError::NoConsensus);
    };
    mark(&k32, points, &hypothesis, threshold2_f32, inliers);
    let consensus = || marked::<f32>(points, inliers);
    let cost_of = |t: &Transform<f32>| t.cost(&k32, consensus()).0;
    let start = epnp_points(&k32, consensus()).unwrap_or(hypothesis);
    // Start from whichever fits the consensus set better.
    let start = if cost_of(&start) <= cost_of(&hypothesis) { start } else { hypothesis };
    let refined = refine_points(&k32, consensus(), start, config.refine_iterations);
    let count = mark(&k32, points, &refined, threshold2_f32, inliers);
    let (cost, seen) = refined.cost(&k32, marked::<f32>(points, inliers));
    Ok(PnpSolution {
        pose: refined.cast::<f64>().to_pose()?,
        inliers: count,
        rms_px: libm::sqrtf(cost / seen.max(1) as f32),
        hypotheses: tried,
    })
}

/// How far, relative, the depths of [`fuse`]'s two estimates may differ
/// for it to combine them: 10 %, chosen on a selection set held out from
/// training and from the reported evaluations (5, 10, 20 and 30 % tried;
/// 10 to 30 % score within a point of each other).
pub const FUSE_DEPTH_TOLERANCE: f32 = 0.10;

/// A network's pose and PnP's on its dense correspondences, combined as
/// CDPN (Li, Wang and Ji, "CDPN: Coordinates-Based Disentangled Pose
/// Network", ICCV 2019) splits them: the rotation from PnP, which fits
/// every correspondence, and the translation from both, the mean of the
/// network's (which estimates depth well from the box) and PnP's, two
/// estimates with largely separate errors. They are combined only when
/// PnP's depth is within `tolerance` (relative) of the network's: a map
/// whose scale is badly off (a network hedging towards the object's mean
/// shrinks it, and PnP then puts the object too near) gives no usable
/// rotation either, and the network's pose is kept. So is it without a
/// PnP pose, or when either depth is not a positive finite number.
#[must_use]
pub fn fuse(network: &RigidPose, pnp: Option<&RigidPose>, tolerance: f32) -> RigidPose {
    let Some(pnp) = pnp else { return *network };
    let (zn, zp) = (network.translation[2], pnp.translation[2]);
    let positive = |z: f32| z.is_finite() && z > 0.0;
    if positive(zn) && positive(zp) && (zp / zn - 1.0).abs() <= tolerance {
        // Halved first, so two finite translations give a finite mean.
        let (a, b) = (network.translation, pnp.translation);
        RigidPose { rotation: pnp.rotation, translation: [0, 1, 2].map(|k| 0.5 * a[k] + 0.5 * b[k]) }
    } else {
        *network
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use std::vec;
    use std::vec::Vec;

    use super::*;
    use crate::pose::Euler;
    use crate::rotation::angle_between;
    use proptest::prelude::*;

    const CAMERA: Camera = Camera { fx: 600.0, fy: 600.0, cx: 320.0, cy: 256.0, width: 640, height: 512 };

    fn truth(rx: f32, ry: f32, rz: f32, t: [f32; 3]) -> RigidPose {
        RigidPose { rotation: Euler { rx, ry, rz }.to_matrix(), translation: t }
    }

    /// Object points seen by `pose`, projected exactly, with `noise(i)`
    /// added to each pixel.
    fn project(objects: &[[f32; 3]], pose: &RigidPose, noise: impl Fn(usize) -> [f32; 2]) -> Vec<Correspondence> {
        objects
            .iter()
            .enumerate()
            .map(|(i, &o)| {
                let px = CAMERA.project(pose.transform(o)).unwrap();
                let e = noise(i);
                Correspondence { object: o, pixel: [px[0] + e[0], px[1] + e[1]] }
            })
            .collect()
    }

    /// A deterministic spread of points in a box (or on its z = 0 face).
    fn cloud(n: usize, planar: bool, seed: u64) -> Vec<[f32; 3]> {
        let mut rng = rand_pcg::Pcg32::seed_from_u64(seed);
        let mut u = move || (rng.next_u32() as f32 / u32::MAX as f32) - 0.5;
        (0..n).map(|_| [u() * 1.2, u() * 0.8, if planar { 0.0 } else { u() * 0.6 }]).collect()
    }

    fn position_error(a: &RigidPose, b: &RigidPose) -> f32 {
        a.translation.iter().zip(&b.translation).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt()
    }

    fn pose_strategy() -> impl Strategy<Value = RigidPose> {
        (-3.1f32..3.1, -1.4f32..1.4, -3.1f32..3.1, -0.8f32..0.8, -0.5f32..0.5, 2.0f32..6.0)
            .prop_map(|(rx, ry, rz, x, y, z)| truth(rx, ry, rz, [x, y, z]))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        #[test]
        fn exact_correspondences_give_the_pose(pose in pose_strategy(), n in 5usize..60, seed in 0u64..1000, planar in any::<bool>()) {
            let pts = project(&cloud(n, planar, seed), &pose, |_| [0.0; 2]);
            let est = epnp(&pts, &CAMERA).unwrap();
            let (refined, rms) = refine(&pts, &CAMERA, &est, 10).unwrap();
            prop_assert!(angle_between(&refined.rotation, &pose.rotation) < 1e-3, "{:?}", refined);
            prop_assert!(position_error(&refined, &pose) < 1e-3 * pose.translation[2], "{:?}", refined);
            prop_assert!(rms < 1e-2, "rms {rms}");
        }
    }

    #[test]
    fn a_pose_beyond_f32_is_an_error_not_infinity() {
        // Points 1e37 m across seen from 1e40 m: the f64 solve is fine, its
        // translation does not fit f32 (the implicit fuzz target's find).
        let pts: Vec<Correspondence> = cloud(12, false, 3)
            .iter()
            .map(|o| {
                let big = o.map(|v| f64::from(v) * 1e37);
                let z = big[2] + 1e40;
                let px = [
                    CAMERA.fx as f64 * big[0] / z + CAMERA.cx as f64,
                    CAMERA.fy as f64 * big[1] / z + CAMERA.cy as f64,
                ];
                Correspondence { object: big.map(|v| v as f32), pixel: px.map(|v| v as f32) }
            })
            .collect();
        assert_eq!(epnp(&pts, &CAMERA), Err(PnpError::Degenerate));
        let mut inliers = vec![false; pts.len()];
        let config = RansacConfig { threshold_px: 1e3, ..RansacConfig::DEFAULT };
        assert!(matches!(
            ransac(&pts, &CAMERA, &config, &mut inliers),
            Err(PnpError::Degenerate | PnpError::NoConsensus)
        ));
        let start = truth(0.0, 0.0, 0.0, [0.0, 0.0, 3e38]);
        if let Ok((pose, _)) = refine(&pts, &CAMERA, &start, 10) {
            assert!(pose.translation.iter().all(|v| v.is_finite()), "{pose:?}");
        }
    }

    /// Largest reprojection error (pixels) of `pts` under an `f32` or
    /// `f64` EPnP on the first `sample` of them, `None` if it found none.
    fn hypothesis_error<T: Real>(pts: &[Correspondence], sample: usize) -> Option<f64> {
        let k = Intrinsics::<T>::new(&CAMERA).unwrap();
        let pose = epnp_points(&k, pts[..sample].iter().map(point::<T>)).ok()?.cast::<f64>();
        let k64 = Intrinsics::<f64>::new(&CAMERA).unwrap();
        pts.iter()
            .map(point::<f64>)
            .try_fold(0.0f64, |worst, p| Some(worst.max(k64.squared_error(&pose.apply(&p.object), p.pixel)?.sqrt())))
    }

    #[test]
    fn f32_hypotheses_reproject_within_ransac_thresholds() {
        // RANSAC's minimal samples (5 to 8 points, a third of them planar)
        // on exact data. Where the f64 hypothesis is exact, the f32 one
        // must reproject every point of the object, not only its sample's,
        // well inside RANSAC's default 2 px (measured: median 0.011 px,
        // 95th percentile 0.16 px, worst 1.0 px over these 300).
        let mut rng = rand_pcg::Pcg32::seed_from_u64(11);
        let mut u = move || rng.next_u32() as f32 / u32::MAX as f32;
        let mut errors = Vec::new();
        for case in 0..300u64 {
            let pose =
                truth(u() * 6.2 - 3.1, u() * 2.8 - 1.4, u() * 6.2 - 3.1, [u() - 0.5, u() - 0.5, 2.0 + 4.0 * u()]);
            let pts = project(&cloud(60, case % 3 == 0, case), &pose, |_| [0.0; 2]);
            let sample = 5 + (case % 4) as usize;
            let Some(e64) = hypothesis_error::<f64>(&pts, sample) else { continue };
            if e64 > 0.01 {
                continue;
            }
            let e32 = hypothesis_error::<f32>(&pts, sample);
            assert!(e32.is_some_and(|e| e < 1.5), "case {case}: f32 {e32:?} px where f64 {e64} px");
            errors.push(e32.unwrap_or(f64::INFINITY));
        }
        assert!(errors.len() >= 250, "only {} of 300 samples exact in f64", errors.len());
        errors.sort_unstable_by(f64::total_cmp);
        let at = |q: f64| errors[((errors.len() - 1) as f64 * q) as usize];
        assert!(at(0.5) < 0.05 && at(0.95) < 0.5, "median {} px, 95th percentile {} px", at(0.5), at(0.95));
    }

    #[test]
    fn epnp_alone_is_exact_on_exact_data() {
        for (planar, seed) in [(false, 1), (true, 2)] {
            let pose = truth(0.4, -0.3, 2.0, [0.2, -0.1, 3.5]);
            let pts = project(&cloud(50, planar, seed), &pose, |_| [0.0; 2]);
            let est = epnp(&pts, &CAMERA).unwrap();
            assert!(angle_between(&est.rotation, &pose.rotation) < 1e-4, "planar {planar}: {est:?}");
            assert!(position_error(&est, &pose) < 1e-4, "planar {planar}: {est:?}");
        }
    }

    #[test]
    fn refinement_lowers_the_error_under_pixel_noise() {
        let pose = truth(-0.5, 0.6, 0.2, [-0.3, 0.2, 4.0]);
        let mut rng = rand_pcg::Pcg32::seed_from_u64(9);
        let noise: Vec<[f32; 2]> =
            (0..200).map(|_| [0, 1].map(|_| (rng.next_u32() as f32 / u32::MAX as f32 - 0.5) * 2.0)).collect();
        let pts = project(&cloud(200, false, 3), &pose, |i| noise[i]);
        let est = epnp(&pts, &CAMERA).unwrap();
        let (_, rms_epnp) = refine(&pts, &CAMERA, &est, 0).unwrap();
        let (refined, rms) = refine(&pts, &CAMERA, &est, 20).unwrap();
        assert!(rms <= rms_epnp, "{rms} > {rms_epnp}");
        // ±1 px uniform noise: rms ≈ 0.82 px at the optimum.
        assert!(rms < 0.9, "{rms}");
        assert!(angle_between(&refined.rotation, &pose.rotation) < 0.3f32.to_radians());
        assert!(position_error(&refined, &pose) < 0.01 * 4.0);
    }

    #[test]
    fn ransac_reaches_the_f64_optimum() {
        // Pixel noise, every point within the threshold: RANSAC's consensus
        // is every point, and its f32 solve and refinement must land where
        // ten f64 steps from f64 EPnP land.
        let pose = truth(0.35, -0.25, 0.6, [0.15, -0.1, 3.5]);
        let mut rng = rand_pcg::Pcg32::seed_from_u64(21);
        let noise: Vec<[f32; 2]> =
            (0..150).map(|_| [0, 1].map(|_| (rng.next_u32() as f32 / u32::MAX as f32 - 0.5) * 1.5)).collect();
        let pts = project(&cloud(150, false, 12), &pose, |i| noise[i]);
        let config = RansacConfig { threshold_px: 5.0, ..RansacConfig::DEFAULT };
        let mut mask = vec![false; pts.len()];
        let sol = ransac(&pts, &CAMERA, &config, &mut mask).unwrap();
        assert_eq!(sol.inliers, pts.len());
        let (best, rms) = refine(&pts, &CAMERA, &epnp(&pts, &CAMERA).unwrap(), 10).unwrap();
        assert!(angle_between(&sol.pose.rotation, &best.rotation) < 1e-5, "{sol:?} vs {best:?}");
        assert!(position_error(&sol.pose, &best) < 1e-5 * pose.translation[2], "{sol:?} vs {best:?}");
        assert!((sol.rms_px - rms).abs() < 1e-4, "{} vs {rms}", sol.rms_px);
    }

    #[test]
    fn refinement_converges_from_a_perturbed_start() {
        let pose = truth(0.2, -0.4, 1.0, [0.3, -0.2, 3.0]);
        let pts = project(&cloud(80, false, 8), &pose, |_| [0.0; 2]);
        let off = truth(0.2 + 0.05, -0.4 - 0.04, 1.0 + 0.03, [0.36, -0.15, 3.2]);
        let (_, rms_start) = refine(&pts, &CAMERA, &off, 0).unwrap();
        let (refined, rms) = refine(&pts, &CAMERA, &off, 15).unwrap();
        assert!(rms_start > 5.0, "{rms_start}");
        assert!(rms < 1e-2, "{rms}");
        assert!(angle_between(&refined.rotation, &pose.rotation) < 1e-4);
        assert!(position_error(&refined, &pose) < 1e-4);
    }

    #[test]
    fn ransac_ignores_outliers() {
        let pose = truth(0.3, 0.2, -1.0, [0.1, 0.05, 3.0]);
        let objects = cloud(300, false, 4);
        let mut rng = rand_pcg::Pcg32::seed_from_u64(5);
        let outlier: Vec<bool> = (0..300).map(|_| rng.next_u32() % 10 < 4).collect();
        let junk: Vec<[f32; 2]> =
            (0..300).map(|_| [(rng.next_u32() % 640) as f32, (rng.next_u32() % 512) as f32]).collect();
        let mut pts = project(&objects, &pose, |_| [0.0; 2]);
        for (p, (&o, j)) in pts.iter_mut().zip(outlier.iter().zip(&junk)) {
            if o {
                p.pixel = *j;
            }
        }
        // Plain EPnP on everything is wrong; RANSAC is not.
        let naive = epnp(&pts, &CAMERA).unwrap();
        assert!(angle_between(&naive.rotation, &pose.rotation) > 0.02 || position_error(&naive, &pose) > 0.03);
        let mut mask = vec![false; pts.len()];
        let sol = ransac(&pts, &CAMERA, &RansacConfig::DEFAULT, &mut mask).unwrap();
        assert!(angle_between(&sol.pose.rotation, &pose.rotation) < 1e-3, "{sol:?}");
        assert!(position_error(&sol.pose, &pose) < 3e-3, "{sol:?}");
        let true_inliers = outlier.iter().filter(|o| !**o).count();
        // Every true inlier is kept; a junk pixel lands within 2 px of its
        // true projection only by chance.
        assert!(mask.iter().zip(&outlier).all(|(m, o)| *m || *o));
        assert!(sol.inliers >= true_inliers && sol.inliers <= true_inliers + 3, "{} of {true_inliers}", sol.inliers);
        assert!(sol.rms_px < 0.5, "{sol:?}");
        // Same seed, same answer.
        let mut mask2 = vec![false; pts.len()];
        assert_eq!(ransac(&pts, &CAMERA, &RansacConfig::DEFAULT, &mut mask2).unwrap(), sol);
        assert_eq!(mask, mask2);
    }

    #[test]
    fn bad_input_is_an_error_value() {
        let pose = truth(0.0, 0.0, 0.0, [0.0, 0.0, 3.0]);
        let pts = project(&cloud(10, false, 6), &pose, |_| [0.0; 2]);
        assert_eq!(epnp(&pts[..4], &CAMERA), Err(PnpError::TooFewPoints));
        let mut nan = pts.clone();
        nan[4].pixel[1] = f32::NAN;
        assert_eq!(epnp(&nan, &CAMERA), Err(PnpError::NonFinite));
        assert_eq!(epnp(&pts, &Camera { fx: 0.0, ..CAMERA }), Err(PnpError::NonFinite));
        let same: Vec<Correspondence> = (0..6).map(|_| pts[0]).collect();
        assert_eq!(epnp(&same, &CAMERA), Err(PnpError::Degenerate));
        let line: Vec<Correspondence> =
            (0..6).map(|i| Correspondence { object: [i as f32 * 0.1, 0.0, 0.0], pixel: [i as f32, 0.0] }).collect();
        assert_eq!(epnp(&line, &CAMERA), Err(PnpError::Degenerate));
        let mut mask = vec![false; 9];
        assert_eq!(ransac(&pts, &CAMERA, &RansacConfig::DEFAULT, &mut mask), Err(PnpError::BufferLength));
        let mut mask = vec![false; 10];
        for bad in [
            RansacConfig { sample: 4, ..RansacConfig::DEFAULT },
            RansacConfig { sample: 9, ..RansacConfig::DEFAULT },
            RansacConfig { threshold_px: f32::NAN, ..RansacConfig::DEFAULT },
            RansacConfig { confidence: 1.0, ..RansacConfig::DEFAULT },
        ] {
            assert_eq!(ransac(&pts, &CAMERA, &bad, &mut mask), Err(PnpError::BadConfig));
        }
        // Pure junk: no consensus.
        let junk: Vec<Correspondence> = cloud(40, false, 7)
            .iter()
            .enumerate()
            .map(|(i, &o)| Correspondence {
                object: o,
                pixel: [((i * 7919) % 640) as f32, ((i * 104_729) % 512) as f32],
            })
            .collect();
        let mut mask = vec![false; 40];
        let tight = RansacConfig { threshold_px: 0.01, ..RansacConfig::DEFAULT };
        assert_eq!(ransac(&junk, &CAMERA, &tight, &mut mask), Err(PnpError::NoConsensus));
    }

    #[test]
    fn fuse_combines_only_when_the_depths_agree() {
        let network = truth(0.1, -0.2, 0.3, [0.1, -0.05, 3.0]);
        let pnp = truth(0.15, -0.25, 0.2, [0.12, -0.02, 3.2]);
        // 3.2 / 3.0 is 6.7 % deeper: PnP's rotation, the mean translation.
        let combined = fuse(&network, Some(&pnp), 0.10);
        assert_eq!(combined.rotation, pnp.rotation);
        let mean = [0.11, -0.035, 3.1];
        assert!(combined.translation.iter().zip(mean).all(|(t, m)| (t - m).abs() < 1e-6), "{combined:?}");
        assert_eq!(fuse(&network, Some(&pnp), 0.05), network);
        let near = RigidPose { translation: [0.12, -0.02, 2.8], ..pnp };
        assert_eq!(fuse(&network, Some(&near), 0.10).rotation, pnp.rotation);
        assert_eq!(fuse(&network, Some(&near), 0.06), network);
        assert_eq!(fuse(&network, None, 0.10), network);
        for z in [0.0, -3.0, f32::NAN, f32::INFINITY] {
            let odd = RigidPose { translation: [0.0, 0.0, z], ..pnp };
            assert_eq!(fuse(&network, Some(&odd), 0.10), network, "PnP depth {z}");
            let odd_net = RigidPose { translation: [0.0, 0.0, z], ..network };
            // Its own pose back (compared bitwise: NaN is not equal to itself).
            let kept = fuse(&odd_net, Some(&pnp), 0.10);
            assert_eq!(kept.rotation, odd_net.rotation, "network depth {z}");
            assert_eq!(kept.translation.map(f32::to_bits), odd_net.translation.map(f32::to_bits));
        }
    }
}
