//! Model-based pose errors for objects with a known 3D model, as the BOP
//! toolkit defines them (Hinterstoisser et al., ACCV 2012; Hodaň et al.,
//! "BOP: Benchmark for 6D Object Pose Estimation", ECCV 2018,
//! `bop_toolkit_lib/pose_error.py`).
//!
//! With model points `p` (the mesh's vertices), the estimate `(R̂, t̂)` and
//! the truth `(R, t)`, in the same length unit:
//!
//! - **ADD**: `mean_p ‖(R̂p + t̂) − (Rp + t)‖`;
//! - **ADD-S** (for symmetric objects): `mean_p min_q ‖(R̂p + t̂) − (Rq + t)‖`,
//!   each estimated point against its nearest true point;
//! - a pose is **correct** when the error is below `0.1 · d`, `d` the model's
//!   diameter (the largest distance between two of its points); ADD(-S) is
//!   the fraction of correct poses, ADD for asymmetric and ADD-S for
//!   symmetric objects.
//!
//! The nearest-point search is exhaustive (`O(N²)` for `N` points), exact and
//! fast enough for the few thousand vertices of our models.

use orbpose_core::pose::RigidPose;

/// `R·p + t` in `f64`.
fn apply(pose: &RigidPose, p: [f32; 3]) -> [f64; 3] {
    core::array::from_fn(|i| {
        let row = pose.rotation[i];
        (0..3).map(|j| f64::from(row[j]) * f64::from(p[j])).sum::<f64>() + f64::from(pose.translation[i])
    })
}

/// Euclidean distance between two points.
pub(crate) fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    a.iter().zip(&b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// The diameter of a point set: the largest distance between two points (0
/// for fewer than two).
#[must_use]
pub fn diameter(points: &[[f32; 3]]) -> f64 {
    let p: Vec<[f64; 3]> = points.iter().map(|q| q.map(f64::from)).collect();
    let mut d = 0.0f64;
    for (i, a) in p.iter().enumerate() {
        for b in &p[i + 1..] {
            d = d.max(distance(*a, *b));
        }
    }
    d
}

/// ADD: the mean distance between corresponding model points under the two
/// poses. `None` for an empty model.
#[must_use]
pub fn add(points: &[[f32; 3]], estimate: &RigidPose, truth: &RigidPose) -> Option<f64> {
    if points.is_empty() {
        return None;
    }
    let sum: f64 = points.iter().map(|&p| distance(apply(estimate, p), apply(truth, p))).sum();
    Some(sum / points.len() as f64)
}

/// ADD-S: the mean distance from each estimated model point to the nearest
/// true one. `None` for an empty model.
#[must_use]
pub fn add_s(points: &[[f32; 3]], estimate: &RigidPose, truth: &RigidPose) -> Option<f64> {
    if points.is_empty() {
        return None;
    }
    let truth_points: Vec<[f64; 3]> = points.iter().map(|&p| apply(truth, p)).collect();
    let sum: f64 = points
        .iter()
        .map(|&p| {
            let e = apply(estimate, p);
            truth_points.iter().map(|&q| distance(e, q)).fold(f64::INFINITY, f64::min)
        })
        .sum();
    Some(sum / points.len() as f64)
}

/// The BOP correctness threshold, as a fraction of the diameter.
pub const ADD_THRESHOLD: f64 = 0.1;

/// ADD(-S) of one object over a set of poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AddScore {
    /// Poses scored.
    pub poses: usize,
    /// Whether ADD-S (nearest point) was used.
    pub symmetric: bool,
    /// The model's diameter.
    pub diameter: f64,
    /// Mean error over the poses (same unit as the model).
    pub mean_error: f64,
    /// Fraction of poses with error `< 0.1 · diameter`.
    pub recall: f64,
}

/// ADD of `estimate` against `truth`, or ADD-S when `symmetric`. `None`
/// for an empty model.
#[must_use]
pub fn error(points: &[[f32; 3]], symmetric: bool, estimate: &RigidPose, truth: &RigidPose) -> Option<f64> {
    if symmetric { add_s(points, estimate, truth) } else { add(points, estimate, truth) }
}

