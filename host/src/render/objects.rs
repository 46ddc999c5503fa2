//! The object models a scene can hold: the target spacecraft and two pieces
//! of debris, each with a stable id, its points for ADD/ADD-S, its diameter
//! and the surface keypoints of its surface-region map.
//!
//! | id | name             | what                                              | symmetry                      |
//! |----|------------------|---------------------------------------------------|-------------------------------|
//! | 1  | `spacecraft`     | [`default_spacecraft`] (or an imported model)     | none                          |
//! | 2  | `rocket-body`    | a spent upper stage: cylinder, nose, conical nozzle, 1.15 m | revolution about body `z` |
//! | 3  | `panel-fragment` | a torn solar-array piece with a yoke stub, 0.7 m  | none                          |
//!
//! Id 0 is the background in every label map. Body frames are metres, like
//! the spacecraft's; the rocket body's symmetry axis is its `z` axis through
//! the origin.
//!
//! **Model points** ([`ObjectModel::points`]) are the mesh's distinct vertex
//! positions, the point set ADD and ADD-S average over; the **diameter** is
//! the largest distance between two of them (exact, not a bounding-box
//! estimate). **Surface keypoints** ([`ObjectModel::keypoints`]) are chosen
//! by farthest-point sampling, as in GDR-Net: the surface is sampled on a
//! barycentric grid no coarser than 1/40 of the bounding radius, the first
//! keypoint is the sample farthest from the samples' centroid and each next
//! one the sample farthest from those chosen (ties to the first sample), so
//! the keypoints depend only on the mesh and their count.

use std::collections::HashMap;
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::sync::OnceLock;

use super::RenderError;
use super::material::{CELL_SUBSTRATE, CFRP, GAAS_CELL, Material, POLISHED_ALUMINIUM, THRUSTER_NOZZLE, WHITE_PAINT};
use super::mesh::{Mesh, dot, sub};
use super::spacecraft::{default_spacecraft, revolve, solid_box};

/// Id of the target spacecraft (and of an imported model).
pub const SPACECRAFT_ID: u16 = 1;
/// Id of the spent rocket body.
pub const ROCKET_BODY_ID: u16 = 2;
/// Id of the solar-panel fragment.
pub const PANEL_FRAGMENT_ID: u16 = 3;
/// Surface regions (keypoints) per object by default, as in GDR-Net.
pub const DEFAULT_REGIONS: u32 = 64;
/// Most surface regions an object may have.
pub const MAX_REGIONS: u32 = 4096;
/// Segments around the rocket body (its mesh is symmetric under rotations
/// by multiples of `360° / ROCKET_SEGMENTS` exactly).
pub const ROCKET_SEGMENTS: u32 = 48;

/// An object's symmetry, for ADD-S and for symmetry-aware losses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Symmetry {
    /// No symmetry: use ADD.
    None,
    /// A body of revolution: any rotation about the axis through `origin`
    /// along `axis` (unit, body frame) maps the surface onto itself (the
    /// mesh exactly only for multiples of `360° / mesh_order`).
    Revolution {
        /// Unit axis, body frame.
        axis: [f64; 3],
        /// A point on the axis, metres, body frame.
        origin: [f64; 3],
        /// Segments of the tessellation around the axis.
        mesh_order: u32,
    },
}

impl Symmetry {
    /// The manifest's description (BOP's `symmetries_continuous` form).
    #[must_use]
    pub fn to_json(&self) -> serde_json::Value {
        match *self {
            Self::None => serde_json::json!({ "kind": "none" }),
            Self::Revolution { axis, origin, mesh_order } => serde_json::json!({
                "kind": "revolution",
                "axis": axis,
                "origin_m": origin,
                "mesh_rotational_order": mesh_order,
            }),
        }
    }
}

/// One object model: its mesh and what ground truth and metrics need.
/// The points, diameter and keypoints are worked out on first use (a
/// renderer that writes no ground truth never pays for them).
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectModel {
    id: u16,
    name: String,
    mesh: Mesh,
    symmetry: Symmetry,
    regions: u32,
    derived: OnceLock<Derived>,
}

