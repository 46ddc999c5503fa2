//! Pictures of an evaluation, written as PNG: what `orbpose eval --plots DIR`
//! and `orbpose run --overlay OUT.png` draw.
//!
//! - [`error_histograms`]: the signed error of each axis (x, y, z in mm;
//!   rx, ry, rz in degrees) as a histogram, one panel an axis in a 2 × 3
//!   grid (the VIPE paper's Fig. 11);
//! - [`polar_angles`]: for each Euler axis a polar panel with the true and
//!   the estimated angle of up to [`POLAR_MAX_SAMPLES`] pairs, each pair on
//!   a radius of its own, joined along that radius by the signed error
//!   (Fig. 12/13);
//! - [`image_grid`]: visible / IR / fused images side by side, one row a
//!   pair (Fig. 9);
//! - [`overlay_pose`]: the target's body axes projected into the image with
//!   the camera model, the estimate solid and the truth dashed.
//!
//! Everything is drawn by `plotters` into an in-memory RGB buffer and
//! encoded by [`RgbImage::to_png`], so it needs no system library or font:
//! the text face is DejaVu Sans, shipped in `host/assets/` with its licence
//! and registered with plotters' `ab_glyph` text renderer on first use.
//! Equal inputs give equal bytes.
//!
//! Errors are one-line strings that name the file (or `overlay` for the
//! in-memory [`overlay_pose`]); no input panics.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use orbpose_core::pose::{Camera, Pose};
use plotters::backend::RGBPixel;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::eval::metrics::{Histogram, PoseMetrics, PoseSample, wrap_deg};
use crate::render::RgbImage;

/// DejaVu Sans 2.37 (Bitstream Vera licence, `host/assets/LICENSE`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The family name the font is registered under: plotters' default for
/// axis labels and captions, so every text of a chart finds it.
const FAMILY: &str = "sans-serif";

/// The most pairs [`polar_angles`] draws (the first ones given).
pub const POLAR_MAX_SAMPLES: usize = 16;

/// The most rows [`write_eval_plots`] puts into `fusion-grid.png`.
pub const GRID_MAX_ROWS: usize = 6;

/// The most `overlay-NN.png` files [`write_eval_plots`] writes.
pub const OVERLAY_MAX: usize = 4;

/// Body-axis length for overlays, metres. The default target
/// ([`crate::render::default_spacecraft`]) is a 0.50 × 0.44 × 0.56 m bus with
/// wings to about ±0.73 m, so 0.5 m axes reach just past the bus.
pub const AXIS_LEN_M: f32 = 0.5;

/// The largest picture side, pixels (also bounds every input image).
pub const MAX_SIDE: u32 = 16_384;

/// Segments are clipped to `z ≥ NEAR_M` before projection.
const NEAR_M: f32 = 0.01;

/// Projected segments are clipped to the image grown by this many pixels.
const CLIP_MARGIN_PX: f32 = 16.0;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawError = DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>;

/// Registers the shipped font with plotters, once per process.
fn font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FAMILY, FontStyle::Normal, FONT)
                .map_err(|_| "the shipped DejaVu Sans font is not a valid font".to_owned())
        })
        .clone()
}

fn text(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}

/// `width × height × channels` if both sides are in `1..=MAX_SIDE`.
fn buffer_len(width: u32, height: u32, channels: usize) -> Option<usize> {
    let ok = (1..=MAX_SIDE).contains(&width) && (1..=MAX_SIDE).contains(&height);
    ok.then(|| width as usize * height as usize * channels)
}

/// A white `width × height` canvas handed to `draw`, returned as RGB888.
fn render(
    width: u32,
    height: u32,
    what: &str,
    draw: impl FnOnce(&Area<'_>) -> Result<(), DrawError>,
) -> Result<Vec<u8>, String> {
    let len = buffer_len(width, height, 3).ok_or_else(|| format!("{what}: picture {width}×{height} is too large"))?;
    let mut buf = vec![255u8; len];
    {
        let backend = BitMapBackend::<RGBPixel>::with_buffer_and_format(&mut buf, (width, height))
            .map_err(|e| format!("{what}: cannot draw: {e}"))?;
        let root = backend.into_drawing_area();
        draw(&root).map_err(|e| format!("{what}: cannot draw: {e}"))?;
        root.present().map_err(|e| format!("{what}: cannot draw: {e}"))?;
    }
    Ok(buf)
}

/// Writes an RGB888 image (`3·width·height` bytes, rows first) as an 8-bit
/// RGB PNG.
pub fn write_rgb_png(rgb: &[u8], width: u32, height: u32, path: &Path) -> Result<(), String> {
    let p = path.display();
    if buffer_len(width, height, 3) != Some(rgb.len()) {
        return Err(format!("{p}: {} bytes is not a {width}×{height} RGB image", rgb.len()));
    }
    let png = RgbImage { width, height, data: rgb.to_vec() }.to_png().map_err(|e| format!("{p}: {e}"))?;
    std::fs::write(path, png).map_err(|e| format!("cannot write {p}: {e}"))
}

/// Nearest-neighbour upscale by an integer `factor` of interleaved
/// `channels`-byte pixels; `data` must hold `width·height·channels` bytes.
fn upscale(data: &[u8], width: u32, height: u32, channels: usize, factor: u32) -> Vec<u8> {
    let (w, f) = (width as usize, factor.max(1) as usize);
    let mut out = Vec::with_capacity(data.len() * f * f);
    for row in data.chunks_exact(w * channels).take(height as usize) {
        let wide: Vec<u8> = row.chunks_exact(channels).flat_map(|px| px.repeat(f)).collect();
        for _ in 0..f {
            out.extend_from_slice(&wide);
        }
    }
    out
}

// ---------------------------------------------------------------------------
// Error histograms
// ---------------------------------------------------------------------------

/// Mean and population standard deviation of the signed errors.
fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    (mean, (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt())
}

/// Histogram bins: bin `k` counts `[lo + k·width, lo + (k+1)·width)`.
struct Binned {
    lo: f64,
    width: f64,
    counts: Vec<u64>,
}

/// The smallest 1, 2 or 5 × 10ᵏ at least `raw` (1 for a non-positive one).
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let decade = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * decade).find(|&s| s >= raw).unwrap_or(10.0 * decade)
}

