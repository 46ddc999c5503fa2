//! One registered visible + IR pair from a scene.
//!
//! Both channels are rasterised together, with a z-buffer over the
//! target's triangles at `supersample × supersample` samples per output
//! pixel, through the output camera scaled by the supersampling factor
//! (`Camera::VIPE_1920.resampled(640, 512)` by default; rendering that
//! camera directly is equivalent to rendering 1920×1080 and resampling,
//! and the IR image shares it, so the pair is registered by construction).
//!
//! **Visible.** Linear signal (1.0 = a white Lambertian facet facing the
//! sun at exposure 1):
//! `exposure · light · [ρ·(lit·max(0, n·s) + a·max(0, n·e)) + lit·k_s·(m+8)/8·max(0, n·h)^m·max(0, n·s)]`
//! (Lambert + normalised Blinn-Phong, the shadow map's `lit`, the Earth
//! fill `a` from direction `e`), plus stars on the uncovered background.
//! The sensor has a 12 000 e⁻ full well, 8 e⁻ read noise, shot noise and a
//! 12-bit ADC; the 12-bit value is sRGB-encoded to 8 bits.
//!
//! **Infrared.** Each facet's radiance `ε·L(T_node)` (see
//! [`super::thermal`]), averaged over the samples of a pixel, blurred by a
//! Gaussian PSF, plus NETD noise, as 14-bit counts. Nothing in it reads the
//! visible exposure or light level.
//!
//! **Several objects.** A renderer made by [`Renderer::with_objects`] holds
//! several [`ObjectModel`]s; [`Renderer::render_objects`] draws each at its
//! own pose through one z-buffer and one shadow map (so they occlude and
//! shadow each other, and their facets exchange no heat), and
//! [`Renderer::ground_truth`] gives the per-pixel labels of the same poses
//! (see [`super::ground_truth`]). With one object (every renderer made by
//! [`Renderer::new`]) the arithmetic is the single-target renderer's, step
//! for step, so its images are byte-identical to it.

use std::ops::Range;

use orbpose_core::pose::{Camera, Pose};

use super::RenderError;
use super::ground_truth::{GroundTruth, ObjectTruth};
use super::image::{Grey16Image, RgbImage};
use super::material::INTERIOR_TEMPERATURE_K;
use super::mesh::{Mesh, MeshError, add, cross, dot, normalize, scale, sub};
use super::objects::{DEFAULT_REGIONS, ObjectModel, SPACECRAFT_ID, Symmetry};
use super::raster::{ShadowMap, clip_near, rasterize};
use super::rng::Purpose;
use super::scene::Scene;
use super::thermal::{IrCalibration, NodeSums, SOLAR_CONSTANT, STEFAN_BOLTZMANN, band_radiance};

/// Full-well capacity of the visible sensor, electrons.
pub const FULL_WELL_E: f64 = 12_000.0;
/// Read noise of the visible sensor, electrons RMS.
pub const READ_NOISE_E: f64 = 8.0;
/// Largest value of the visible sensor's ADC (12 bits).
const ADC_MAX: f64 = 4095.0;
/// Near clipping plane, metres.
const NEAR_M: f64 = 0.05;
/// Stars in a 640×512 frame (scaled with the area).
const STARS_PER_640X512: f64 = 200.0;
/// `R` (rows first) and `t` of a pose, in `f64`.
type Rigid64 = ([[f64; 3]; 3], [f64; 3]);
/// Largest shadow map a multi-object scene is given, texels a side.
const MAX_SCENE_SHADOW_MAP: f64 = 4096.0;

/// How pairs are rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSettings {
    /// Output width, pixels (640 for BVPE-synth).
    pub width: u32,
    /// Output height, pixels (512).
    pub height: u32,
    /// Samples per pixel along each axis (2: 4 samples a pixel).
    pub supersample: u32,
    /// Visible exposure (linear gain on the signal; 1 by default).
    pub exposure: f64,
    /// Draw a star background in the visible image.
    pub stars: bool,
    /// Let the Earth light and warm the target (used when drawing scenes).
    pub earth: bool,
    /// Visible sensor noise (shot and read noise).
    pub visible_noise: bool,
    /// IR NETD noise.
    pub infrared_noise: bool,
    /// Shadow map resolution, texels along each side.
    pub shadow_map_size: u32,
    /// IR radiometry.
    pub infrared: IrCalibration,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            width: 640,
            height: 512,
            supersample: 2,
            exposure: 1.0,
            stars: true,
            earth: true,
            visible_noise: true,
            infrared_noise: true,
            shadow_map_size: 1024,
            infrared: IrCalibration::BVPE_SYNTH,
        }
    }
}