/// What an [`ObjectModel`] works out from its mesh.
#[derive(Debug, Clone, PartialEq)]
struct Derived {
    points: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
    diameter: f64,
    keypoints: Vec<[f64; 3]>,
    region_radius: f64,
}

impl ObjectModel {
    /// An object of `mesh` (validated here) with `regions` surface regions.
    /// Errors: id 0 (the background), `regions` outside `1..=MAX_REGIONS`,
    /// an unusable mesh.
    pub fn new(id: u16, name: &str, mesh: Mesh, symmetry: Symmetry, regions: u32) -> Result<Self, RenderError> {
        if id == 0 {
            return Err(RenderError::Settings("object id 0 is reserved for the background".into()));
        }
        if !(1..=MAX_REGIONS).contains(&regions) {
            return Err(RenderError::Settings(format!("{regions} surface regions is outside 1..={MAX_REGIONS}")));
        }
        mesh.validate().map_err(RenderError::Mesh)?;
        Ok(Self::from_valid_mesh(id, name, mesh, symmetry, regions))
    }

    /// [`ObjectModel::new`] for arguments already checked.
    pub(super) fn from_valid_mesh(id: u16, name: &str, mesh: Mesh, symmetry: Symmetry, regions: u32) -> Self {
        Self { id, name: name.to_owned(), mesh, symmetry, regions, derived: OnceLock::new() }
    }

    fn derived(&self) -> &Derived {
        self.derived.get_or_init(|| {
            let (points, faces) = distinct_vertices(&self.mesh);
            let diameter = diameter(&points);
            let (keypoints, region_radius) = farthest_points(&surface_samples(&self.mesh), self.regions as usize);
            Derived { points, faces, diameter, keypoints, region_radius }
        })
    }

    /// Its id (≥ 1; the value in the instance mask).
    #[must_use]
    pub fn id(&self) -> u16 {
        self.id
    }

    /// Its name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its mesh, body frame.
    #[must_use]
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// Its symmetry.
    #[must_use]
    pub fn symmetry(&self) -> Symmetry {
        self.symmetry
    }

    /// Its distinct vertex positions, metres, body frame (for ADD / ADD-S).
    #[must_use]
    pub fn points(&self) -> &[[f64; 3]] {
        &self.derived().points
    }

    /// The largest distance between two of its points, metres (exact up
    /// to [`EXACT_DIAMETER_POINTS`] points, else at most 0.2 % short).
    #[must_use]
    pub fn diameter(&self) -> f64 {
        self.derived().diameter
    }

    /// The surface keypoints; region `k` (1-based, as in the SRM) is the
    /// part of the surface nearest to `keypoints()[k − 1]`.
    #[must_use]
    pub fn keypoints(&self) -> &[[f64; 3]] {
        &self.derived().keypoints
    }

    /// The largest distance of a surface sample from its nearest keypoint,
    /// metres: every region lies within about this distance of its keypoint
    /// (plus the sampling step, 1/40 of the bounding radius).
    #[must_use]
    pub fn region_radius(&self) -> f64 {
        self.derived().region_radius
    }

    /// The model as an ASCII PLY: its distinct vertices (metres, body
    /// frame, 6 decimals) and its triangles.
    #[must_use]
    pub fn to_ply(&self) -> String {
        let Derived { points, faces, .. } = self.derived();
        let mut out = String::with_capacity(32 * (points.len() + faces.len()) + 256);
        let _ = write!(
            out,
            "ply\nformat ascii 1.0\ncomment orbpose object {} ({}), metres, body frame\n\
             element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
             element face {}\nproperty list uchar int vertex_indices\nend_header\n",
            self.id,
            self.name,
            points.len(),
            faces.len()
        );
        for p in points {
            let _ = writeln!(out, "{:.6} {:.6} {:.6}", p[0], p[1], p[2]);
        }
        for f in faces {
            let _ = writeln!(out, "3 {} {} {}", f[0], f[1], f[2]);
        }
        out
    }