/// The metrics' bins when every error fell inside them; otherwise the
/// signed errors binned afresh, centred on 0, wide enough for all of them in
/// about 40 bins plus an empty one each side (never finer than the metrics' bins). `true` when rebinned.
fn bins_for(h: &Histogram, signed: &[f64]) -> (Binned, bool) {
    if h.below + h.above == 0 || signed.is_empty() {
        return (Binned { lo: h.lo, width: h.bin_width, counts: h.counts.clone() }, false);
    }
    let m = signed.iter().fold(0f64, |a, v| a.max(v.abs()));
    let width = nice_step(m / 20.0).max(h.bin_width);
    // One empty bin beyond the largest error on each side.
    let half = (m / width).floor() as usize + 2;
    let lo = -(half as f64) * width;
    let mut counts = vec![0u64; 2 * half];
    for v in signed {
        let k = (((v - lo) / width).floor().max(0.0) as usize).min(2 * half - 1);
        counts[k] += 1;
    }
    (Binned { lo, width, counts }, true)
}

/// The x range to show: the occupied bins and one bin more each side,
/// symmetric about 0 (the histograms are centred on it), inside the binned
/// range; all of it when no value falls in a bin.
fn shown_range(b: &Binned) -> (f64, f64) {
    let hi = b.lo + b.counts.len().max(1) as f64 * b.width;
    let first = b.counts.iter().position(|&c| c > 0);
    let last = b.counts.iter().rposition(|&c| c > 0);
    let (Some(first), Some(last)) = (first, last) else { return (b.lo, hi) };
    let lo_edge = b.lo + first as f64 * b.width;
    let hi_edge = b.lo + (last + 1) as f64 * b.width;
    let m = (lo_edge.abs().max(hi_edge.abs()) + b.width).max(4.0 * b.width);
    ((-m).max(b.lo), m.min(hi))
}

/// One PNG, `errors.png` by convention, of six histograms (x, y, z in mm
/// above rx, ry, rz in degrees) of the signed errors `estimate − truth`.
/// Each title gives the mean and standard deviation of the signed errors,
/// and each panel the mean absolute error. The bins are the metrics' own
/// ([`PoseMetrics`]'s `AxisStats::histogram`), zoomed to the occupied ones;
/// where some errors fell outside them the panel is binned afresh from
/// `per_pair` to show every error, and says so. 1500 × 900 pixels.
pub fn error_histograms(metrics: &PoseMetrics, path: &Path) -> Result<(), String> {
    let p = path.display().to_string();
    font().map_err(|e| format!("{p}: {e}"))?;
    let (width, height) = (1500, 900);
    let per_pair = &metrics.per_pair;
    let signed = |i: usize| -> Vec<f64> {
        per_pair.iter().map(|e| if i < 3 { e.translation_mm[i] } else { e.euler_deg[i - 3] }).collect()
    };
    let rgb = render(width, height, &p, |root| {
        root.fill(&WHITE)?;
        let panels = root.split_evenly((2, 3));
        for (i, ((name, stats), panel)) in metrics.per_axis.named().into_iter().zip(&panels).enumerate() {
            let unit = if i < 3 { "mm" } else { "deg" };
            let values = signed(i);
            let (mean, std) = mean_std(&values);
            let h = &stats.histogram;
            let (b, rebinned) = bins_for(h, &values);
            let (lo, hi) = shown_range(&b);
            let top = b.counts.iter().copied().max().unwrap_or(0).max(1);
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{name} error: mean {mean:.2}, std {std:.2} {unit}"), text(20))
                .margin(12)
                .x_label_area_size(42)
                .y_label_area_size(52)
                .build_cartesian_2d(lo..hi, 0u64..top + top.div_ceil(8))?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_desc(format!("{name} error ({unit})"))
                .y_desc("pairs")
                .x_labels(7)
                .y_labels(6)
                .label_style(text(13))
                .axis_desc_style(text(15))
                .draw()?;
            let bars = b.counts.iter().enumerate().filter(|&(_, &c)| c > 0).map(|(k, &c)| {
                let a = b.lo + k as f64 * b.width;
                let mut bar = Rectangle::new([(a, 0), (a + b.width, c)], BAR.filled());
                bar.set_margin(0, 0, 0, 1);
                bar
            });
            chart.draw_series(bars)?;
            chart.draw_series(std::iter::once(PathElement::new(vec![(0.0, 0), (0.0, top)], BLACK.mix(0.5))))?;
            let mut note = format!("n {}   mean |e| {:.2} {unit}   bin {} {unit}", metrics.pairs, stats.mean, b.width);
            if rebinned {
                note += &format!("   ({} outside ±{} {unit}: rebinned)", h.below + h.above, h.hi());
            }
            let (x0, y0) = chart.plotting_area().get_base_pixel();
            root.draw(&Text::new(note, (x0 + 6, y0 + 4), text(12)))?;
        }
        Ok(())
    })?;
    write_rgb_png(&rgb, width, height, path)
}

