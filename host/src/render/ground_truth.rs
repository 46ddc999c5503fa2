//! Per-pixel and per-object ground truth for the implicit-pose family
//! (GDR-Net style): instance mask, model-coordinate map, surface-region map,
//! boxes and visibility, made by [`super::Renderer::ground_truth`].
//!
//! **Grid.** The maps have the stored images' size (the render size divided
//! by `--downscale`) and camera (`manifest.json`'s `camera`). Each label is
//! that of the surface seen through the stored pixel's centre: point
//! sampled, never averaged, so a label is always one object's and an XYZ is
//! always a point on it. Occlusion is decided by the same z-buffer as the
//! images.
//!
//! **Files** (`DIR/…/NNNNNN.png`, one per pair, beside `visible/`):
//!
//! - `mask/`: 16-bit greyscale PNG; 0 background, else the object id
//!   (`manifest.json`'s `objects`) of the visible surface.
//! - `xyz/`: 16-bit RGB PNG; the visible surface point in its object's body
//!   frame, channel `c` holding coordinate `c` as
//!   `metres = (code − 32768) × scale_m` (`scale_m` in the manifest's
//!   `ground_truth.xyz`, a power of two: 2⁻¹⁴ m ≈ 61 µm for every built-in
//!   object), codes `1..=65535`; all three channels are 0 where the mask is 0.
//! - `srm/`: 16-bit greyscale PNG; 0 background, else the 1-based index of
//!   the nearest of the object's surface keypoints (`srm_keypoints_m` in the
//!   manifest, farthest-point sampled, see [`super::objects`]).
//! - `objects.csv`: one row per object present in a pair (see
//!   [`OBJECTS_HEADER`]): its pose (t in mm and Euler angles in degrees as
//!   in `labels.csv`, and `R` row by row), visible and amodal pixel counts,
//!   their ratio, the visible box (from the mask) and the amodal box (the
//!   projected model).
//! - `models/obj_NNNNNN.ply`: each object's distinct vertices and triangles
//!   (ASCII PLY, metres, body frame): the points for ADD / ADD-S.
//!
//! **Boxes.** The visible box `vis_x0 vis_y0 vis_x1 vis_y1` is in whole
//! pixels, `x1`, `y1` exclusive: the mask's pixels of the object are
//! `x0 ≤ x < x1`, `y0 ≤ y < y1` (empty fields when none is visible). The
//! amodal box is the bounding box of the projected model points in pixel
//! coordinates (pixel centres at integer + 0.5), not clipped to the image.
//! **Visibility.** `amodal_px` counts the pixels whose centre the object
//! covers when drawn alone (inside the image), `visible_px` those it has in
//! the mask; `visible_fraction = visible_px / amodal_px` (0 when it is out of
//! view) is 1 for an unoccluded object, and `1 − visible_fraction` is the
//! share of it the other objects hide.

use orbpose_core::pose::Pose;

use super::image::{Grey16Image, Rgb16Image};
use super::objects::ObjectModel;

/// The header row of `objects.csv`.
pub const OBJECTS_HEADER: &str = "index,object_id,object,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg,\
r11,r12,r13,r21,r22,r23,r31,r32,r33,visible_px,amodal_px,visible_fraction,\
vis_x0,vis_y0,vis_x1,vis_y1,amodal_x0,amodal_y0,amodal_x1,amodal_y1";

/// What one object shows in one pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectTruth {
    /// Its id.
    pub id: u16,
    /// Its pose (`p_cam = R·p_body + t`).
    pub pose: Pose,
    /// Pixels of it in the mask.
    pub visible_pixels: u64,
    /// Pixels it covers drawn alone, inside the image.
    pub amodal_pixels: u64,
    /// `[x0, y0, x1, y1]` of its mask pixels, `x1`, `y1` exclusive.
    pub visible_box: Option<[u32; 4]>,
    /// `[u_min, v_min, u_max, v_max]` of its projected model points, pixels.
    pub amodal_box: Option<[f64; 4]>,
}

impl ObjectTruth {
    /// `visible_pixels / amodal_pixels` (0 when it covers nothing).
    #[must_use]
    pub fn visible_fraction(&self) -> f64 {
        if self.amodal_pixels == 0 { 0.0 } else { self.visible_pixels as f64 / self.amodal_pixels as f64 }
    }
}

/// The ground truth of one pair on the stored grid.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Object id per pixel (0: background), row-major.
    pub mask: Vec<u16>,
    /// Body-frame point per pixel, metres (0 where the mask is 0).
    pub xyz: Vec<[f32; 3]>,
    /// Surface region per pixel (1-based; 0 where the mask is 0).
    pub regions: Vec<u16>,
    /// Each present object, in the renderer's order.
    pub objects: Vec<ObjectTruth>,
}

impl GroundTruth {
    /// All background.
    #[must_use]
    pub fn empty(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Self { width, height, mask: vec![0; n], xyz: vec![[0.0; 3]; n], regions: vec![0; n], objects: Vec::new() }
    }

    /// The instance mask as a 16-bit image.
    #[must_use]
    pub fn mask_image(&self) -> Grey16Image {
        Grey16Image { width: self.width, height: self.height, data: self.mask.clone() }
    }

    /// The surface-region map as a 16-bit image.
    #[must_use]
    pub fn regions_image(&self) -> Grey16Image {
        Grey16Image { width: self.width, height: self.height, data: self.regions.clone() }
    }