    /// The manifest's description of the object (keypoints to the micrometre).
    #[must_use]
    pub fn to_json(&self) -> serde_json::Value {
        let micro = |p: &[f64; 3]| p.map(|v| libm::round(v * 1e6) / 1e6);
        let d = self.derived();
        serde_json::json!({
            "id": self.id,
            "name": self.name,
            "diameter_m": libm::round(d.diameter * 1e6) / 1e6,
            "points": d.points.len(),
            "symmetry": self.symmetry.to_json(),
            "model": model_file_name(self.id),
            "srm_keypoints_m": d.keypoints.iter().map(micro).collect::<Vec<_>>(),
        })
    }
}

/// File name of object `id`'s PLY inside `models/`.
#[must_use]
pub fn model_file_name(id: u16) -> String {
    format!("obj_{id:06}.ply")
}

/// The three built-in objects (spacecraft 1, rocket body 2, panel fragment
/// 3), each with `regions` surface regions.
pub fn catalogue(regions: u32) -> Result<Vec<ObjectModel>, RenderError> {
    Ok(vec![
        ObjectModel::new(SPACECRAFT_ID, "spacecraft", default_spacecraft(), Symmetry::None, regions)?,
        ObjectModel::new(ROCKET_BODY_ID, "rocket-body", rocket_body(), rocket_symmetry(), regions)?,
        ObjectModel::new(PANEL_FRAGMENT_ID, "panel-fragment", panel_fragment(), Symmetry::None, regions)?,
    ])
}

/// The rocket body's symmetry: about body `z` through the origin.
#[must_use]
pub fn rocket_symmetry() -> Symmetry {
    Symmetry::Revolution { axis: [0.0, 0.0, 1.0], origin: [0.0; 3], mesh_order: ROCKET_SEGMENTS }
}

/// A spent upper stage, 1.12 m long, about body `z` (nose to `+z`): a
/// conical nozzle (exit 0.32 m across at `z = −0.60`, throat 0.14 m at
/// `−0.38`), an aluminium aft bulkhead and skirt, a white tank 0.42 m across
/// with a dark band, and an aluminium nose frustum with a flat cap at
/// `+0.52`. Every part is a surface of revolution with
/// [`ROCKET_SEGMENTS`] segments, so the mesh is rotationally symmetric.
#[must_use]
pub fn rocket_body() -> Mesh {
    let mut mesh = Mesh::default();
    let nozzle = mesh.push_material(
        Material::coated("rocket-nozzle", THRUSTER_NOZZLE, [0.16, 0.15, 0.14], [0.25; 3], 30.0).two_sided(),
    );
    let aluminium =
        mesh.push_material(Material::coated("rocket-aluminium", POLISHED_ALUMINIUM, [0.22; 3], [0.7; 3], 90.0));
    let white =
        mesh.push_material(Material::coated("rocket-white-paint", WHITE_PAINT, [0.78, 0.78, 0.76], [0.05; 3], 10.0));
    let band = mesh.push_material(Material::coated("rocket-dark-band", CFRP, [0.05; 3], [0.12; 3], 40.0));
    let segments = ROCKET_SEGMENTS as usize;
    let part = |mesh: &mut Mesh, profile: &[(f64, f64)], material: u32| {
        let node = mesh.new_node();
        revolve(mesh, [0.0; 3], profile, segments, true, material, node);
    };
    part(&mut mesh, &[(0.16, -0.60), (0.07, -0.38)], nozzle);
    part(&mut mesh, &[(0.07, -0.38), (0.21, -0.38), (0.21, -0.22)], aluminium);
    part(&mut mesh, &[(0.21, -0.22), (0.21, 0.05)], white);
    part(&mut mesh, &[(0.21, 0.05), (0.21, 0.12)], band);
    part(&mut mesh, &[(0.21, 0.12), (0.21, 0.40)], white);
    part(&mut mesh, &[(0.21, 0.40), (0.12, 0.52), (0.0, 0.52)], aluminium);
    mesh
}