/// The colour of histogram bars.
const BAR: RGBColor = RGBColor(60, 110, 180);

// ---------------------------------------------------------------------------
// Polar view of the angles
// ---------------------------------------------------------------------------

/// `(r cos θ, r sin θ)`, θ in degrees counter-clockwise from the right.
fn polar(r: f64, deg: f64) -> (f64, f64) {
    let (s, c) = deg.to_radians().sin_cos();
    (r * c, r * s)
}

/// One PNG, `polar.png` by convention, of three polar panels (rx, ry, rz).
/// Pair `k` of the first [`POLAR_MAX_SAMPLES`] sits on a radius of its own
/// (inner to outer in input order): a blue dot at the true angle, a red
/// cross at the estimated one, joined by an arc of that radius spanning the
/// signed error (wrapped to ±180°, so the short way round). Angles read
/// counter-clockwise from the right. 1500 × 560 pixels.
pub fn polar_angles(samples: &[PoseSample], path: &Path) -> Result<(), String> {
    let p = path.display().to_string();
    font().map_err(|e| format!("{p}: {e}"))?;
    let samples = &samples[..samples.len().min(POLAR_MAX_SAMPLES)];
    if samples.is_empty() {
        return Err(format!("{p}: no pose samples to draw"));
    }
    let finite = |s: &PoseSample| {
        [s.truth.euler, s.estimate.euler].iter().all(|e| e.rx.is_finite() && e.ry.is_finite() && e.rz.is_finite())
    };
    if let Some(k) = samples.iter().position(|s| !finite(s)) {
        return Err(format!("{p}: pose sample {k} has a non-finite angle"));
    }
    let n = samples.len();
    let radius = |k: usize| if n == 1 { 0.65 } else { 0.35 + 0.6 * k as f64 / (n - 1) as f64 };
    let (width, height) = (1500, 560);
    let rgb = render(width, height, &p, |root| {
        root.fill(&WHITE)?;
        for ((i, name), panel) in ["rx", "ry", "rz"].into_iter().enumerate().zip(root.split_evenly((1, 3))) {
            let deg = |pose: &Pose| {
                let e = pose.euler;
                f64::from([e.rx, e.ry, e.rz][i]).to_degrees()
            };
            let errors: Vec<f64> = samples.iter().map(|s| wrap_deg(deg(&s.estimate) - deg(&s.truth))).collect();
            let mean_abs = errors.iter().map(|e| e.abs()).sum::<f64>() / n as f64;
            let title = format!("{name}: true vs estimated, {n} pairs, mean |e| {mean_abs:.2}°");
            let body = panel.titled(&title, text(18))?;
            // A square plotting area, centred, so circles stay round.
            let (w, h) = body.dim_in_pixel();
            let side = w.min(h).saturating_sub(16);
            let (mx, my) = ((w - side) / 2, (h - side) / 2);
            let square = body.margin(my, h - side - my, mx, w - side - mx);
            let mut chart = ChartBuilder::on(&square).build_cartesian_2d(-1.3f64..1.3, -1.3f64..1.3)?;
            let grey = RGBColor(200, 200, 200);
            for r in [0.25, 0.5, 0.75, 1.0] {
                let ring = (0..=360).map(|d| polar(r, f64::from(d)));
                let style = if r == 1.0 { BLACK.stroke_width(1) } else { grey.stroke_width(1) };
                chart.draw_series(std::iter::once(PathElement::new(ring.collect::<Vec<_>>(), style)))?;
            }
            for d in (0..360).step_by(30) {
                let d = f64::from(d);
                chart.draw_series(std::iter::once(PathElement::new(vec![(0.0, 0.0), polar(1.0, d)], grey)))?;
                let label = Text::new(format!("{}°", wrap_deg(d)), polar(1.14, d), text(13).pos(CENTRE));
                chart.draw_series(std::iter::once(label))?;
            }
            let arcs = samples.iter().zip(&errors).enumerate().map(|(k, (s, &e))| {
                let (r, t) = (radius(k), deg(&s.truth));
                let steps = (e.abs().ceil() as usize).clamp(1, 360);
                let arc = (0..=steps).map(|j| polar(r, t + e * j as f64 / steps as f64)).collect::<Vec<_>>();
                PathElement::new(arc, RGBColor(90, 90, 90).stroke_width(2))
            });
            chart.draw_series(arcs)?;
            let blue = RGBColor(30, 90, 200);
            let red = RGBColor(210, 40, 30);
            let truth =
                samples.iter().enumerate().map(|(k, s)| Circle::new(polar(radius(k), deg(&s.truth)), 5, blue.filled()));
            chart.draw_series(truth)?.label("true").legend(move |(x, y)| Circle::new((x, y), 5, blue.filled()));
            let est = samples
                .iter()
                .enumerate()
                .map(|(k, s)| Cross::new(polar(radius(k), deg(&s.estimate)), 5, red.stroke_width(2)));
            chart.draw_series(est)?.label("estimated").legend(move |(x, y)| Cross::new((x, y), 5, red.stroke_width(2)));
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .label_font(text(14))
                .draw()?;
        }
        Ok(())
    })?;
    write_rgb_png(&rgb, width, height, path)
}

