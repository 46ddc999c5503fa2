//! A rendered BVPE-synth folder (`labels.csv`, `visible/`, `infrared/`) in
//! memory at the network grid: the visible RGB888 image, the IR image
//! normalised to 8 bits by the core's per-frame AGC, and the pose label.

use std::path::{Path, PathBuf};

use orbpose_core::ir;
use orbpose_core::pose::{Euler, Pose};

use crate::render::{Grey16Image, RgbImage};

/// One labelled pair at the grid.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Row index in `labels.csv`.
    pub index: usize,
    /// RGB888, `width * height * 3` bytes.
    pub visible: Vec<u8>,
    /// 8-bit IR (core AGC of the 14-bit counts), `width * height` bytes.
    pub infrared: Vec<u8>,
    /// Ground truth (metres, radians).
    pub truth: Pose,
}

impl Sample {
    /// The visible image's HSV value channel, `max(R, G, B)` (the core's
    /// definition).
    #[must_use]
    pub fn value(&self) -> Vec<u8> {
        let mut v = vec![0u8; self.infrared.len()];
        // Lengths agree by construction (3 bytes a pixel against 1).
        let _ = orbpose_core::color::rgb_to_value(&self.visible, &mut v);
        v
    }

    /// The fusion network's input: (V, IR) interleaved, 2 bytes a pixel.
    #[must_use]
    pub fn fusion_input(&self) -> Vec<u8> {
        self.value().into_iter().zip(&self.infrared).flat_map(|(v, &ir)| [v, ir]).collect()
    }
}

/// A folder of pairs at one grid size.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// Grid width.
    pub width: usize,
    /// Grid height.
    pub height: usize,
    /// The pairs, in `labels.csv` order.
    pub samples: Vec<Sample>,
}

fn column<'a>(fields: &[&'a str], header: &[&str], name: &str) -> Result<&'a str, String> {
    let i = header.iter().position(|h| *h == name).ok_or_else(|| format!("labels.csv has no `{name}` column"))?;
    fields.get(i).copied().ok_or_else(|| format!("labels.csv row is missing `{name}`"))
}

/// Row `row` (`line`) of a `labels.csv` with columns `header`: its images
/// read by `read`, box-downscaled to `width × height`.
fn parse_row(
    header: &[&str],
    line: &str,
    row: usize,
    read: impl Fn(&str) -> Result<Vec<u8>, String>,
    width: usize,
    height: usize,
) -> Result<Sample, String> {
    let f: Vec<&str> = line.split(',').collect();
    let num = |name: &str| -> Result<f32, String> {
        column(&f, header, name)?.parse::<f32>().map_err(|e| format!("row {row}: `{name}`: {e}"))
    };
    let read = |name: &str| -> Result<Vec<u8>, String> { read(column(&f, header, name)?) };
    let mut vis = RgbImage::from_png(&read("visible")?).map_err(|e| format!("row {row}: visible: {e}"))?;
    let mut ir = Grey16Image::from_png(&read("infrared")?).map_err(|e| format!("row {row}: infrared: {e}"))?;
    let factor = vis.width as usize / width;
    if factor > 1 {
        vis = vis.downscale(factor as u32);
        ir = ir.downscale(factor as u32);
    }
    if (vis.width as usize, vis.height as usize) != (width, height)
        || (ir.width as usize, ir.height as usize) != (width, height)
    {
        return Err(format!(
            "row {row}: images are {}x{} / {}x{}, not {width}x{height} or a multiple",
            vis.width, vis.height, ir.width, ir.height
        ));
    }
    let mut infrared = vec![0u8; width * height];
    ir::agc_min_max(&ir.data, &mut infrared).map_err(|e| format!("row {row}: {e}"))?;
    let truth = Pose {
        translation: [num("x_mm")? / 1000.0, num("y_mm")? / 1000.0, num("z_mm")? / 1000.0],
        euler: Euler {
            rx: num("rx_deg")?.to_radians(),
            ry: num("ry_deg")?.to_radians(),
            rz: num("rz_deg")?.to_radians(),
        },
    };
    Ok(Sample { index: row, visible: vis.data, infrared, truth })
}

/// The text of `dir`'s `labels.csv`.
fn labels_of(dir: &Path) -> Result<String, String> {
    let p = dir.join("labels.csv");
    std::fs::read_to_string(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))
}

/// Reads a file `labels.csv` names, relative to `dir`.
fn reader(dir: &Path) -> impl Fn(&str) -> Result<Vec<u8>, String> + Copy + '_ {
    move |rel: &str| {
        let p = dir.join(rel);
        std::fs::read(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))
    }
}