impl RenderSettings {
    /// The output camera: the paper's camera resampled to `width × height`.
    #[must_use]
    pub fn camera(&self) -> Camera {
        Camera::VIPE_1920.resampled(self.width, self.height)
    }

    /// Checks sizes and factors.
    pub fn validate(&self) -> Result<(), String> {
        if !(16..=4096).contains(&self.width) || !(16..=4096).contains(&self.height) {
            return Err(format!("image size {}x{} is outside 16..=4096", self.width, self.height));
        }
        if !(1..=4).contains(&self.supersample) {
            return Err(format!("supersample {} is outside 1..=4", self.supersample));
        }
        if !(self.exposure.is_finite() && self.exposure >= 0.0) {
            return Err(format!("exposure {} is not a non-negative number", self.exposure));
        }
        if !(64..=8192).contains(&self.shadow_map_size) {
            return Err(format!("shadow map size {} is outside 64..=8192", self.shadow_map_size));
        }
        Ok(())
    }
}

/// A rendered pair and what it was made from.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The visible image.
    pub visible: RgbImage,
    /// The IR image, 14-bit counts.
    pub infrared: Grey16Image,
    /// Fraction of each output pixel the target covers (0–1), row-major.
    pub coverage: Vec<f32>,
    /// Temperature of each thermal node, kelvin.
    pub temperatures: Vec<f64>,
}

/// A triangle in the camera frame, ready to shade.
#[derive(Debug, Clone, Copy)]
struct Facet {
    corners: [[f64; 3]; 3],
    /// Unit geometric normal (from the winding).
    normal: [f64; 3],
    /// Vertex normals, for smooth facets.
    vertex_normals: [[f64; 3]; 3],
    smooth: bool,
    material: usize,
    /// Index of its triangle in the renderer's mesh.
    triangle: u32,
    /// Index of its object in the renderer's objects.
    part: u16,
    /// Barycentric helpers: `e1, e2` and `1 / (d00·d11 − d01²)`.
    e1: [f64; 3],
    e2: [f64; 3],
    d00: f64,
    d01: f64,
    d11: f64,
    inv_den: f64,
}

impl Facet {
    fn shading_normal(&self, p: [f64; 3]) -> [f64; 3] {
        if !self.smooth {
            return self.normal;
        }
        let d = sub(p, self.corners[0]);
        let (d20, d21) = (dot(d, self.e1), dot(d, self.e2));
        let b1 = (self.d11 * d20 - self.d01 * d21) * self.inv_den;
        let b2 = (self.d00 * d21 - self.d01 * d20) * self.inv_den;
        let b0 = 1.0 - b1 - b2;
        let [n0, n1, n2] = self.vertex_normals;
        let n = normalize(add(add(scale(n0, b0), scale(n1, b1)), scale(n2, b2)));
        // Keep the interpolated normal on the geometric normal's side.
        if dot(n, self.normal) < 0.0 { scale(n, -1.0) } else { n }
    }
}

/// Where one object lies in the renderer's mesh.
#[derive(Debug, Clone)]
struct Part {
    vertices: Range<usize>,
    triangles: Range<usize>,
    /// Bounding radius about its body origin, metres.
    radius: f64,
}

/// Renders pairs of one target (or of several objects) with fixed settings.
#[derive(Debug, Clone)]
pub struct Renderer {
    /// Every object's mesh, concatenated in object order.
    mesh: Mesh,
    settings: RenderSettings,
    radius: f64,
    objects: Vec<ObjectModel>,
    parts: Vec<Part>,
    /// Body-frame area of each triangle, m².
    areas: Vec<f64>,
    /// 12-bit linear → 8-bit sRGB.
    srgb: Vec<u8>,
    /// Normalised 1-D Gaussian of the IR blur (centre first).
    blur: Vec<f64>,
}

/// Sample points of a facet for its sunlit fraction (barycentric).
const FACET_SAMPLES: [[f64; 3]; 7] = [
    [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
    [2.0 / 3.0, 1.0 / 6.0, 1.0 / 6.0],
    [1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0],
    [1.0 / 6.0, 1.0 / 6.0, 2.0 / 3.0],
    [1.0 / 6.0, 5.0 / 12.0, 5.0 / 12.0],
    [5.0 / 12.0, 1.0 / 6.0, 5.0 / 12.0],
    [5.0 / 12.0, 5.0 / 12.0, 1.0 / 6.0],
];

/// The sRGB transfer function on `[0, 1]`.
fn srgb_encode(x: f64) -> f64 {
    if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * libm::pow(x, 1.0 / 2.4) - 0.055 }
}