const CENTRE: Pos = Pos { h_pos: HPos::Center, v_pos: VPos::Center };

// ---------------------------------------------------------------------------
// Image grid
// ---------------------------------------------------------------------------

/// One row of [`image_grid`]: the images of one pair, all
/// `width × height`, rows first.
#[derive(Debug, Clone, Copy)]
pub struct FusionRow<'a> {
    /// Visible image, RGB888 (`3·width·height` bytes).
    pub visible: &'a [u8],
    /// Infrared image, 8-bit grey (`width·height` bytes).
    pub infrared: &'a [u8],
    /// Fused image (the pose network's input), RGB888.
    pub fused: &'a [u8],
}

/// One PNG, `fusion-grid.png` by convention: a row per [`FusionRow`], the
/// columns visible, IR and fused under their titles, each image enlarged by
/// the integer factor that brings its width nearest 320 pixels without
/// going over (at least 1), nearest-neighbour. Buffers of the wrong length
/// are an error naming the row.
pub fn image_grid(rows: &[FusionRow<'_>], width: u32, height: u32, path: &Path) -> Result<(), String> {
    let p = path.display().to_string();
    font().map_err(|e| format!("{p}: {e}"))?;
    if rows.is_empty() {
        return Err(format!("{p}: no image rows to draw"));
    }
    let (rgb_len, grey_len) = match (buffer_len(width, height, 3), buffer_len(width, height, 1)) {
        (Some(a), Some(b)) => (a, b),
        _ => return Err(format!("{p}: image size {width}×{height} is out of range")),
    };
    for (k, r) in rows.iter().enumerate() {
        for (what, len, want) in [
            ("visible", r.visible.len(), rgb_len),
            ("infrared", r.infrared.len(), grey_len),
            ("fused", r.fused.len(), rgb_len),
        ] {
            if len != want {
                return Err(format!("{p}: row {k}: {what} image has {len} bytes, {width}×{height} needs {want}"));
            }
        }
    }
    let f = (320 / width).max(1);
    let (cw, ch) = (width * f, height * f);
    let (pad, title_h, label_w) = (8u32, 34u32, 44u32);
    let columns = ["visible", "infrared", "fused"];
    let canvas_w = u64::from(label_w) + 3 * u64::from(cw + pad) + u64::from(pad);
    let canvas_h = u64::from(title_h) + rows.len() as u64 * u64::from(ch + pad);
    let (Ok(canvas_w), Ok(canvas_h)) = (u32::try_from(canvas_w), u32::try_from(canvas_h)) else {
        return Err(format!("{p}: {} rows of {width}×{height} make too large a picture", rows.len()));
    };
    if canvas_w > MAX_SIDE || canvas_h > MAX_SIDE {
        return Err(format!("{p}: {} rows of {width}×{height} make too large a picture", rows.len()));
    }
    let x_of = |c: u32| (label_w + pad + c * (cw + pad)) as i32;
    let rgb = render(canvas_w, canvas_h, &p, |root| {
        root.fill(&WHITE)?;
        for (c, name) in columns.iter().enumerate() {
            let x = x_of(c as u32) + cw as i32 / 2;
            root.draw(&Text::new(*name, (x, title_h as i32 / 2), text(20).pos(CENTRE)))?;
        }
        for (k, r) in rows.iter().enumerate() {
            let y = (title_h + k as u32 * (ch + pad)) as i32;
            let label = Text::new(format!("#{k}"), (label_w as i32 / 2 + 2, y + ch as i32 / 2), text(16).pos(CENTRE));
            root.draw(&label)?;
            let ir: Vec<u8> = r.infrared.iter().flat_map(|&v| [v, v, v]).collect();
            for (c, img) in [r.visible, &ir[..], r.fused].into_iter().enumerate() {
                let big = upscale(img, width, height, 3, f);
                // The length was checked above, so the element always exists.
                if let Some(e) = BitMapElement::with_owned_buffer((x_of(c as u32), y), (cw, ch), big) {
                    root.draw(&e)?;
                }
            }
        }
        Ok(())
    })?;
    write_rgb_png(&rgb, canvas_w, canvas_h, path)
}

// ---------------------------------------------------------------------------
// Pose overlay
// ---------------------------------------------------------------------------

/// Clips the segment `a → b` to `z ≥ NEAR_M`; `None` if all of it is nearer.
fn clip_near(a: [f32; 3], b: [f32; 3]) -> Option<([f32; 3], [f32; 3])> {
    let lerp = |p: [f32; 3], q: [f32; 3], t: f32| [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), NEAR_M];
    match (a[2] >= NEAR_M, b[2] >= NEAR_M) {
        (true, true) => Some((a, b)),
        (false, false) => None,
        (true, false) => Some((a, lerp(a, b, (NEAR_M - a[2]) / (b[2] - a[2])))),
        (false, true) => Some((lerp(b, a, (NEAR_M - b[2]) / (a[2] - b[2])), b)),
    }
}

/// Liang–Barsky clip of the pixel segment `a → b` to
/// `[x0, x1] × [y0, y1]`; `None` if it misses.
fn clip_rect(a: [f32; 2], b: [f32; 2], (x0, y0, x1, y1): (f32, f32, f32, f32)) -> Option<([f32; 2], [f32; 2])> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let (mut t0, mut t1) = (0f32, 1f32);
    for (p, q) in [(-dx, a[0] - x0), (dx, x1 - a[0]), (-dy, a[1] - y0), (dy, y1 - a[1])] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    (t0 <= t1).then(|| ([a[0] + t0 * dx, a[1] + t0 * dy], [a[0] + t1 * dx, a[1] + t1 * dy]))
}