/// The column names and the data rows of a `labels.csv`.
fn split_labels(labels: &str) -> Result<(Vec<&str>, std::str::Lines<'_>), String> {
    let mut lines = labels.lines();
    let header = lines.next().ok_or("labels.csv is empty")?.split(',').collect();
    Ok((header, lines))
}

impl Dataset {
    /// Loads every pair of `dir`, box-downscaling images larger than
    /// `width × height` by the integer factor that fits; at most `limit`
    /// pairs when given.
    pub fn load(dir: &Path, width: usize, height: usize, limit: Option<usize>) -> Result<Self, String> {
        Self::from_labels(&labels_of(dir)?, reader(dir), width, height, limit)
            .map_err(|e| format!("{}: {e}", dir.display()))
    }

    /// How many pairs the `labels.csv` files of `dirs` list together.
    pub fn count_all(dirs: &[PathBuf]) -> Result<usize, String> {
        dirs.iter().map(|dir| Ok(labels_of(dir)?.lines().count().saturating_sub(1))).sum()
    }

    /// Pairs `rows` of the set [`Self::load_all`] would load from `dirs`
    /// (indices into all folders' pairs in turn), in that order, reading
    /// only their images; an index past the end is an error.
    pub fn load_rows(dirs: &[PathBuf], width: usize, height: usize, rows: &[usize]) -> Result<Self, String> {
        let mut slots: Vec<Option<Sample>> = (0..rows.len()).map(|_| None).collect();
        let mut first = 0;
        for dir in dirs {
            let labels = labels_of(dir)?;
            let (header, lines) = split_labels(&labels)?;
            let lines: Vec<&str> = lines.collect();
            for (slot, &r) in slots.iter_mut().zip(rows) {
                if let Some((row, line)) = r.checked_sub(first).and_then(|row| lines.get(row).map(|l| (row, l))) {
                    let sample = parse_row(&header, line, row, reader(dir), width, height);
                    *slot = Some(sample.map_err(|e| format!("{}: {e}", dir.display()))?);
                }
            }
            first += lines.len();
        }
        let samples = slots
            .into_iter()
            .zip(rows)
            .map(|(s, r)| s.ok_or_else(|| format!("pair {r} is past the {first} pairs of the folders")))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { width, height, samples })
    }

    /// The pairs of every folder of `dirs` in turn, as one set (all at one
    /// grid size); at most `limit` pairs in all.
    pub fn load_all(dirs: &[PathBuf], width: usize, height: usize, limit: Option<usize>) -> Result<Self, String> {
        let mut all = Self { width, height, samples: Vec::new() };
        for dir in dirs {
            let left = limit.map(|l| l.saturating_sub(all.samples.len()));
            if left == Some(0) {
                break;
            }
            all.samples.extend(Self::load(dir, width, height, left)?.samples);
        }
        Ok(all)
    }

    /// The pairs that `labels` (a `labels.csv`) lists, their files read by
    /// `read` (given the CSV's relative path).
    pub fn from_labels(
        labels: &str,
        read: impl Fn(&str) -> Result<Vec<u8>, String>,
        width: usize,
        height: usize,
        limit: Option<usize>,
    ) -> Result<Self, String> {
        let (header, lines) = split_labels(labels)?;
        let mut samples = Vec::new();
        for (row, line) in lines.enumerate().take(limit.unwrap_or(usize::MAX)) {
            samples.push(parse_row(&header, line, row, &read, width, height)?);
        }
        if samples.is_empty() {
            return Err("no pairs".into());
        }
        Ok(Self { width, height, samples })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/samples")
    }

    #[test]
    fn load_rows_picks_the_pairs_load_all_has() {
        let dirs = [samples(), samples()];
        let all = Dataset::load_all(&dirs, 160, 128, None).unwrap();
        assert_eq!(Dataset::count_all(&dirs).unwrap(), all.samples.len());
        let rows = [17, 3, 0, 31];
        let some = Dataset::load_rows(&dirs, 160, 128, &rows).unwrap();
        assert_eq!(some.samples.len(), rows.len());
        for (s, &r) in some.samples.iter().zip(&rows) {
            let a = &all.samples[r];
            assert_eq!((s.index, &s.visible, &s.infrared), (a.index, &a.visible, &a.infrared), "row {r}");
            assert_eq!(s.truth.translation, a.truth.translation);
        }
        let err = Dataset::load_rows(&dirs, 160, 128, &[2, all.samples.len()]).unwrap_err();
        assert!(err.contains("past the"), "{err}");
    }
}