/// The 8-bit sRGB code of a linear value on `[0, 1]`.
pub(crate) fn srgb_code(x: f64) -> u8 {
    libm::round(255.0 * srgb_encode(x.clamp(0.0, 1.0))) as u8
}

/// The linear value of an 8-bit sRGB code.
pub(crate) fn srgb_decode(code: u8) -> f64 {
    let y = f64::from(code) / 255.0;
    if y <= 0.040_45 { y / 12.92 } else { libm::pow((y + 0.055) / 1.055, 2.4) }
}

impl Renderer {
    /// A renderer of `mesh` (validated here) with `settings`: one object,
    /// id 1, named "target", [`DEFAULT_REGIONS`] surface regions.
    pub fn new(mesh: Mesh, settings: RenderSettings) -> Result<Self, MeshError> {
        mesh.validate()?;
        let part = Part { vertices: 0..mesh.positions.len(), triangles: 0..mesh.triangles.len(), radius: 0.0 };
        let object =
            ObjectModel::from_valid_mesh(SPACECRAFT_ID, "target", mesh.clone(), Symmetry::None, DEFAULT_REGIONS);
        Ok(Self::build(mesh, vec![object], vec![part], settings))
    }

    /// A renderer of several objects, the first the primary target (whose
    /// pose the labels give): each keeps its id, its body frame and its
    /// materials. Errors: no objects, two with one id, more than 65 535.
    pub fn with_objects(objects: Vec<ObjectModel>, settings: RenderSettings) -> Result<Self, RenderError> {
        if objects.is_empty() || objects.len() > usize::from(u16::MAX) {
            return Err(RenderError::Settings(format!("{} objects: 1 to 65535 are supported", objects.len())));
        }
        for (i, o) in objects.iter().enumerate() {
            if objects[..i].iter().any(|p| p.id() == o.id()) {
                return Err(RenderError::Settings(format!("two objects have the id {}", o.id())));
            }
        }
        let mut mesh = Mesh::default();
        let mut parts = Vec::with_capacity(objects.len());
        for o in &objects {
            let m = o.mesh();
            let (v0, m0, n0, t0) =
                (mesh.positions.len() as u32, mesh.materials.len() as u32, mesh.node_count, mesh.triangles.len());
            mesh.positions.extend_from_slice(&m.positions);
            mesh.normals.extend_from_slice(&m.normals);
            mesh.materials.extend(m.materials.iter().cloned());
            mesh.node_count += m.node_count;
            mesh.triangles.extend(m.triangles.iter().map(|t| super::mesh::Triangle {
                vertices: t.vertices.map(|v| v + v0),
                material: t.material + m0,
                node: t.node + n0,
                smooth: t.smooth,
            }));
            parts.push(Part {
                vertices: v0 as usize..mesh.positions.len(),
                triangles: t0..mesh.triangles.len(),
                radius: 0.0,
            });
        }
        mesh.validate().map_err(RenderError::Mesh)?;
        Ok(Self::build(mesh, objects, parts, settings))
    }