/// The pixel holding the continuous image point `q` (pixel `i` covers
/// `[i, i + 1)`, the camera model's convention).
fn pixel(q: [f32; 2]) -> (i32, i32) {
    (q[0].floor() as i32, q[1].floor() as i32)
}

/// The visible part of each body axis of `pose` (x, y, z), in pixels.
/// A segment between two pixels.
type Segment = ((i32, i32), (i32, i32));

fn axis_segments(pose: &Pose, camera: &Camera, len: f32) -> [Option<Segment>; 3] {
    let bounds =
        (-CLIP_MARGIN_PX, -CLIP_MARGIN_PX, camera.width as f32 + CLIP_MARGIN_PX, camera.height as f32 + CLIP_MARGIN_PX);
    let origin = pose.transform([0.0; 3]);
    [[len, 0.0, 0.0], [0.0, len, 0.0], [0.0, 0.0, len]].map(|tip| {
        let (a, b) = clip_near(origin, pose.transform(tip))?;
        let (a, b) = (camera.project(a)?, camera.project(b)?);
        let (a, b) = clip_rect(a, b, bounds)?;
        Some((pixel(a), pixel(b)))
    })
}

fn finite(pose: &Pose) -> bool {
    let e = pose.euler;
    pose.translation.iter().chain(&[e.rx, e.ry, e.rz]).all(|v| v.is_finite())
}

/// The target's body axes drawn into a copy of `rgb` (RGB888,
/// `width × height`): x red, y green, z blue, each `axis_len_m` long from
/// the body origin, through `Camera::VIPE_1920` resampled to
/// `width × height` (the renderer's camera at any image size). The estimate
/// is drawn solid, with a dot at its origin, over the truth (if given),
/// which is dashed and thinner. Line widths grow with the image (1 pixel at
/// the 160 × 128 network grid).
///
/// A pose whose origin is not in front of the camera (`z ≤ 0.01 m`) is an
/// error, for the estimate as for the truth: drawing nothing would pass a
/// wrong depth off as a missed picture. An axis that leaves the front of
/// the camera is cut at `z = 0.01 m`; parts outside the image are not drawn.
pub fn overlay_pose(
    rgb: &[u8],
    width: u32,
    height: u32,
    estimate: &Pose,
    truth: Option<&Pose>,
    axis_len_m: f32,
) -> Result<Vec<u8>, String> {
    if buffer_len(width, height, 3) != Some(rgb.len()) {
        return Err(format!("overlay: {} bytes is not a {width}×{height} RGB image", rgb.len()));
    }
    if !(axis_len_m.is_finite() && axis_len_m > 0.0) {
        return Err(format!("overlay: axis length {axis_len_m} m is not a positive number"));
    }
    let camera = Camera::VIPE_1920.resampled(width, height);
    for (what, pose) in [("estimated", Some(estimate)), ("true", truth)] {
        let Some(pose) = pose else { continue };
        if !finite(pose) {
            return Err(format!("overlay: the {what} pose is not finite"));
        }
        let z = pose.translation[2];
        if z <= NEAR_M {
            return Err(format!("overlay: the {what} pose is not in front of the camera (z = {z} m)"));
        }
    }
    let colours = [RGBColor(255, 0, 0), RGBColor(0, 255, 0), RGBColor(0, 0, 255)];
    let solid = 1 + width.min(height) / 256;
    let thin = solid.div_ceil(2);
    let dash = 3 * solid as i32 + 3;
    let mut out = rgb.to_vec();
    {
        let backend = BitMapBackend::<RGBPixel>::with_buffer_and_format(&mut out, (width, height))
            .map_err(|e| format!("overlay: cannot draw: {e}"))?;
        let root = backend.into_drawing_area();
        let draw = || -> Result<(), DrawError> {
            if let Some(t) = truth {
                for (seg, c) in axis_segments(t, &camera, axis_len_m).into_iter().zip(colours) {
                    if let Some((a, b)) = seg {
                        root.draw(&DashedPathElement::new(vec![a, b], dash, dash, c.stroke_width(thin)))?;
                    }
                }
            }
            for (seg, c) in axis_segments(estimate, &camera, axis_len_m).into_iter().zip(colours) {
                if let Some((a, b)) = seg {
                    root.draw(&PathElement::new(vec![a, b], c.stroke_width(solid)))?;
                }
            }
            if let Some(o) = camera.project(estimate.translation) {
                root.draw(&Circle::new(pixel(o), solid + 1, WHITE.filled()))?;
            }
            root.present()
        };
        draw().map_err(|e| format!("overlay: cannot draw: {e}"))?;
    }
    Ok(out)
}

// ---------------------------------------------------------------------------
// Everything for `eval --plots`
// ---------------------------------------------------------------------------

