//! The procedural default target: a small satellite about 1.46 m across.
//!
//! Body frame (metres, origin at the bus centre; at zero rotation it is the
//! camera frame, so the camera looks at the `−z` face):
//!
//! - **bus**: a 0.50 × 0.44 × 0.56 m box wrapped in crinkled MLI (8 × 8
//!   facets a face, each displaced a few millimetres along the normal):
//!   aluminised Kapton (gold) on `±x`, `±y` and `−z`, black Kapton on `+z`;
//!   an OSR radiator of 4 × 3 tiles on each of `±y`, fed by heat pipes;
//! - **solar-array wings** on `±x` yokes, 0.40 × 0.38 m each, front (`−z`) a
//!   grid of 8 × 6 GaAs cells on a substrate, back CFRP;
//! - **high-gain dish** on `+z`: a 0.40 m white paraboloid on a mast;
//! - **launch adapter ring** on `−z`: polished aluminium, 0.34 m across;
//! - **four thrusters** at the `−z` corners.
//!
//! Each solar wing, the dish, the ring, each thruster and each radiator is
//! one thermal node (conductive); each MLI facet is a node of its own.

use std::f64::consts::PI;

use super::material::{
    ALUMINISED_KAPTON, BLACK_KAPTON, CELL_SUBSTRATE, CFRP, GAAS_CELL, Material, OSR, POLISHED_ALUMINIUM,
    THRUSTER_NOZZLE, WHITE_PAINT,
};
use super::mesh::{Mesh, Triangle, add, cross, normalize, scale};
use super::rng::mix64;

/// A rectangle `origin + s·u + t·v`, `s, t ∈ [0, 1]`, facing `u × v`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rect {
    pub(super) origin: [f64; 3],
    pub(super) u: [f64; 3],
    pub(super) v: [f64; 3],
}

impl Rect {
    pub(super) fn at(&self, s: f64, t: f64) -> [f64; 3] {
        add(self.origin, add(scale(self.u, s), scale(self.v, t)))
    }

    fn normal(&self) -> [f64; 3] {
        normalize(cross(self.u, self.v))
    }
}