    fn build(mesh: Mesh, objects: Vec<ObjectModel>, mut parts: Vec<Part>, settings: RenderSettings) -> Self {
        for (part, object) in parts.iter_mut().zip(&objects) {
            part.radius = object.mesh().bounding_radius();
        }
        let areas = mesh
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                0.5 * dot(cross(sub(b, a), sub(c, a)), cross(sub(b, a), sub(c, a))).sqrt()
            })
            .collect();
        let srgb = (0..=ADC_MAX as u32).map(|dn| srgb_code(f64::from(dn) / ADC_MAX)).collect();
        let sigma = (settings.infrared.blur_sigma_px * f64::from(settings.width) / 640.0).max(1e-3);
        let reach = libm::ceil(3.0 * sigma) as usize;
        let mut blur: Vec<f64> =
            (0..=reach).map(|i| libm::exp(-0.5 * (i as f64 / sigma) * (i as f64 / sigma))).collect();
        let total = blur.first().copied().unwrap_or(1.0) + 2.0 * blur.iter().skip(1).sum::<f64>();
        blur.iter_mut().for_each(|w| *w /= total);
        let radius = parts.first().map_or(0.0, |p| p.radius);
        Self { radius, mesh, settings, objects, parts, areas, srgb, blur }
    }

    /// The settings.
    #[must_use]
    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }

    /// The target.
    #[must_use]
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// Bounding radius of the target (the first object) about its body
    /// origin, metres.
    #[must_use]
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The objects, in the order [`Renderer::render_objects`] takes poses.
    #[must_use]
    pub fn objects(&self) -> &[ObjectModel] {
        &self.objects
    }

    /// Bounding radius of each object about its body origin, metres.
    #[must_use]
    pub fn radii(&self) -> Vec<f64> {
        self.parts.iter().map(|p| p.radius).collect()
    }

    /// Renders `scene`: the first object at `scene.pose`, alone.
    #[must_use]
    pub fn render(&self, scene: &Scene) -> Frame {
        self.render_objects(scene, &[Some(scene.pose)])
    }

    /// Renders `scene` with object `k` at `poses[k]` (absent where `None`
    /// or past the end); `scene.pose` is not used. Lighting, stars and noise
    /// come from `scene`.
    #[must_use]
    pub fn render_objects(&self, scene: &Scene, poses: &[Option<Pose>]) -> Frame {
        let facets = self.facets(poses);
        let (centre, radius, size) = self.shadow_extent(poses);
        let shadow = ShadowMap::new(facets.iter().map(|f| f.corners), scene.sun, centre, radius, size);
        let temperatures = self.temperatures(scene, &facets, &shadow);
        let radiance: Vec<f64> = self
            .mesh
            .triangles
            .iter()
            .map(|t| {
                let eps = self.mesh.materials.get(t.material as usize).map_or(1.0, |m| m.emittance);
                eps * band_radiance(temperatures.get(t.node as usize).copied().unwrap_or(3.0))
            })
            .collect();

        let s = self.settings;
        let (ss, w, h) = (s.supersample as usize, s.width as usize, s.height as usize);
        let camera_ss = s.camera().resampled(s.width * s.supersample, s.height * s.supersample);
        let (sw, sh) = (w * ss, h * ss);
        let (ids, keys) = self.rasterize_camera(&facets, &camera_ss, sw, sh);

        let mut signal = vec![[0.0f64; 3]; w * h];
        let mut ir_radiance = vec![0.0f64; w * h];
        let mut coverage = vec![0.0f32; w * h];
        let inv_samples = 1.0 / (ss * ss) as f64;
        let light = s.exposure * scene.visible_light;
        let (fx, fy, cx, cy) =
            (f64::from(camera_ss.fx), f64::from(camera_ss.fy), f64::from(camera_ss.cx), f64::from(camera_ss.cy));
        for y in 0..h {
            for x in 0..w {
                let mut rgb = [0.0; 3];
                let mut ir = 0.0;
                let mut hits = 0u32;
                for sy in 0..ss {
                    for sx in 0..ss {
                        let (px, py) = (x * ss + sx, y * ss + sy);
                        let i = py * sw + px;
                        let Some(&id) = ids.get(i) else { continue };
                        if id == u32::MAX {
                            continue;
                        }
                        let Some(facet) = facets.get(id as usize) else { continue };
                        hits += 1;
                        ir += radiance.get(facet.triangle as usize).copied().unwrap_or(0.0);
                        if light > 0.0 {
                            let inv_z = keys.get(i).copied().unwrap_or(1.0);
                            let ray = [(px as f64 + 0.5 - cx) / fx, (py as f64 + 0.5 - cy) / fy, 1.0];
                            let p = scale(ray, 1.0 / inv_z);
                            let c = self.shade(facet, p, scene, &shadow);
                            for k in 0..3 {
                                rgb[k] += c[k];
                            }
                        }
                    }
                }
                let o = y * w + x;
                signal[o] = rgb.map(|v| v * light * inv_samples);
                ir_radiance[o] = ir * inv_samples;
                coverage[o] = (f64::from(hits) * inv_samples) as f32;
            }
        }
        if s.stars {
            self.add_stars(scene, &coverage, &mut signal);
        }
        let visible = self.expose(scene, &signal);
        let infrared = self.infrared_counts(scene, &ir_radiance);
        Frame { visible, infrared, coverage, temperatures }
    }

    /// The per-pixel ground truth of object `k` at `poses[k]` (absent where
    /// `None` or past the end), on the stored grid: the output size divided
    /// by `factor` (the `--downscale`), through the stored camera. Each
    /// label is that of the surface seen through the stored pixel's centre
    /// (point-sampled, never averaged: the centre of the `factor × factor`
    /// block the stored visible pixel averages).
    #[must_use]
    pub fn ground_truth(&self, poses: &[Option<Pose>], factor: u32) -> GroundTruth {
        let s = self.settings;
        let f = factor.max(1);
        let (gw, gh) = (s.width / f, s.height / f);
        let (w, h) = (gw as usize, gh as usize);
        let camera = s.camera().resampled(gw, gh);
        let (fx, fy, cx, cy) = (f64::from(camera.fx), f64::from(camera.fy), f64::from(camera.cx), f64::from(camera.cy));
        let facets = self.facets(poses);
        let (ids, keys) = self.rasterize_camera(&facets, &camera, w, h);
        // Per object: R and t in f64, exactly the rendered f32 pose.
        let frames: Vec<Option<Rigid64>> = (0..self.parts.len())
            .map(|k| {
                poses
                    .get(k)
                    .copied()
                    .flatten()
                    .map(|p| (p.euler.to_matrix().map(|row| row.map(f64::from)), p.translation.map(f64::from)))
            })
            .collect();
        let mut truth = GroundTruth::empty(gw, gh);
        let mut visible = vec![0u64; self.parts.len()];
        let mut boxes: Vec<Option<[u32; 4]>> = vec![None; self.parts.len()];
        for (i, &id) in ids.iter().enumerate() {
            let Some(facet) = facets.get(id as usize) else { continue };
            let k = usize::from(facet.part);
            let (Some(Some((r, t))), Some(object)) = (frames.get(k), self.objects.get(k)) else { continue };
            let (x, y) = (i % w, i / w);
            let ray = [(x as f64 + 0.5 - cx) / fx, (y as f64 + 0.5 - cy) / fy, 1.0];
            // The ray's hit on the facet's plane; 1/z where it grazes.
            let along = dot(facet.normal, ray);
            let depth = if along.abs() > 1e-9 {
                dot(facet.normal, facet.corners[0]) / along
            } else {
                1.0 / keys.get(i).copied().unwrap_or(1.0).max(1e-12)
            };
            let d = sub(scale(ray, depth), *t);
            let body = [0, 1, 2].map(|c| r[0][c] * d[0] + r[1][c] * d[1] + r[2][c] * d[2]);
            truth.mask[i] = object.id();
            truth.xyz[i] = body.map(|v| v as f32);
            truth.regions[i] = nearest_keypoint(object.keypoints(), body);
            visible[k] += 1;
            let (x, y) = (x as u32, y as u32);
            boxes[k] = Some(match boxes[k] {
                None => [x, y, x + 1, y + 1],
                Some([x0, y0, x1, y1]) => [x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1)],
            });
        }
        let mut alone = vec![false; w * h];
        for (k, (part, object)) in self.parts.iter().zip(&self.objects).enumerate() {
            let (Some(Some(pose)), Some(Some((r, t)))) = (poses.get(k), frames.get(k)) else { continue };
            alone.iter_mut().for_each(|c| *c = false);
            for facet in facets.iter().filter(|f| usize::from(f.part) == k) {
                rasterize_facet(facet, &camera, w, h, |i, _| alone[i] = true);
            }
            let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for p in self.mesh.positions.get(part.vertices.clone()).unwrap_or_default() {
                let q = add([dot(r[0], *p), dot(r[1], *p), dot(r[2], *p)], *t);
                if q[2] >= NEAR_M {
                    let (u, v) = (fx * q[0] / q[2] + cx, fy * q[1] / q[2] + cy);
                    lo = [lo[0].min(u), lo[1].min(v)];
                    hi = [hi[0].max(u), hi[1].max(v)];
                }
            }
            truth.objects.push(ObjectTruth {
                id: object.id(),
                pose: *pose,
                visible_pixels: visible[k],
                amodal_pixels: alone.iter().filter(|&&c| c).count() as u64,
                visible_box: boxes[k],
                amodal_box: (lo[0] <= hi[0]).then_some([lo[0], lo[1], hi[0], hi[1]]),
            });
        }
        truth
    }

    /// The shadow map's centre, radius and size for `poses`: the present
    /// object's own when there is one, else a sphere around all of them
    /// with texels no larger than for the largest alone (up to 4096 a side).
    fn shadow_extent(&self, poses: &[Option<Pose>]) -> ([f64; 3], f64, usize) {
        let size = self.settings.shadow_map_size as usize;
        let present: Vec<([f64; 3], f64)> = self
            .parts
            .iter()
            .zip(poses)
            .filter_map(|(part, pose)| pose.map(|p| (p.translation.map(f64::from), part.radius)))
            .collect();
        match present.as_slice() {
            [] => ([0.0; 3], self.radius, size),
            [(centre, radius)] => (*centre, *radius, size),
            _ => {
                let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
                for (c, r) in &present {
                    for k in 0..3 {
                        lo[k] = lo[k].min(c[k] - r);
                        hi[k] = hi[k].max(c[k] + r);
                    }
                }
                let centre = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
                let radius =
                    present.iter().map(|(c, r)| dot(sub(*c, centre), sub(*c, centre)).sqrt() + r).fold(0.0, f64::max);
                let largest = present.iter().map(|p| p.1).fold(1e-9, f64::max);
                let scaled = libm::ceil(size as f64 * radius / largest)
                    .clamp(size as f64, MAX_SCENE_SHADOW_MAP.max(size as f64));
                (centre, radius, scaled as usize)
            }
        }
    }

    /// The present objects' triangles in the camera frame, in mesh order.
    fn facets(&self, poses: &[Option<Pose>]) -> Vec<Facet> {
        let mut facets = Vec::with_capacity(self.mesh.triangles.len());
        for (part_index, (part, pose)) in self.parts.iter().zip(poses).enumerate() {
            let Some(pose) = pose else { continue };
            self.part_facets(part_index as u16, part, pose, &mut facets);
        }
        facets
    }

    /// Object `part_index`'s triangles at `pose`, appended to `facets`.
    fn part_facets(&self, part_index: u16, part: &Part, pose: &Pose, facets: &mut Vec<Facet>) {
        let r = pose.euler.to_matrix().map(|row| row.map(f64::from));
        let t = pose.translation.map(f64::from);
        let rotate = |p: [f64; 3]| [dot(r[0], p), dot(r[1], p), dot(r[2], p)];
        let v0 = part.vertices.start;
        let vertices = self.mesh.positions.get(part.vertices.clone()).unwrap_or_default();
        let positions: Vec<[f64; 3]> = vertices.iter().map(|&p| add(rotate(p), t)).collect();
        let vertex_normals = self.mesh.normals.get(part.vertices.clone()).unwrap_or_default();
        let normals: Vec<[f64; 3]> = vertex_normals.iter().map(|&n| normalize(rotate(n))).collect();
        let triangles = self.mesh.triangles.get(part.triangles.clone()).unwrap_or_default();
        facets.extend(triangles.iter().enumerate().map(|(k, tri)| {
            let local = |v: u32| (v as usize).wrapping_sub(v0);
            let corners = tri.vertices.map(|v| positions.get(local(v)).copied().unwrap_or([0.0; 3]));
            let vertex_normals = tri.vertices.map(|v| normals.get(local(v)).copied().unwrap_or([0.0; 3]));
            let e1 = sub(corners[1], corners[0]);
            let e2 = sub(corners[2], corners[0]);
            let (d00, d01, d11) = (dot(e1, e1), dot(e1, e2), dot(e2, e2));
            let den = d00 * d11 - d01 * d01;
            Facet {
                corners,
                normal: normalize(cross(e1, e2)),
                vertex_normals,
                smooth: tri.smooth,
                material: tri.material as usize,
                triangle: (part.triangles.start + k) as u32,
                part: part_index,
                e1,
                e2,
                d00,
                d01,
                d11,
                inv_den: if den.abs() > 1e-300 { 1.0 / den } else { 0.0 },
            }
        }));
    }

    /// Steady-state temperature of each thermal node (see `thermal`).
    fn temperatures(&self, scene: &Scene, facets: &[Facet], shadow: &ShadowMap) -> Vec<f64> {
        let mut sums = vec![NodeSums::default(); self.mesh.node_count as usize];
        // Written out: `powi`'s order of multiplications is unspecified.
        let t2 = INTERIOR_TEMPERATURE_K * INTERIOR_TEMPERATURE_K;
        let interior = STEFAN_BOLTZMANN * t2 * t2;
        for facet in facets {
            let Some(tri) = self.mesh.triangles.get(facet.triangle as usize) else { continue };
            let area = self.areas.get(facet.triangle as usize).copied().unwrap_or(0.0);
            let Some(m) = self.mesh.materials.get(tri.material as usize) else { continue };
            let Some(node) = sums.get_mut(tri.node as usize) else { continue };
            let facing = |d: [f64; 3]| {
                let c = dot(facet.normal, d);
                if m.two_sided { c.abs() } else { c.max(0.0) }
            };
            let sun_cos = facing(scene.sun);
            let lit = if sun_cos > 0.0 {
                let [a, b, c] = facet.corners;
                let total: f64 = FACET_SAMPLES
                    .iter()
                    .map(|w| shadow.lit(add(add(scale(a, w[0]), scale(b, w[1])), scale(c, w[2])), facet.normal))
                    .sum();
                total / FACET_SAMPLES.len() as f64
            } else {
                0.0
            };
            let mut absorbed = m.absorptance * SOLAR_CONSTANT * lit * sun_cos;
            if let Some(earth) = scene.earth {
                let c = facing(earth.direction);
                absorbed += m.absorptance * SOLAR_CONSTANT * earth.albedo * c + m.emittance * earth.ir_flux * c;
            }
            absorbed += m.internal_coupling * interior;
            let sides = if m.two_sided { 2.0 } else { 1.0 };
            node.absorbed += area * absorbed;
            node.emitting_area += area * (m.emittance * sides + m.internal_coupling);
        }
        sums.iter().map(NodeSums::temperature).collect()
    }

    /// Nearest facet id (`u32::MAX` for none) and `1/z` of each sample.
    fn rasterize_camera(&self, facets: &[Facet], camera: &Camera, sw: usize, sh: usize) -> (Vec<u32>, Vec<f64>) {
        let mut ids = vec![u32::MAX; sw * sh];
        let mut keys = vec![0.0f64; sw * sh];
        for (id, facet) in facets.iter().enumerate() {
            rasterize_facet(facet, camera, sw, sh, |i, key| {
                if key > keys[i] {
                    keys[i] = key;
                    ids[i] = id as u32;
                }
            });
        }
        (ids, keys)
    }

    /// Linear visible signal (before exposure and light scale) of point `p`.
    fn shade(&self, facet: &Facet, p: [f64; 3], scene: &Scene, shadow: &ShadowMap) -> [f64; 3] {
        let Some(m) = self.mesh.materials.get(facet.material) else { return [0.0; 3] };
        let view = normalize(scale(p, -1.0));
        let mut n = facet.shading_normal(p);
        let mut geometric = facet.normal;
        if dot(geometric, view) < 0.0 {
            // The camera sees this face from behind: shade the side it sees.
            geometric = scale(geometric, -1.0);
            n = scale(n, -1.0);
        }
        let s = scene.sun;
        let n_dot_s = dot(n, s);
        let lit = if n_dot_s > 0.0 && dot(geometric, s) > 0.0 { shadow.lit(p, geometric) } else { 0.0 };
        let mut diffuse = lit * n_dot_s.max(0.0);
        if let Some(earth) = scene.earth {
            diffuse += earth.albedo * dot(n, earth.direction).max(0.0);
        }
        let mut specular = 0.0;
        if lit > 0.0 {
            let half = normalize(add(s, view));
            let n_dot_h = dot(n, half);
            if n_dot_h > 0.0 {
                specular = lit * (m.shininess + 8.0) / 8.0 * libm::pow(n_dot_h, m.shininess) * n_dot_s;
            }
        }
        [0, 1, 2].map(|k| m.diffuse[k] * diffuse + m.specular[k] * specular)
    }

    /// Adds the star field (its own stream) where the target does not cover.
    fn add_stars(&self, scene: &Scene, coverage: &[f32], signal: &mut [[f64; 3]]) {
        let s = self.settings;
        let (w, h) = (s.width as usize, s.height as usize);
        let mut rng = scene.key.rng(Purpose::Stars);
        let count = libm::round(STARS_PER_640X512 * (w * h) as f64 / (640.0 * 512.0)) as usize;
        for _ in 0..count {
            let u = rng.uniform() * w as f64;
            let v = rng.uniform() * h as f64;
            let magnitude = rng.uniform_in(0.0, 6.0);
            let tint = rng.uniform();
            let flux = 0.3 * libm::pow(10.0, -0.4 * magnitude) * s.exposure;
            let colour = [0.9 + 0.2 * tint, 1.0, 1.1 - 0.2 * tint];
            let (fx, fy) = (u - 0.5, v - 0.5);
            let (x0, y0) = (libm::floor(fx), libm::floor(fy));
            let (tx, ty) = (fx - x0, fy - y0);
            for (dx, dy, wgt) in
                [(0, 0, (1.0 - tx) * (1.0 - ty)), (1, 0, tx * (1.0 - ty)), (0, 1, (1.0 - tx) * ty), (1, 1, tx * ty)]
            {
                let (xi, yi) = (x0 as i64 + dx, y0 as i64 + dy);
                if xi < 0 || yi < 0 || xi >= w as i64 || yi >= h as i64 {
                    continue;
                }
                let o = yi as usize * w + xi as usize;
                let open = 1.0 - f64::from(coverage.get(o).copied().unwrap_or(1.0));
                if let Some(px) = signal.get_mut(o) {
                    for k in 0..3 {
                        px[k] += flux * colour[k] * wgt * open;
                    }
                }
            }
        }
    }

    /// Sensor: electrons, noise, 12-bit ADC, sRGB to 8 bits.
    fn expose(&self, scene: &Scene, signal: &[[f64; 3]]) -> RgbImage {
        let s = self.settings;
        let mut image = RgbImage::new(s.width, s.height);
        let mut rng = scene.key.rng(Purpose::VisibleNoise);
        for (out, px) in image.data.chunks_exact_mut(3).zip(signal) {
            for (o, &v) in out.iter_mut().zip(px) {
                let mut e = v.max(0.0) * FULL_WELL_E;
                if s.visible_noise {
                    e += (e + READ_NOISE_E * READ_NOISE_E).sqrt() * rng.normal();
                }
                let dn = libm::round(e / FULL_WELL_E * ADC_MAX).clamp(0.0, ADC_MAX) as usize;
                *o = self.srgb.get(dn).copied().unwrap_or(255);
            }
        }
        image
    }

    /// Blur, NETD noise and 14-bit counts.
    fn infrared_counts(&self, scene: &Scene, radiance: &[f64]) -> Grey16Image {
        let s = self.settings;
        let (w, h) = (s.width as usize, s.height as usize);
        let blurred = separable_blur(radiance, w, h, &self.blur);
        let cal = s.infrared;
        let sigma = cal.noise_counts();
        let mut rng = scene.key.rng(Purpose::InfraredNoise);
        let mut image = Grey16Image::new(s.width, s.height);
        for (out, &l) in image.data.iter_mut().zip(&blurred) {
            let noise = if s.infrared_noise { sigma * rng.normal() / cal.gain } else { 0.0 };
            *out = cal.counts(l + noise);
        }
        image
    }
}