/// Writes every picture of an evaluation into `dir` (which must exist):
/// `errors.png` ([`error_histograms`]), `polar.png` ([`polar_angles`]),
/// `fusion-grid.png` ([`image_grid`] of the first [`GRID_MAX_ROWS`] rows)
/// and `overlay-00.png`… ([`overlay_pose`], estimate and truth, on the
/// visible image enlarged to about 640 pixels wide) for the first
/// [`OVERLAY_MAX`] pairs that have both a sample and a row. `rows[k]`
/// belongs to `samples[k]`; the images are `width × height`. Without rows
/// only the first two are written. Returns the paths written, in that
/// order.
pub fn write_eval_plots(
    dir: &Path,
    metrics: &PoseMetrics,
    samples: &[PoseSample],
    rows: &[FusionRow<'_>],
    width: u32,
    height: u32,
) -> Result<Vec<PathBuf>, String> {
    let mut written = Vec::new();
    let errors = dir.join("errors.png");
    error_histograms(metrics, &errors)?;
    written.push(errors);
    let polar = dir.join("polar.png");
    polar_angles(samples, &polar)?;
    written.push(polar);
    if rows.is_empty() {
        return Ok(written);
    }
    let grid = dir.join("fusion-grid.png");
    image_grid(&rows[..rows.len().min(GRID_MAX_ROWS)], width, height, &grid)?;
    written.push(grid);
    let f = (640 / width.max(1)).max(1);
    for (k, (row, s)) in rows.iter().zip(samples).take(OVERLAY_MAX).enumerate() {
        let path = dir.join(format!("overlay-{k:02}.png"));
        let big = upscale(row.visible, width, height, 3, f);
        let drawn = overlay_pose(&big, width * f, height * f, &s.estimate, Some(&s.truth), AXIS_LEN_M)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        write_rgb_png(&drawn, width * f, height * f, &path)?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use orbpose_core::pose::Euler;

    use super::*;

    /// A fresh folder under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> Self {
            let dir = std::env::temp_dir().join(format!("orbpose-plots-{}-{name}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// Deterministic pairs with errors of a few mm and a few tenths of a
    /// degree (a tiny LCG, so no extra dependency).
    fn samples(n: usize) -> Vec<PoseSample> {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut noise = move || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        (0..n)
            .map(|_| {
                let truth = Pose {
                    translation: [0.3 * noise(), 0.2 * noise(), 3.0 + noise()],
                    euler: Euler { rx: 0.6 * noise(), ry: 0.6 * noise(), rz: 0.6 * noise() },
                };
                let d = 0.004;
                let estimate = Pose {
                    translation: truth.translation.map(|t| t + 0.01 * noise()),
                    euler: Euler {
                        rx: truth.euler.rx + d * noise(),
                        ry: truth.euler.ry + d * noise(),
                        rz: truth.euler.rz + d * noise(),
                    },
                };
                PoseSample { truth, estimate }
            })
            .collect()
    }

    /// Decodes `path` with the png crate (through [`RgbImage::from_png`],
    /// which insists on 8-bit RGB).
    fn decode(path: &Path) -> RgbImage {
        let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        RgbImage::from_png(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    fn pixel_at(img: &[u8], width: u32, (x, y): (i32, i32)) -> [u8; 3] {
        let i = 3 * (y as usize * width as usize + x as usize);
        [img[i], img[i + 1], img[i + 2]]
    }

    fn has_colour(img: &RgbImage, rgb: [u8; 3]) -> bool {
        img.data.chunks_exact(3).any(|p| p == rgb)
    }

    fn colours(img: &RgbImage) -> usize {
        let mut seen: Vec<[u8; 3]> = img.data.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
        seen.sort_unstable();
        seen.dedup();
        seen.len()
    }

    const POSE: Pose = Pose { translation: [0.12, -0.05, 3.0], euler: Euler { rx: 0.3, ry: -0.2, rz: 0.5 } };

    #[test]
    fn overlay_draws_the_origin_where_the_camera_projects_it_and_nothing_far_away() {
        for (w, h) in [(160, 128), (640, 512)] {
            let input = vec![40u8; 3 * w as usize * h as usize];
            let out = overlay_pose(&input, w, h, &POSE, None, AXIS_LEN_M).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(out.len(), input.len());
            let camera = Camera::VIPE_1920.resampled(w, h);
            let origin = camera.project(POSE.translation).map(pixel).unwrap_or((-1, -1));
            assert!(origin.0 > 0 && origin.1 > 0 && origin.0 < w as i32 && origin.1 < h as i32, "{origin:?}");
            assert_ne!(pixel_at(&out, w, origin), [40; 3], "{w}×{h}: origin {origin:?} not drawn");
            // The axes are about 0.5/3 · fx ≈ 25 px long at 160 × 128: the
            // corners are far from them and must be untouched, and so must
            // everything beyond the longest projected axis.
            let reach = [[AXIS_LEN_M, 0.0, 0.0], [0.0, AXIS_LEN_M, 0.0], [0.0, 0.0, AXIS_LEN_M]]
                .iter()
                .filter_map(|&t| camera.project(POSE.transform(t)))
                .map(|q| (q[0] - origin.0 as f32).hypot(q[1] - origin.1 as f32))
                .fold(0f32, f32::max);
            let slack = 2.0 + (1 + w.min(h) / 256) as f32;
            for y in 0..h as i32 {
                for x in 0..w as i32 {
                    let far = ((x - origin.0) as f32).hypot((y - origin.1) as f32) > reach + slack;
                    if far {
                        assert_eq!(pixel_at(&out, w, (x, y)), [40; 3], "{w}×{h}: far pixel ({x}, {y}) drawn");
                    }
                }
            }
            // Three quarters along the projected x axis there is red.
            let tip = camera.project(POSE.transform([AXIS_LEN_M, 0.0, 0.0])).unwrap_or([0.0; 2]);
            let o = camera.project(POSE.translation).unwrap_or([0.0; 2]);
            let q = pixel([o[0] + 0.75 * (tip[0] - o[0]), o[1] + 0.75 * (tip[1] - o[1])]);
            let red = (-1..=1)
                .flat_map(|dy| (-1..=1).map(move |dx| (q.0 + dx, q.1 + dy)))
                .any(|p| pixel_at(&out, w, p) == [255, 0, 0]);
            assert!(red, "{w}×{h}: no red near {q:?}");
        }
    }

    #[test]
    fn overlay_refuses_a_pose_behind_the_camera_and_clips_axes_that_cross_it() {
        let (w, h) = (160, 128);
        let input = vec![0u8; 3 * w as usize * h as usize];
        let behind = Pose { translation: [0.0, 0.0, -2.0], ..POSE };
        let e = overlay_pose(&input, w, h, &behind, None, AXIS_LEN_M).err().unwrap_or_default();
        assert!(e.contains("estimated pose is not in front of the camera"), "{e}");
        let e = overlay_pose(&input, w, h, &POSE, Some(&behind), AXIS_LEN_M).err().unwrap_or_default();
        assert!(e.contains("true pose"), "{e}");
        // The body z axis turned toward the camera and 5 m long crosses the
        // near plane; an origin just in front of the lens projects far
        // outside the image. Both are cut, neither hangs nor panics.
        let facing =
            Pose { translation: [0.0, 0.0, 1.0], euler: Euler { rx: core::f32::consts::PI, ry: 0.0, rz: 0.0 } };
        assert!(overlay_pose(&input, w, h, &facing, None, 5.0).is_ok());
        let grazing = Pose { translation: [50.0, -30.0, 0.02], euler: Euler::default() };
        assert!(overlay_pose(&input, w, h, &grazing, Some(&POSE), 1.0).is_ok());
        // Bad inputs are errors, not panics.
        assert!(overlay_pose(&input[1..], w, h, &POSE, None, AXIS_LEN_M).is_err());
        assert!(overlay_pose(&input, w, h, &POSE, None, f32::NAN).is_err());
        assert!(overlay_pose(&[], 0, 0, &POSE, None, AXIS_LEN_M).is_err());
        let nan = Pose { translation: [f32::NAN, 0.0, 3.0], ..POSE };
        assert!(overlay_pose(&input, w, h, &nan, None, AXIS_LEN_M).is_err());
    }

    #[test]
    fn overlay_draws_the_truth_too() {
        let (w, h) = (320, 256);
        let input = vec![0u8; 3 * w as usize * h as usize];
        let truth = Pose { translation: [-0.4, 0.3, 3.0], ..POSE };
        let alone = overlay_pose(&input, w, h, &POSE, None, AXIS_LEN_M).unwrap_or_default();
        let both = overlay_pose(&input, w, h, &POSE, Some(&truth), AXIS_LEN_M).unwrap_or_default();
        let camera = Camera::VIPE_1920.resampled(w, h);
        // Dashed: somewhere along the first dash of each true axis.
        let o = camera.project(truth.translation).unwrap_or([0.0; 2]);
        let near_origin = |img: &[u8]| {
            (-3..=3)
                .flat_map(|dy| (-3..=3).map(move |dx| (dx, dy)))
                .any(|(dx, dy)| pixel_at(img, w, (o[0] as i32 + dx, o[1] as i32 + dy)) != [0; 3])
        };
        assert!(near_origin(&both) && !near_origin(&alone));
    }

    #[test]
    fn error_histograms_write_a_png_of_the_stated_size_with_bars_and_text() {
        let dir = TempDir::new("hist");
        let metrics = PoseMetrics::new(&samples(200)).unwrap_or_else(|e| panic!("{e}"));
        let path = dir.0.join("errors.png");
        error_histograms(&metrics, &path).unwrap_or_else(|e| panic!("{e}"));
        let img = decode(&path);
        assert_eq!((img.width, img.height), (1500, 900));
        assert!(has_colour(&img, [60, 110, 180]), "no bars");
        assert!(colours(&img) > 20, "{} colours: no anti-aliased text?", colours(&img));
    }

    #[test]
    fn histograms_outside_the_metrics_bins_are_rebinned_to_hold_every_error() {
        let mut s = samples(30);
        s[3].estimate.translation[0] += 0.4; // +400 mm, far outside ±50 mm
        s[7].estimate.euler.rz -= 0.5; // −28.6°, outside ±10°
        let metrics = PoseMetrics::new(&s).unwrap_or_else(|e| panic!("{e}"));
        for (i, (name, stats)) in metrics.per_axis.named().into_iter().enumerate() {
            let values: Vec<f64> =
                metrics.per_pair.iter().map(|e| if i < 3 { e.translation_mm[i] } else { e.euler_deg[i - 3] }).collect();
            let (b, rebinned) = bins_for(&stats.histogram, &values);
            assert_eq!(rebinned, name == "x" || name == "rz", "{name}");
            assert_eq!(b.counts.iter().sum::<u64>(), 30, "{name}");
            let (lo, hi) = shown_range(&b);
            assert!(values.iter().all(|v| (lo..hi).contains(v)), "{name}: [{lo}, {hi})");
            if !rebinned {
                assert_eq!(b.counts, stats.histogram.counts);
            }
        }
        assert_eq!((nice_step(0.3), nice_step(7.0), nice_step(20.0), nice_step(0.0)), (0.5, 10.0, 20.0, 1.0));
        let dir = TempDir::new("hist-wide");
        let path = dir.0.join("errors.png");
        error_histograms(&metrics, &path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(decode(&path).width, 1500);
    }

    #[test]
    fn polar_angles_write_a_png_of_the_stated_size_with_both_markers() {
        let dir = TempDir::new("polar");
        let path = dir.0.join("polar.png");
        polar_angles(&samples(40), &path).unwrap_or_else(|e| panic!("{e}"));
        let img = decode(&path);
        assert_eq!((img.width, img.height), (1500, 560));
        assert!(has_colour(&img, [30, 90, 200]) && has_colour(&img, [210, 40, 30]), "markers missing");
        assert!(colours(&img) > 20);
        assert!(polar_angles(&[], &path).is_err());
    }

    fn test_images(w: u32, h: u32, seed: u8) -> (Vec<u8>, Vec<u8>, Vec<u8>) {
        let n = (w * h) as usize;
        let visible = (0..3 * n).map(|i| (i as u8).wrapping_mul(7).wrapping_add(seed)).collect();
        let infrared = (0..n).map(|i| (i % w as usize * 255 / w as usize) as u8).collect();
        let fused = (0..3 * n).map(|i| (i / 3 % 200) as u8 ^ seed).collect();
        (visible, infrared, fused)
    }

    #[test]
    fn image_grid_writes_a_png_of_the_stated_size_with_the_images_in_place() {
        let dir = TempDir::new("grid");
        let (w, h) = (16, 8);
        let imgs: Vec<_> = (0..3).map(|k| test_images(w, h, k * 50)).collect();
        let rows: Vec<FusionRow<'_>> =
            imgs.iter().map(|(v, i, f)| FusionRow { visible: v, infrared: i, fused: f }).collect();
        let path = dir.0.join("grid.png");
        image_grid(&rows, w, h, &path).unwrap_or_else(|e| panic!("{e}"));
        let img = decode(&path);
        // ×20 (320 / 16): 44 + 3·(320 + 8) + 8 wide, 34 + 3·(160 + 8) high.
        assert_eq!((img.width, img.height), (1036, 538));
        assert!(colours(&img) > 20);
        // Row 2, IR column, source pixel (5, 3): grey, repeated ×20.
        let (x, y) = (44 + 8 + (320 + 8) + 5 * 20 + 10, 34 + 2 * (160 + 8) + 3 * 20 + 10);
        let v = imgs[2].1[3 * w as usize + 5];
        assert_eq!(pixel_at(&img.data, img.width, (x, y)), [v; 3]);
    }

    #[test]
    fn image_grid_refuses_wrong_buffer_lengths() {
        let dir = TempDir::new("grid-bad");
        let (w, h) = (16, 8);
        let (v, i, f) = test_images(w, h, 0);
        let path = dir.0.join("grid.png");
        let good = FusionRow { visible: &v, infrared: &i, fused: &f };
        let short_ir = FusionRow { infrared: &i[1..], ..good };
        let e = image_grid(&[good, short_ir], w, h, &path).err().unwrap_or_default();
        assert!(e.contains("grid.png") && e.contains("row 1") && e.contains("infrared"), "{e}");
        let grey_as_rgb = FusionRow { fused: &i, ..good };
        assert!(image_grid(&[grey_as_rgb], w, h, &path).is_err());
        assert!(image_grid(&[good], w + 1, h, &path).is_err());
        assert!(image_grid(&[good], 0, 0, &path).is_err());
        assert!(image_grid(&[], w, h, &path).is_err());
        assert!(!path.exists());
    }

    #[test]
    fn write_eval_plots_writes_every_picture() {
        let dir = TempDir::new("eval");
        let (w, h) = (160, 128);
        let s = samples(12);
        let imgs: Vec<_> = (0..8).map(|k| test_images(w, h, k * 30)).collect();
        let rows: Vec<FusionRow<'_>> =
            imgs.iter().map(|(v, i, f)| FusionRow { visible: v, infrared: i, fused: f }).collect();
        let metrics = PoseMetrics::new(&s).unwrap_or_else(|e| panic!("{e}"));
        let written = write_eval_plots(&dir.0, &metrics, &s, &rows, w, h).unwrap_or_else(|e| panic!("{e}"));
        let names: Vec<String> =
            written.iter().filter_map(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned()).collect();
        let want = [
            "errors.png",
            "polar.png",
            "fusion-grid.png",
            "overlay-00.png",
            "overlay-01.png",
            "overlay-02.png",
            "overlay-03.png",
        ];
        assert_eq!(names, want);
        let overlay = decode(&written[3]);
        assert_eq!((overlay.width, overlay.height), (640, 512));
        let grid = decode(&written[2]);
        assert_eq!(grid.height, 34 + GRID_MAX_ROWS as u32 * (256 + 8));
    }

    #[test]
    fn write_rgb_png_round_trips_and_refuses_a_wrong_length() {
        let dir = TempDir::new("png");
        let path = dir.0.join("x.png");
        let data: Vec<u8> = (0..2 * 3 * 3).collect();
        write_rgb_png(&data, 3, 2, &path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(decode(&path), RgbImage { width: 3, height: 2, data: data.clone() });
        let e = write_rgb_png(&data, 2, 2, &path).err().unwrap_or_default();
        assert!(e.contains("x.png"), "{e}");
    }
}