/// A torn piece of a solar-array wing, 20 mm thick: a convex pentagon
/// about 0.6 × 0.4 m with GaAs cells on its front (`−z`), CFRP on its back
/// and edges, a stub of the broken yoke on its `−x` edge and a hinge
/// bracket on its back. Asymmetric.
#[must_use]
pub fn panel_fragment() -> Mesh {
    let mut mesh = Mesh::default();
    let cell =
        mesh.push_material(Material::coated("fragment-gaas", GAAS_CELL, [0.02, 0.03, 0.08], [0.30, 0.32, 0.36], 300.0));
    let substrate =
        mesh.push_material(Material::coated("fragment-substrate", CELL_SUBSTRATE, [0.55, 0.55, 0.52], [0.3; 3], 30.0));
    let cfrp = mesh.push_material(Material::coated("fragment-cfrp", CFRP, [0.05; 3], [0.15; 3], 60.0));
    // Counter-clockwise seen from +z.
    let outline = [(-0.30, -0.18), (0.22, -0.20), (0.31, 0.02), (0.12, 0.21), (-0.26, 0.15)];
    let half_t = 0.01;
    let panel = mesh.new_node();
    let at = |(x, y): (f64, f64), z: f64| [x, y, z];
    for k in 1..outline.len() - 1 {
        let (a, b, c) = (outline[0], outline[k], outline[k + 1]);
        mesh.push_flat_triangle([at(a, half_t), at(b, half_t), at(c, half_t)], cfrp, panel);
        mesh.push_flat_triangle([at(a, -half_t), at(c, -half_t), at(b, -half_t)], substrate, panel);
    }
    for k in 0..outline.len() {
        let (a, b) = (outline[k], outline[(k + 1) % outline.len()]);
        mesh.push_flat_quad([at(a, -half_t), at(b, -half_t), at(b, half_t), at(a, half_t)], cfrp, panel);
    }
    // Cells 0.5 mm proud of the front, wherever a whole cell fits 10 mm
    // inside the outline.
    let inside = |x: f64, y: f64| {
        (0..outline.len()).all(|k| {
            let ((x0, y0), (x1, y1)) = (outline[k], outline[(k + 1) % outline.len()]);
            let (ex, ey) = (x1 - x0, y1 - y0);
            (ex * (y - y0) - ey * (x - x0)) / (ex * ex + ey * ey).sqrt() >= 0.01
        })
    };
    let (cw, ch, gap, z) = (0.05, 0.06, 0.005, -half_t - 0.0005);
    for i in 0..14 {
        for j in 0..8 {
            let (x0, y0) = (-0.33 + i as f64 * (cw + gap), -0.21 + j as f64 * (ch + gap));
            let (x1, y1) = (x0 + cw, y0 + ch);
            if inside(x0, y0) && inside(x1, y0) && inside(x1, y1) && inside(x0, y1) {
                mesh.push_flat_quad([[x0, y0, z], [x0, y1, z], [x1, y1, z], [x1, y0, z]], cell, panel);
            }
        }
    }
    let stub = mesh.new_node();
    solid_box(&mut mesh, [-0.38, -0.035, -0.012], [-0.27, -0.005, 0.012], cfrp, stub);
    let bracket = mesh.new_node();
    solid_box(&mut mesh, [0.05, 0.12, half_t], [0.10, 0.16, 0.045], cfrp, bracket);
    mesh
}

/// The distinct vertex positions (first occurrence order; `−0` is `0`) and
/// the triangles re-indexed onto them.
fn distinct_vertices(mesh: &Mesh) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let mut index: HashMap<[u64; 3], u32> = HashMap::new();
    let mut points = Vec::new();
    let mut remap = Vec::with_capacity(mesh.positions.len());
    for p in &mesh.positions {
        let p = p.map(|v| v + 0.0);
        let next = points.len() as u32;
        let k = *index.entry(p.map(f64::to_bits)).or_insert(next);
        if k == next {
            points.push(p);
        }
        remap.push(k);
    }
    let faces =
        mesh.triangles.iter().map(|t| t.vertices.map(|v| remap.get(v as usize).copied().unwrap_or(0))).collect();
    (points, faces)
}