    /// The model-coordinate map in `encoding`.
    #[must_use]
    pub fn xyz_image(&self, encoding: XyzEncoding) -> Rgb16Image {
        let mut image = Rgb16Image::new(self.width, self.height);
        for ((out, p), &id) in image.data.chunks_exact_mut(3).zip(&self.xyz).zip(&self.mask) {
            if id != 0 {
                for (o, &v) in out.iter_mut().zip(p) {
                    *o = encoding.code(f64::from(v));
                }
            }
        }
        image
    }
}

/// How `xyz/` PNGs hold metres: `metres = (code − 32768) × scale_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XyzEncoding {
    /// Metres per code step (a power of two).
    pub scale_m: f64,
}

impl XyzEncoding {
    /// The finest power-of-two step, at most 2⁻¹⁴ m, that codes every
    /// vertex of `objects` within `1..=65535`.
    #[must_use]
    pub fn for_objects(objects: &[ObjectModel]) -> Self {
        let extent = objects.iter().flat_map(|o| o.points().iter().flatten()).fold(0.0f64, |m, v| m.max(v.abs()));
        let mut scale_m = libm::ldexp(1.0, -14);
        while extent / scale_m > 32_000.0 {
            scale_m *= 2.0;
        }
        Self { scale_m }
    }

    /// The code of `metres` (clamped to `1..=65535`).
    #[must_use]
    pub fn code(&self, metres: f64) -> u16 {
        (libm::round(metres / self.scale_m) + 32768.0).clamp(1.0, 65535.0) as u16
    }

    /// The metres of `code`.
    #[must_use]
    pub fn metres(&self, code: u16) -> f64 {
        (f64::from(code) - 32768.0) * self.scale_m
    }
}

/// The `objects.csv` row (no newline) of `object` (named `name`) in pair
/// `index`.
#[must_use]
pub fn object_row(index: u64, name: &str, object: &ObjectTruth) -> String {
    let pose = object.pose;
    let [x, y, z] = pose.translation.map(|v| f64::from(v) * 1000.0);
    let e = pose.euler;
    let [rx, ry, rz] = [e.rx, e.ry, e.rz].map(|a| f64::from(a).to_degrees());
    let r = e.to_matrix();
    let matrix: Vec<String> = r.iter().flatten().map(|v| format!("{v:.7}")).collect();
    let visible_box =
        object.visible_box.map_or_else(|| ",,,".to_owned(), |b| format!("{},{},{},{}", b[0], b[1], b[2], b[3]));
    let amodal_box = object
        .amodal_box
        .map_or_else(|| ",,,".to_owned(), |b| format!("{:.2},{:.2},{:.2},{:.2}", b[0], b[1], b[2], b[3]));
    format!(
        "{index},{},{name},{x:.3},{y:.3},{z:.3},{rx:.5},{ry:.5},{rz:.5},{},{},{},{:.5},{visible_box},{amodal_box}",
        object.id,
        matrix.join(","),
        object.visible_pixels,
        object.amodal_pixels,
        object.visible_fraction()
    )
}

/// The manifest's `ground_truth` section.
#[must_use]
pub fn manifest_section(encoding: XyzEncoding, regions: usize) -> serde_json::Value {
    serde_json::json!({
        "sampling": "each stored pixel is labelled by the surface seen through its centre (point-sampled, never averaged), through the stored camera",
        "mask": { "files": "mask/NNNNNN.png", "encoding": "16-bit greyscale PNG", "values": "0 background, else the object id" },
        "xyz": {
            "files": "xyz/NNNNNN.png",
            "encoding": "16-bit RGB PNG: R, G, B = body-frame x, y, z of the visible surface point",
            "scale_m": encoding.scale_m,
            "offset_code": 32768,
            "metres_from_code": "(code - offset_code) * scale_m",
            "background": "0 in every channel where the mask is 0",
        },
        "srm": {
            "files": "srm/NNNNNN.png",
            "encoding": "16-bit greyscale PNG",
            "values": "0 background, else k in 1..=regions: the nearest of the object's srm_keypoints_m (k-1 indexes that list)",
            "regions": regions,
            "keypoints": "farthest-point sampling of the surface, starting from the sample farthest from the centroid",
        },
        "objects_csv": {
            "file": "objects.csv",
            "header": OBJECTS_HEADER,
            "pose": "p_cam = R p_body + t; t in mm, Euler angles in degrees as in labels.csv, R row by row",
            "visible_box": "whole pixels [x0, x1) x [y0, y1) of the object's mask pixels; empty when none",
            "amodal_box": "bounding box of the projected model points, pixels (centres at integer + 0.5), not clipped",
            "visible_fraction": "visible_px / amodal_px; amodal_px: pixels the object covers drawn alone inside the image",
        },
        "models": { "files": "models/obj_NNNNNN.ply", "encoding": "ASCII PLY, metres, body frame, distinct vertices and triangles" },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xyz_codes_round_trip_to_half_a_step() {
        let e = XyzEncoding { scale_m: libm::ldexp(1.0, -14) };
        for m in [-1.9, -0.25, 0.0, 1e-5, 0.731, 1.99] {
            assert!((e.metres(e.code(m)) - m).abs() <= e.scale_m / 2.0 + 1e-15, "{m}");
        }
        assert_eq!(e.code(0.0), 32768);
        assert_eq!(e.code(-100.0), 1);
        assert_eq!(e.code(100.0), 65535);
    }
}