/// Scores `(estimate, truth)` pairs of one object with ADD, or ADD-S when
/// `symmetric`. `None` for an empty model or no poses.
#[must_use]
pub fn score(points: &[[f32; 3]], symmetric: bool, poses: &[(RigidPose, RigidPose)]) -> Option<AddScore> {
    if poses.is_empty() {
        return None;
    }
    let d = diameter(points);
    let errors: Vec<f64> = poses.iter().map(|(e, t)| error(points, symmetric, e, t)).collect::<Option<_>>()?;
    let correct = errors.iter().filter(|&&e| e < ADD_THRESHOLD * d).count();
    Some(AddScore {
        poses: poses.len(),
        symmetric,
        diameter: d,
        mean_error: errors.iter().sum::<f64>() / errors.len() as f64,
        recall: correct as f64 / poses.len() as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use orbpose_core::pose::Euler;

    const IDENTITY: RigidPose = RigidPose::IDENTITY;

    /// A square of side 2 in the z = 0 plane, centred on the origin: symmetric
    /// under 90° turns about z.
    const SQUARE: [[f32; 3]; 4] = [[1.0, 1.0, 0.0], [-1.0, 1.0, 0.0], [-1.0, -1.0, 0.0], [1.0, -1.0, 0.0]];

    fn pose(rz_deg: f32, t: [f32; 3]) -> RigidPose {
        RigidPose { rotation: Euler { rx: 0.0, ry: 0.0, rz: rz_deg.to_radians() }.to_matrix(), translation: t }
    }

    #[test]
    fn a_shift_is_its_length() {
        let truth = RigidPose { translation: [0.0, 0.0, 5.0], ..IDENTITY };
        let est = RigidPose { translation: [3.0, 4.0, 5.0], ..IDENTITY };
        assert!((add(&SQUARE, &est, &truth).unwrap() - 5.0).abs() < 1e-12);
        // The shifted corners (4,5), (2,5), (2,3), (4,3) all lie nearest the
        // true corner (1,1): at 5, √17, √5 and √13.
        let want = (5.0 + 17f64.sqrt() + 5f64.sqrt() + 13f64.sqrt()) / 4.0;
        assert!((add_s(&SQUARE, &est, &truth).unwrap() - want).abs() < 1e-12);
    }

    #[test]
    fn a_symmetric_turn_costs_add_but_not_add_s() {
        let truth = pose(0.0, [0.0, 0.0, 10.0]);
        let est = pose(90.0, [0.0, 0.0, 10.0]);
        // Each corner moves to its neighbour, 2 away.
        assert!((add(&SQUARE, &est, &truth).unwrap() - 2.0).abs() < 1e-6);
        assert!(add_s(&SQUARE, &est, &truth).unwrap() < 1e-6);
        // 180°: each corner moves to the opposite one, 2√2 away.
        let est = pose(180.0, [0.0, 0.0, 10.0]);
        assert!((add(&SQUARE, &est, &truth).unwrap() - 2.0 * 2f64.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn diameter_of_the_square_is_its_diagonal() {
        assert!((diameter(&SQUARE) - 2.0 * 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(diameter(&SQUARE[..1]), 0.0);
    }

    #[test]
    fn recall_counts_errors_below_a_tenth_of_the_diameter() {
        // d = 2√2 ≈ 2.828; threshold 0.2828.
        let truth = pose(0.0, [0.0, 0.0, 10.0]);
        let near = pose(0.0, [0.28, 0.0, 10.0]);
        let far = pose(0.0, [0.29, 0.0, 10.0]);
        let s = score(&SQUARE, false, &[(near, truth), (far, truth), (truth, truth), (far, truth)]).unwrap();
        assert_eq!(s.poses, 4);
        assert!((s.recall - 0.5).abs() < 1e-12, "{s:?}");
        assert!((s.mean_error - (0.28 + 0.29 + 0.0 + 0.29) / 4.0).abs() < 1e-6);
        let turned = pose(90.0, [0.0, 0.0, 10.0]);
        assert_eq!(score(&SQUARE, false, &[(turned, truth)]).unwrap().recall, 0.0);
        assert_eq!(score(&SQUARE, true, &[(turned, truth)]).unwrap().recall, 1.0);
    }

    #[test]
    fn empty_input_has_no_score() {
        let p = pose(0.0, [0.0; 3]);
        assert_eq!(add(&[], &p, &p), None);
        assert_eq!(add_s(&[], &p, &p), None);
        assert_eq!(score(&SQUARE, false, &[]), None);
        assert_eq!(score(&[], false, &[(p, p)]), None);
    }
}