/// Point sets up to this size get an exact diameter.
pub const EXACT_DIAMETER_POINTS: usize = 30_000;

/// The largest distance between two points: exact up to
/// [`EXACT_DIAMETER_POINTS`] (pairs that cannot beat the best so far, by
/// their distances from the centroid, are skipped); beyond, the exact
/// diameter of the extreme points along 1 000 directions (a spiral over the
/// sphere), which is short of the true one by at most `1 − cos 3°` ≈ 0.14 %.
fn diameter(points: &[[f64; 3]]) -> f64 {
    if points.len() > EXACT_DIAMETER_POINTS {
        let golden = PI * (3.0 - 5.0f64.sqrt());
        let count = 1000;
        let mut extremes = Vec::with_capacity(2 * count);
        for k in 0..count {
            let z = 1.0 - (k as f64 + 0.5) / count as f64 * 2.0;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let u = [r * libm::cos(golden * k as f64), r * libm::sin(golden * k as f64), z];
            let (mut lo, mut hi) = ((f64::INFINITY, [0.0; 3]), (f64::NEG_INFINITY, [0.0; 3]));
            for &p in points {
                let s = dot(p, u);
                if s < lo.0 {
                    lo = (s, p);
                }
                if s > hi.0 {
                    hi = (s, p);
                }
            }
            extremes.push(lo.1);
            extremes.push(hi.1);
        }
        return exact_diameter(&extremes);
    }
    exact_diameter(points)
}

fn exact_diameter(points: &[[f64; 3]]) -> f64 {
    let n = points.len().max(1) as f64;
    let mut c = [0.0; 3];
    for p in points {
        c = [c[0] + p[0] / n, c[1] + p[1] / n, c[2] + p[2] / n];
    }
    let mut by_radius: Vec<(f64, [f64; 3])> = points.iter().map(|&p| (dot(sub(p, c), sub(p, c)).sqrt(), p)).collect();
    by_radius.sort_by(|a, b| b.0.total_cmp(&a.0));
    let r_max = by_radius.first().map_or(0.0, |p| p.0);
    let mut best2: f64 = 0.0;
    for (i, &(ri, p)) in by_radius.iter().enumerate() {
        if (ri + r_max) * (ri + r_max) <= best2 {
            break;
        }
        for &(rj, q) in &by_radius[i + 1..] {
            if (ri + rj) * (ri + rj) <= best2 {
                break;
            }
            best2 = best2.max(dot(sub(p, q), sub(p, q)));
        }
    }
    best2.sqrt()
}

/// Points on every triangle on a barycentric grid whose step is at most
/// 1/40 of the bounding radius (at most 32 steps an edge).
fn surface_samples(mesh: &Mesh) -> Vec<[f64; 3]> {
    let spacing = (mesh.bounding_radius() / 40.0).max(1e-6);
    let mut samples = Vec::new();
    for t in &mesh.triangles {
        let [a, b, c] = mesh.corners(t);
        let longest = [sub(b, a), sub(c, b), sub(a, c)].iter().map(|e| dot(*e, *e).sqrt()).fold(0.0, f64::max);
        let n = libm::ceil(longest / spacing).clamp(1.0, 32.0) as usize;
        let (ab, ac) = (sub(b, a), sub(c, a));
        for i in 0..=n {
            for j in 0..=n - i {
                let (s, u) = (i as f64 / n as f64, j as f64 / n as f64);
                samples.push([0, 1, 2].map(|k| a[k] + s * ab[k] + u * ac[k]));
            }
        }
    }
    samples
}

