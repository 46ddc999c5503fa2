//! The classical baseline end to end on the renderer's own ground truth:
//! the model-coordinate map of a multi-object scene gives 2D-3D
//! correspondences, the core's RANSAC EPnP turns them into poses, and ADD /
//! ADD-S scores them against the truth.
//!
//! With exact correspondences every visible object must come back almost
//! exactly; a failure here means the renderer, the camera convention, the
//! PnP solver or the metric disagree about frames or pixel centres.

use orbpose_core::pnp::{Correspondence, RansacConfig, ransac};
use orbpose_core::pose::RigidPose;
use orbpose_host::eval::add::{ADD_THRESHOLD, score};
use orbpose_host::render::dataset::scene_poses;
use orbpose_host::render::{PairKey, RenderSettings, Renderer, Split, Symmetry, catalogue, sample_scene};

#[test]
fn ransac_epnp_recovers_every_visible_object_from_the_xyz_map() -> Result<(), Box<dyn std::error::Error>> {
    let settings = RenderSettings { width: 320, height: 256, ..RenderSettings::default() };
    let renderer = Renderer::with_objects(catalogue(64)?, settings)?;
    let camera = settings.camera();
    let mut scored = 0;
    for index in 0..6 {
        let key = PairKey { seed: 21, split: Split::Test, index };
        let scene = sample_scene(key, &camera, renderer.radius(), settings.earth);
        let poses = scene_poses(&renderer, &scene);
        let truth = renderer.ground_truth(&poses, 1);
        for (object, seen) in renderer.objects().iter().zip(&poses) {
            let Some(pose) = seen else { continue };
            let points: Vec<Correspondence> = (0..truth.mask.len())
                .filter(|&i| truth.mask[i] == object.id())
                .map(|i| {
                    let (x, y) = ((i % truth.width as usize) as f32, (i / truth.width as usize) as f32);
                    Correspondence { object: truth.xyz[i], pixel: [x + 0.5, y + 0.5] }
                })
                .collect();
            if points.len() < 30 {
                continue;
            }
            let mut inliers = vec![false; points.len()];
            let config = RansacConfig { threshold_px: 1.0, ..RansacConfig::DEFAULT };
            let solution = ransac(&points, &camera, &config, &mut inliers)?;
            let model: Vec<[f32; 3]> = object.points().iter().map(|p| p.map(|v| v as f32)).collect();
            let symmetric = object.symmetry() != Symmetry::None;
            let s = score(&model, symmetric, &[(solution.pose, RigidPose::from(*pose))]).ok_or("no model points")?;
            println!(
                "pair {index} object {} ({} px): ADD{} {:.2} mm of diameter {:.0} mm, {} of {} inliers, rms {:.3} px",
                object.name(),
                points.len(),
                if symmetric { "-S" } else { "" },
                s.mean_error * 1e3,
                s.diameter * 1e3,
                solution.inliers,
                points.len(),
                solution.rms_px
            );
            // Exact correspondences: far inside the 0.1·d threshold.
            assert!(s.mean_error < 0.01 * ADD_THRESHOLD * s.diameter, "{} in pair {index}: {s:?}", object.name());
            assert!(solution.inliers * 10 >= points.len() * 9, "{solution:?}");
            scored += 1;
        }
    }
    assert!(scored >= 10, "only {scored} objects were scored");
    Ok(())
}