/// The 1-based index of the keypoint nearest to `p` (the first of equals);
/// 0 when there are none.
fn nearest_keypoint(keypoints: &[[f64; 3]], p: [f64; 3]) -> u16 {
    let mut best = (0u16, f64::INFINITY);
    for (k, &q) in keypoints.iter().enumerate() {
        let d = dot(sub(p, q), sub(p, q));
        if d < best.1 {
            best = ((k + 1).min(usize::from(u16::MAX)) as u16, d);
        }
    }
    best.0
}

/// Calls `covered(sample, 1/z)` for every sample of a `sw × sh` image
/// through `camera` that the facet's part in front of the near plane covers.
fn rasterize_facet(facet: &Facet, camera: &Camera, sw: usize, sh: usize, mut covered: impl FnMut(usize, f64)) {
    let (poly, n) = clip_near(facet.corners, NEAR_M);
    if n < 3 {
        return;
    }
    let mut screen = [[0.0; 3]; 4];
    for (k, p) in poly.iter().take(n).enumerate() {
        let Some([u, v]) = camera.project([p[0] as f32, p[1] as f32, p[2] as f32]) else { continue };
        screen[k] = [f64::from(u), f64::from(v), 1.0 / p[2]];
    }
    for k in 1..n - 1 {
        rasterize(sw, sh, [screen[0], screen[k], screen[k + 1]], &mut covered);
    }
}

