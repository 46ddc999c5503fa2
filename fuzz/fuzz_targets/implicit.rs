//! The implicit-pose family's decoders on arbitrary values: what a board
//! computes from a camera frame after the networks, where every float and
//! every map byte is input-derived. The 9D-to-SO(3) projection, the SITE
//! pose decode, the ROI crop (any box, any image size, sometimes the wrong
//! length), the averaging crops and the mean of their decoded poses, the
//! correspondences and RANSAC EPnP on arbitrary int8 maps, EPnP's pose
//! fused with the decoded one, and the detector's peak decode. Nothing may panic or overflow; a
//! refused crop leaves its output untouched; whatever is accepted is
//! well-formed (a rotation, a finite pose in front of the camera, sorted
//! detections above the threshold).
#![no_main]

use arbitrary::{Arbitrary, Unstructured};
use libfuzzer_sys::fuzz_target;
use orbpose_core::model::implicit::{
    AVERAGING_CROPS, Detection, DetectorMaps, MAX_CROPS, MAX_DETECTIONS, Maps, OBJECTS, PoseMean, averaging_crop,
    correspondences, decode_pose, detections, fuse_pose,
};
use orbpose_core::pnp::{Correspondence, RansacConfig, fuse, ransac};
use orbpose_core::pose::{Camera, Mat3, RigidPose};
use orbpose_core::roi::{Roi, crop_bilinear};
use orbpose_core::rotation::{from_nine, orthonormality, special_orthogonalize};

fn camera(u: &mut Unstructured<'_>) -> arbitrary::Result<Camera> {
    Ok(Camera {
        fx: u.arbitrary()?,
        fy: u.arbitrary()?,
        cx: u.arbitrary()?,
        cy: u.arbitrary()?,
        width: u.arbitrary()?,
        height: u.arbitrary()?,
    })
}

/// A ROI with arbitrary fields (the type's fields are public, so a caller
/// can skip `Roi::new`).
fn roi(u: &mut Unstructured<'_>) -> arbitrary::Result<Roi> {
    Ok(Roi { cx: u.arbitrary()?, cy: u.arbitrary()?, side: u.arbitrary()? })
}

/// An accepted rotation is one: orthonormal with determinant 1.
fn assert_rotation(r: &Mat3) {
    assert!(r.iter().flatten().all(|x| x.is_finite()), "{r:?}");
    let (off, det) = orthonormality(r);
    assert!(off < 1e-4 && (det - 1.0).abs() < 1e-4, "not a rotation: {r:?} ({off}, {det})");
}

fn assert_pose(p: &RigidPose) {
    assert_rotation(&p.rotation);
    assert!(p.translation.iter().all(|x| x.is_finite()), "{p:?}");
}

/// `len` values, or another length when `exact` is false.
fn bytes(u: &mut Unstructured<'_>, len: usize, exact: bool) -> arbitrary::Result<Vec<i8>> {
    let len = if exact { len } else { u.int_in_range(0..=len + 4)? };
    (0..len).map(|_| u.arbitrary()).collect()
}