/// An `n × n` grid of flat MLI facets over `rect`, each its own thermal
/// node, the interior vertices pushed along the normal by up to `crinkle`
/// metres (a fixed pattern from `tag`).
fn crinkled_face(mesh: &mut Mesh, rect: Rect, n: usize, crinkle: f64, material: u32, tag: u64) {
    let normal = rect.normal();
    let point = |i: usize, j: usize| {
        let p = rect.at(i as f64 / n as f64, j as f64 / n as f64);
        if i == 0 || j == 0 || i == n || j == n {
            return p;
        }
        let h = mix64(tag ^ mix64((i * 1000 + j) as u64));
        let offset = ((h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * crinkle;
        add(p, scale(normal, offset))
    };
    for i in 0..n {
        for j in 0..n {
            let (a, b, c, d) = (point(i, j), point(i + 1, j), point(i + 1, j + 1), point(i, j + 1));
            let node = mesh.new_node();
            mesh.push_flat_triangle([a, b, c], material, node);
            let node = mesh.new_node();
            mesh.push_flat_triangle([a, c, d], material, node);
        }
    }
}

/// The six faces of the axis-aligned box `lo..hi`, outward, each a single
/// quad, all of `material` in `node`.
pub(super) fn solid_box(mesh: &mut Mesh, lo: [f64; 3], hi: [f64; 3], material: u32, node: u32) {
    for rect in box_faces(lo, hi) {
        mesh.push_flat_quad(
            [rect.at(0.0, 0.0), rect.at(1.0, 0.0), rect.at(1.0, 1.0), rect.at(0.0, 1.0)],
            material,
            node,
        );
    }
}

/// The six outward faces of a box, in the order `−x +x −y +y −z +z`.
pub(super) fn box_faces(lo: [f64; 3], hi: [f64; 3]) -> [Rect; 6] {
    let [dx, dy, dz] = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    [
        Rect { origin: lo, u: [0.0, 0.0, dz], v: [0.0, dy, 0.0] },
        Rect { origin: [hi[0], lo[1], lo[2]], u: [0.0, dy, 0.0], v: [0.0, 0.0, dz] },
        Rect { origin: lo, u: [dx, 0.0, 0.0], v: [0.0, 0.0, dz] },
        Rect { origin: [lo[0], hi[1], lo[2]], u: [0.0, 0.0, dz], v: [dx, 0.0, 0.0] },
        Rect { origin: lo, u: [0.0, dy, 0.0], v: [dx, 0.0, 0.0] },
        Rect { origin: [lo[0], lo[1], hi[2]], u: [dx, 0.0, 0.0], v: [0.0, dy, 0.0] },
    ]
}

/// A surface of revolution about the `z` axis through the profile points
/// `(radius, z)`, `segments` around; smooth-shaded. With `outward` the
/// normal is the profile tangent `(dr, dz)` turned to `(dz, −dr)` (radially
/// out along a wall drawn upwards); `outward = false` flips it.
pub(super) fn revolve(
    mesh: &mut Mesh,
    centre: [f64; 3],
    profile: &[(f64, f64)],
    segments: usize,
    outward: bool,
    material: u32,
    node: u32,
) {
    for k in 0..profile.len().saturating_sub(1) {
        let (r0, z0) = profile[k];
        let (r1, z1) = profile[k + 1];
        // Profile tangent (dr, dz) → normal (dz, −dr) in the (radial, z) plane.
        let (dr, dz) = (r1 - r0, z1 - z0);
        let len = (dr * dr + dz * dz).sqrt().max(1e-12);
        let sign = if outward { 1.0 } else { -1.0 };
        let (nr, nz) = (sign * dz / len, -sign * dr / len);
        let mut ring = |r: f64, z: f64, s: usize| {
            let phi = 2.0 * PI * s as f64 / segments as f64;
            let (sin, cos) = (libm::sin(phi), libm::cos(phi));
            let p = [centre[0] + r * cos, centre[1] + r * sin, centre[2] + z];
            mesh.push_vertex(p, normalize([nr * cos, nr * sin, nz]))
        };
        let mut quads = Vec::with_capacity(segments);
        for s in 0..segments {
            let s1 = (s + 1) % segments;
            quads.push([ring(r0, z0, s), ring(r0, z0, s1), ring(r1, z1, s1), ring(r1, z1, s)]);
        }
        for [a, b, c, d] in quads {
            // Wind so that the geometric normal agrees with the shading one.
            let (t0, t1) = if outward { ([a, b, c], [a, c, d]) } else { ([a, c, b], [a, d, c]) };
            for vertices in [t0, t1] {
                let [p, q, r] = vertices.map(|v| mesh.positions[v as usize]);
                if cross(super::mesh::sub(q, p), super::mesh::sub(r, p)).iter().all(|c| c.abs() < 1e-15) {
                    continue; // the degenerate triangle at the apex of a disc
                }
                mesh.triangles.push(Triangle { vertices, material, node, smooth: true });
            }
        }
    }
}

/// Builds the default spacecraft.
#[must_use]
pub fn default_spacecraft() -> Mesh {
    let mut mesh = Mesh::default();
    let gold = mesh.push_material(
        Material::coated("mli-aluminised-kapton", ALUMINISED_KAPTON, [0.30, 0.19, 0.06], [0.85, 0.62, 0.28], 80.0)
            .with_internal_coupling(0.02),
    );
    let black = mesh.push_material(
        Material::coated("mli-black-kapton", BLACK_KAPTON, [0.03; 3], [0.12; 3], 40.0).with_internal_coupling(0.02),
    );
    let osr = mesh
        .push_material(Material::coated("radiator-osr", OSR, [0.02; 3], [0.90; 3], 600.0).with_internal_coupling(2.0));
    let cell =
        mesh.push_material(Material::coated("array-gaas", GAAS_CELL, [0.02, 0.03, 0.08], [0.30, 0.32, 0.36], 300.0));
    let substrate =
        mesh.push_material(Material::coated("array-substrate", CELL_SUBSTRATE, [0.55, 0.55, 0.52], [0.3; 3], 30.0));
    let cfrp = mesh.push_material(Material::coated("array-back-cfrp", CFRP, [0.05; 3], [0.15; 3], 60.0));
    let white = mesh.push_material(
        Material::coated("dish-white-paint", WHITE_PAINT, [0.80, 0.80, 0.78], [0.04; 3], 8.0).two_sided(),
    );
    let aluminium = mesh.push_material(
        Material::coated("adapter-aluminium", POLISHED_ALUMINIUM, [0.20; 3], [0.75; 3], 120.0)
            .with_internal_coupling(0.5),
    );
    let nozzle = mesh.push_material(
        Material::coated("thruster-nozzle", THRUSTER_NOZZLE, [0.18, 0.17, 0.16], [0.25; 3], 30.0)
            .with_internal_coupling(0.3)
            .two_sided(),
    );

    // Bus.
    let (lo, hi) = ([-0.25, -0.22, -0.28], [0.25, 0.22, 0.28]);
    let face_material = [gold, gold, gold, gold, gold, black];
    for (face, (rect, material)) in box_faces(lo, hi).into_iter().zip(face_material).enumerate() {
        crinkled_face(&mut mesh, rect, 8, 0.004, material, 0xB05 + face as u64);
    }
    // Radiators on ±y: 4 × 3 tiles, 4 mm proud of the MLI.
    for side in [-1.0, 1.0] {
        let node = mesh.new_node();
        let y = side * 0.224;
        let (tiles_x, tiles_z, gap) = (4, 3, 0.004);
        let (x0, z0, w, h) = (-0.20, -0.18, 0.40, 0.36);
        let (tw, th) =
            ((w - gap * (tiles_x as f64 - 1.0)) / tiles_x as f64, (h - gap * (tiles_z as f64 - 1.0)) / tiles_z as f64);
        for i in 0..tiles_x {
            for k in 0..tiles_z {
                let (xa, za) = (x0 + i as f64 * (tw + gap), z0 + k as f64 * (th + gap));
                let rect = if side > 0.0 {
                    Rect { origin: [xa, y, za], u: [0.0, 0.0, th], v: [tw, 0.0, 0.0] }
                } else {
                    Rect { origin: [xa, y, za], u: [tw, 0.0, 0.0], v: [0.0, 0.0, th] }
                };
                mesh.push_flat_quad(
                    [rect.at(0.0, 0.0), rect.at(1.0, 0.0), rect.at(1.0, 1.0), rect.at(0.0, 1.0)],
                    osr,
                    node,
                );
            }
        }
    }

    // Solar-array wings on ±x.
    for side in [-1.0_f64, 1.0] {
        let yoke = mesh.new_node();
        let (a, b) = (side * 0.25, side * 0.33);
        solid_box(&mut mesh, [a.min(b), -0.015, -0.015], [a.max(b), 0.015, 0.015], cfrp, yoke);
        let wing = mesh.new_node();
        let (xa, xb) = (side * 0.33, side * 0.73);
        let (x_lo, x_hi) = (xa.min(xb), xa.max(xb));
        let (y_lo, y_hi, half_t) = (-0.19, 0.19, 0.01);
        // Back and edges: CFRP. The front face (−z) is built as the cell grid.
        for (face, rect) in box_faces([x_lo, y_lo, -half_t], [x_hi, y_hi, half_t]).into_iter().enumerate() {
            if face != 4 {
                mesh.push_flat_quad(
                    [rect.at(0.0, 0.0), rect.at(1.0, 0.0), rect.at(1.0, 1.0), rect.at(0.0, 1.0)],
                    cfrp,
                    wing,
                );
            }
        }
        // Front: 8 × 6 cells with 5 mm of substrate between and around them.
        let (cells_x, cells_y, gap) = (8usize, 6usize, 0.005);
        let cw = ((x_hi - x_lo) - gap * (cells_x as f64 + 1.0)) / cells_x as f64;
        let ch = ((y_hi - y_lo) - gap * (cells_y as f64 + 1.0)) / cells_y as f64;
        let edges = |count: usize, start: f64, cell: f64| {
            let mut e = vec![start];
            for _ in 0..count {
                let last = e[e.len() - 1];
                e.push(last + gap);
                e.push(last + gap + cell);
            }
            let last = e[e.len() - 1];
            e.push(last + gap);
            e
        };
        let (ex, ey) = (edges(cells_x, x_lo, cw), edges(cells_y, y_lo, ch));
        for i in 0..ex.len() - 1 {
            for j in 0..ey.len() - 1 {
                let material = if i % 2 == 1 && j % 2 == 1 { cell } else { substrate };
                let (x0, x1, y0, y1, z) = (ex[i], ex[i + 1], ey[j], ey[j + 1], -half_t);
                // Facing −z: counter-clockwise seen from −z.
                mesh.push_flat_quad([[x0, y0, z], [x0, y1, z], [x1, y1, z], [x1, y0, z]], material, wing);
            }
        }
    }

    // High-gain dish on +z: mast, then a paraboloid opening to +z (f = 0.2 m).
    let mast = mesh.new_node();
    revolve(&mut mesh, [0.0, 0.0, 0.28], &[(0.02, 0.0), (0.02, 0.06)], 16, true, white, mast);
    let dish = mesh.new_node();
    let profile: Vec<(f64, f64)> = (0..=6).map(|k| 0.2 * k as f64 / 6.0).map(|r| (r, r * r / 0.8)).collect();
    revolve(&mut mesh, [0.0, 0.0, 0.34], &profile, 32, true, white, dish);

    // Launch adapter ring on −z: outer wall, bottom annulus, inner wall.
    let ring = mesh.new_node();
    let (r_out, r_in, z_top, z_bottom) = (0.17, 0.15, -0.28, -0.34);
    revolve(
        &mut mesh,
        [0.0; 3],
        &[(r_out, z_top), (r_out, z_bottom), (r_in, z_bottom), (r_in, z_top)],
        48,
        false,
        aluminium,
        ring,
    );

    // Thrusters: cones opening to −z at the corners of the −z face.
    for (x, y) in [(0.19, 0.16), (-0.19, 0.16), (0.19, -0.16), (-0.19, -0.16)] {
        let node = mesh.new_node();
        revolve(&mut mesh, [x, y, -0.28], &[(0.008, 0.0), (0.022, -0.05)], 16, true, nozzle, node);
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::super::mesh::{dot, sub};
    use super::*;

    #[test]
    fn the_default_spacecraft_is_valid_and_about_a_metre_and_a_half_across() {
        let mesh = default_spacecraft();
        assert_eq!(mesh.validate(), Ok(()));
        let xs: Vec<f64> = mesh.positions.iter().map(|p| p[0]).collect();
        let span = xs.iter().cloned().fold(f64::MIN, f64::max) - xs.iter().cloned().fold(f64::MAX, f64::min);
        assert!((1.0..=1.5).contains(&span), "span {span}");
        assert!(mesh.bounding_radius() < 0.8, "radius {}", mesh.bounding_radius());
        assert!(mesh.triangles.len() > 1000 && mesh.triangles.len() < 10_000, "{}", mesh.triangles.len());
    }

    #[test]
    fn bus_and_wing_faces_point_outwards() {
        // Every flat triangle of the bus box faces away from the bus centre;
        // the wing fronts face −z.
        let mesh = default_spacecraft();
        let mut bus = 0;
        let mut fronts = 0;
        for t in mesh.triangles.iter().filter(|t| !t.smooth) {
            let [a, b, c] = mesh.corners(t);
            let n = cross(sub(b, a), sub(c, a));
            let centroid = scale(add(add(a, b), c), 1.0 / 3.0);
            let name = &mesh.materials[t.material as usize].name;
            if name.starts_with("mli") {
                assert!(dot(n, centroid) > 0.0, "inward bus facet at {centroid:?}");
                bus += 1;
            }
            if name == "array-gaas" {
                assert!(n[2] < 0.0, "cell facing +z at {centroid:?}");
                fronts += 1;
            }
        }
        assert_eq!(bus, 6 * 8 * 8 * 2);
        assert_eq!(fronts, 2 * 8 * 6 * 2);
    }
}