/// A symmetric separable blur with clamped edges; `kernel[0]` is the centre.
fn separable_blur(src: &[f64], w: usize, h: usize, kernel: &[f64]) -> Vec<f64> {
    let reach = kernel.len().saturating_sub(1) as i64;
    let at = |i: i64, n: usize| i.clamp(0, n as i64 - 1) as usize;
    let mut rows = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut sum = 0.0;
            for d in -reach..=reach {
                let k = kernel.get(d.unsigned_abs() as usize).copied().unwrap_or(0.0);
                sum += k * src.get(y * w + at(x as i64 + d, w)).copied().unwrap_or(0.0);
            }
            rows[y * w + x] = sum;
        }
    }
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut sum = 0.0;
            for d in -reach..=reach {
                let k = kernel.get(d.unsigned_abs() as usize).copied().unwrap_or(0.0);
                sum += k * rows.get(at(y as i64 + d, h) * w + x).copied().unwrap_or(0.0);
            }
            out[y * w + x] = sum;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_codes_round_trip_and_the_blur_keeps_the_mean() {
        for code in 0..=255u8 {
            assert_eq!(srgb_code(srgb_decode(code)), code);
        }
        let kernel = [0.4, 0.2, 0.1];
        let mut img = vec![0.0; 9 * 7];
        img[3 * 9 + 4] = 1.0;
        let out = separable_blur(&img, 9, 7, &kernel);
        assert!((out.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((out[3 * 9 + 4] - 0.16).abs() < 1e-12);
        assert!((out[3 * 9 + 5] - 0.08).abs() < 1e-12);
    }
}