fn run(u: &mut Unstructured<'_>) -> arbitrary::Result<()> {
    let nine: [f32; 9] = u.arbitrary()?;
    if let Ok(r) = special_orthogonalize(&from_nine(&nine)) {
        assert_rotation(&r);
    }

    let rt: [f32; 12] = u.arbitrary()?;
    let (box_roi, cam, diameter) = (roi(u)?, camera(u)?, u.arbitrary::<f32>()?);
    let network = decode_pose(&rt, &box_roi, &cam, diameter);
    if let Ok(pose) = &network {
        assert_pose(pose);
        assert!(pose.translation[2] > 0.0, "{pose:?}");
    }

    // Test-time averaging: the shifted and scaled crops are valid ROIs
    // between the table's smallest and largest scale of the box's side
    // (products rounded as the crops' are, so exact down to subnormal
    // sides), and the mean of the poses decoded in them is a pose.
    let scales = AVERAGING_CROPS.map(|(_, _, scale)| scale);
    let (small, large) = scales.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &s| (lo.min(s), hi.max(s)));
    let mut mean = PoseMean::new();
    if let Ok(pose) = &network {
        mean.add(pose);
    }
    for k in 0..=MAX_CROPS {
        let Some(shifted) = averaging_crop(&box_roi, k) else { continue };
        assert!(
            k < MAX_CROPS
                && (box_roi.side * small..=box_roi.side * large).contains(&shifted.side)
                && Roi::new(shifted.cx, shifted.cy, shifted.side).is_ok()
        );
        if let Ok(pose) = decode_pose(&u.arbitrary()?, &shifted, &cam, diameter) {
            mean.add(&pose);
        }
    }
    if let Some(pose) = mean.mean() {
        assert_pose(&pose);
    }

    // The crop.
    let (w, h, ch, size) = (
        u.int_in_range(0..=40usize)?,
        u.int_in_range(0..=40usize)?,
        u.int_in_range(0..=4usize)?,
        u.int_in_range(0..=70usize)?,
    );
    let exact = bool::arbitrary(u)?;
    let image: Vec<u8> = bytes(u, w * h * ch, exact)?.into_iter().map(|b| b as u8).collect();
    let mut out = vec![0xA5u8; if bool::arbitrary(u)? { size * size * ch } else { u.int_in_range(0..=64)? }];
    if crop_bilinear(&image, w, h, ch, &box_roi, size, &mut out).is_err() {
        assert!(out.iter().all(|&b| b == 0xA5));
    }

    // Correspondences on int8 maps, then RANSAC EPnP on them.
    let cells = u.int_in_range(0..=24usize)?;
    let exact = bool::arbitrary(u)?;
    let (mask, xyz) = (bytes(u, cells * cells, exact)?, bytes(u, 3 * cells * cells, exact)?);
    let (scale, half_extent): (f32, [f32; 3]) = (u.arbitrary()?, u.arbitrary()?);
    let mut points = vec![Correspondence { object: [0.0; 3], pixel: [0.0; 2] }; cells * cells];
    let maps = Maps { mask: &mask, xyz: &xyz, cells };
    let found = correspondences(maps, f32::from, |q| f32::from(q) * scale, &box_roi, half_extent, &mut points);
    if let Ok(n) = found {
        assert!(n <= cells * cells);
        let config = RansacConfig {
            iterations: u.int_in_range(0..=64)?,
            sample: u.int_in_range(0..=10)?,
            threshold_px: u.arbitrary()?,
            confidence: u.arbitrary()?,
            refine_iterations: u.int_in_range(0..=12)?,
            seed: u.arbitrary()?,
        };
        let mut inliers = vec![false; if bool::arbitrary(u)? { n } else { u.int_in_range(0..=n + 2)? }];
        let points = points.get(..n).unwrap_or_default();
        if let Ok(solution) = ransac(points, &camera(u)?, &config, &mut inliers) {
            assert_pose(&solution.pose);
            assert!(solution.inliers <= n && solution.inliers == inliers.iter().filter(|&&b| b).count());
            // The two combined, at any tolerance, are a pose too.
            if let Ok(pose) = &network {
                assert_pose(&fuse(pose, Some(&solution.pose), u.arbitrary()?));
                assert_pose(&fuse_pose(pose, Some(&solution.pose), u.arbitrary()?));
            }
        }
    }

    // The detector's peaks.
    let (rows, cols, objects) =
        (u.int_in_range(0..=20usize)?, u.int_in_range(0..=20usize)?, u.int_in_range(0..=OBJECTS + 1)?);
    let exact = bool::arbitrary(u)?;
    let (heat, boxes) = (bytes(u, rows * cols * objects, exact)?, bytes(u, 4 * rows * cols, exact)?);
    let threshold = f32::from(u.arbitrary::<i8>()?) / 16.0;
    let box_scale = f32::from(u.arbitrary::<u8>()?) / 16.0;
    let mut found =
        vec![Detection { object: usize::MAX, score: 0.0, bbox: [0.0; 4] }; u.int_in_range(0..=MAX_DETECTIONS)?];
    let maps = DetectorMaps { heat: &heat, boxes: &boxes, rows, cols, objects };
    if let Ok(n) = detections(maps, |q| f32::from(q) / 8.0, |q| f32::from(q) * box_scale, threshold, &mut found) {
        let kept = found.get(..n).unwrap_or_default();
        assert_eq!(kept.len(), n);
        assert!(kept.windows(2).all(|p| p[0].score >= p[1].score), "{kept:?}");
        assert!(kept.iter().all(|d| d.score > threshold && d.object < objects && d.bbox.iter().all(|v| v.is_finite())));
    }
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});