/// Farthest-point sampling of `count` keypoints from `samples`, starting
/// from the sample farthest from their centroid; also the largest distance
/// of a sample from its nearest keypoint. Stops early (fewer keypoints)
/// when every sample is a keypoint.
fn farthest_points(samples: &[[f64; 3]], count: usize) -> (Vec<[f64; 3]>, f64) {
    let n = samples.len().max(1) as f64;
    let mut c = [0.0; 3];
    for p in samples {
        c = [c[0] + p[0] / n, c[1] + p[1] / n, c[2] + p[2] / n];
    }
    let argmax = |d: &[f64]| {
        let mut best = 0;
        for (i, &v) in d.iter().enumerate() {
            if v > d[best] {
                best = i;
            }
        }
        best
    };
    let mut d: Vec<f64> = samples.iter().map(|&p| dot(sub(p, c), sub(p, c))).collect();
    let mut keypoints = Vec::with_capacity(count);
    let mut next = argmax(&d);
    d.iter_mut().for_each(|v| *v = f64::INFINITY);
    while keypoints.len() < count {
        let Some(&k) = samples.get(next) else { break };
        keypoints.push(k);
        for (di, &p) in d.iter_mut().zip(samples) {
            *di = di.min(dot(sub(p, k), sub(p, k)));
        }
        next = argmax(&d);
        if d.get(next).is_none_or(|&v| v <= 0.0) {
            break;
        }
    }
    let covering = d.iter().copied().fold(0.0, f64::max).sqrt();
    (keypoints, covering)
}

/// Rotates `p` by `angle` radians about the unit `axis` through `origin`
/// (Rodrigues).
#[must_use]
pub fn rotate_about(p: [f64; 3], axis: [f64; 3], origin: [f64; 3], angle: f64) -> [f64; 3] {
    let v = sub(p, origin);
    let (s, c) = (libm::sin(angle), libm::cos(angle));
    let k = axis;
    let kxv = super::mesh::cross(k, v);
    let kv = dot(k, v);
    [0, 1, 2].map(|i| origin[i] + v[i] * c + kxv[i] * s + k[i] * kv * (1.0 - c))
}

/// `2π / segments`, the rocket body's exact symmetry step.
#[must_use]
pub fn rocket_symmetry_step() -> f64 {
    2.0 * PI / f64::from(ROCKET_SEGMENTS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nearest(points: &[[f64; 3]], p: [f64; 3]) -> f64 {
        points.iter().map(|&q| dot(sub(p, q), sub(p, q))).fold(f64::INFINITY, f64::min).sqrt()
    }

    #[test]
    fn the_catalogue_has_stable_ids_valid_meshes_and_exact_diameters() -> Result<(), RenderError> {
        let objects = catalogue(DEFAULT_REGIONS)?;
        let ids: Vec<u16> = objects.iter().map(ObjectModel::id).collect();
        assert_eq!(ids, [SPACECRAFT_ID, ROCKET_BODY_ID, PANEL_FRAGMENT_ID]);
        assert_eq!(ids, [1, 2, 3]);
        // The boards know the classes' symmetry from the core's table.
        let symmetric: Vec<bool> = objects.iter().map(|o| o.symmetry() != Symmetry::None).collect();
        assert_eq!(symmetric, orbpose_core::model::implicit::SYMMETRIC);
        for o in &objects {
            // The diameter is the brute-force largest pairwise distance.
            let brute = o
                .points()
                .iter()
                .flat_map(|&p| o.points().iter().map(move |&q| dot(sub(p, q), sub(p, q))))
                .fold(0.0, f64::max)
                .sqrt();
            assert!((o.diameter() - brute).abs() < 1e-12, "{}: {} vs {brute}", o.name(), o.diameter());
            assert_eq!(o.keypoints().len(), DEFAULT_REGIONS as usize);
            // Every keypoint is distinct and no farther than the bounding radius.
            for (i, &k) in o.keypoints().iter().enumerate() {
                assert!(nearest(&o.keypoints()[i + 1..], k) > 0.0);
                assert!(dot(k, k).sqrt() <= o.mesh().bounding_radius() + 1e-9);
            }
            assert!(o.region_radius() > 0.0 && o.region_radius() < o.diameter() / 4.0, "{}", o.region_radius());
        }
        let d: Vec<f64> = objects.iter().map(ObjectModel::diameter).collect();
        assert!((1.4..1.6).contains(&d[0]), "spacecraft {}", d[0]);
        // Nozzle rim to the far edge of the nose cap: √(0.28² + 1.12²).
        assert!((d[1] - (0.28f64 * 0.28 + 1.12 * 1.12).sqrt()).abs() < 1e-3, "rocket {}", d[1]);
        assert!((0.6..0.8).contains(&d[2]), "fragment {}", d[2]);
        Ok(())
    }

    #[test]
    fn the_rocket_body_is_symmetric_about_its_axis_and_the_fragment_is_not() -> Result<(), RenderError> {
        let objects = catalogue(8)?;
        let rocket = &objects[1];
        let Symmetry::Revolution { axis, origin, mesh_order } = rocket.symmetry() else {
            panic!("the rocket body has no recorded symmetry");
        };
        assert_eq!(mesh_order, ROCKET_SEGMENTS);
        let points = rocket.points();
        // Exactly under the tessellation's rotations …
        for k in [1, 5, 17, 24] {
            let angle = rocket_symmetry_step() * f64::from(k);
            let worst =
                points.iter().map(|&p| nearest(points, rotate_about(p, axis, origin, angle))).fold(0.0, f64::max);
            assert!(worst < 1e-9, "rotation by {k} steps moves a vertex {worst} m off the set");
        }
        // … and to within half a segment's chord (0.21 m radius) under any.
        let chord = 2.0 * 0.21 * libm::sin(rocket_symmetry_step() / 2.0);
        for angle in [0.01, 0.3, 1.0, 2.5] {
            let worst =
                points.iter().map(|&p| nearest(points, rotate_about(p, axis, origin, angle))).fold(0.0, f64::max);
            assert!(worst <= chord + 1e-9, "rotation by {angle} rad: {worst} m > {chord}");
        }
        // The fragment moves by centimetres under the same rotations.
        let fragment = objects[2].points();
        for angle in [rocket_symmetry_step(), PI] {
            let worst =
                fragment.iter().map(|&p| nearest(fragment, rotate_about(p, axis, origin, angle))).fold(0.0, f64::max);
            assert!(worst > 0.02, "the fragment looks symmetric under {angle} rad ({worst} m)");
        }
        Ok(())
    }

    #[test]
    fn large_point_sets_get_a_diameter_within_its_stated_bound() {
        // 40 000 points on a random-ish shell of radius 1 about (3, 0, 0):
        // its diameter is just under 2.
        let n = 40_000;
        let points: Vec<[f64; 3]> = (0..n)
            .map(|k| {
                let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                let phi = k as f64 * 2.399_963 + 0.1 * libm::sin(k as f64);
                [3.0 + r * phi.cos(), r * phi.sin(), z]
            })
            .collect();
        assert!(points.len() > EXACT_DIAMETER_POINTS);
        let d = diameter(&points);
        assert!((2.0 * (1.0 - 0.0014) - 1e-3..=2.0).contains(&d), "{d}");
    }

    #[test]
    fn bad_ids_and_region_counts_are_errors_and_ply_lists_every_point() -> Result<(), RenderError> {
        assert!(ObjectModel::new(0, "x", rocket_body(), Symmetry::None, 4).is_err());
        assert!(ObjectModel::new(9, "x", rocket_body(), Symmetry::None, 0).is_err());
        assert!(ObjectModel::new(9, "x", rocket_body(), Symmetry::None, MAX_REGIONS + 1).is_err());
        assert!(ObjectModel::new(9, "x", Mesh::default(), Symmetry::None, 4).is_err());
        let o = ObjectModel::new(9, "fragment", panel_fragment(), Symmetry::None, 4)?;
        let ply = o.to_ply();
        assert!(ply.contains(&format!("element vertex {}\n", o.points().len())));
        assert!(ply.contains(&format!("element face {}\n", o.mesh().triangles.len())));
        assert_eq!(ply.lines().count(), 10 + o.points().len() + o.mesh().triangles.len());
        Ok(())
    }
}
