//! `orbpose results DIR`: the VIPE paper's tables (its Tables 5, 6, 7 and
//! 9) in Markdown, from the `orbpose eval --json` reports that
//! `scripts/results-vipe.sh` leaves in DIR.
//!
//! A report is named `VARIANT.SET.PRECISION.json`:
//!
//! - VARIANT: `full` (VIPE as shipped, M = 9), `visible` and `infrared` (the
//!   pose network alone on one sensor; `visible` is also the no-fusion
//!   ablation), `no-eca` (fusion without ECA), `no-msf` (pose network with
//!   one ConvBlock branch), `m5`, `m7`, `m11` (other bin counts);
//! - SET: `test`, `dark-scene`, `overexposure`, `dark`, `gaussian`,
//!   `poisson` (the renderer's conditions on the test split);
//! - PRECISION: `float` or `int8`.
//!
//! `DIR/settings.json`, when present, is quoted above the tables (training
//! budget, data, commit). A missing report leaves `–` in its cells and is
//! listed under the tables, never silently dropped.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::Value;

/// Options of `orbpose results`.
#[derive(Debug, Clone, clap::Args)]
pub struct ResultsArgs {
    /// Folder of `VARIANT.SET.PRECISION.json` eval reports.
    pub dir: PathBuf,
    /// Write the Markdown here instead of printing it.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

const PRECISIONS: [&str; 2] = ["float", "int8"];
const PERTURBATIONS: [&str; 4] = ["overexposure", "dark", "gaussian", "poisson"];

struct Reports<'a> {
    dir: &'a Path,
    missing: Vec<String>,
}

impl Reports<'_> {
    fn get(&mut self, variant: &str, set: &str, precision: &str) -> Option<Value> {
        let name = format!("{variant}.{set}.{precision}.json");
        let value = std::fs::read_to_string(self.dir.join(&name)).ok().and_then(|t| serde_json::from_str(&t).ok());
        if value.is_none() && !self.missing.contains(&name) {
            self.missing.push(name);
        }
        value
    }

    /// `E_pos mm | E_ori ° | ESA` cells, float then int8 for each.
    fn cells(&mut self, variant: &str, set: &str, keys: &[(&str, usize)]) -> String {
        let reports: Vec<Option<Value>> = PRECISIONS.iter().map(|p| self.get(variant, set, p)).collect();
        let mut row = String::new();
        for &(key, decimals) in keys {
            for r in &reports {
                let cell = r
                    .as_ref()
                    .and_then(|r| r[key].as_f64())
                    .map_or_else(|| "–".to_owned(), |v| format!("{v:.decimals$}"));
                let _ = write!(row, " {cell} |");
            }
        }
        row
    }
}

const POSE_KEYS: [(&str, usize); 3] = [("e_pos_mm", 1), ("e_ori_deg", 2), ("esa_score", 4)];
const ERROR_KEYS: [(&str, usize); 2] = [("e_pos_mm", 1), ("e_ori_deg", 2)];

fn header(out: &mut String, first: &str, groups: &[&str]) {
    let _ = write!(out, "| {first} |");
    for g in groups {
        for p in PRECISIONS {
            let _ = write!(out, " {g} {p} |");
        }
    }
    let _ = write!(out, "\n|---|");
    for _ in 0..groups.len() * PRECISIONS.len() {
        out.push_str("---:|");
    }
    out.push('\n');
}

/// The Markdown of the four tables from the reports in `dir`.
pub fn tables(dir: &Path) -> String {
    let mut r = Reports { dir, missing: Vec::new() };
    let mut out = String::new();
    if let Ok(settings) = std::fs::read_to_string(dir.join("settings.json")) {
        let _ = writeln!(out, "Settings of this run (`{}`):\n\n```json\n{}\n```\n", dir.display(), settings.trim());
    }
    let pose_groups = ["E_pos (mm)", "E_ori (°)", "ESA score"];

    out.push_str("### Input (the paper's Table 5): test split\n\n");
    header(&mut out, "input", &pose_groups);
    for (variant, label) in [("visible", "visible"), ("infrared", "infrared"), ("full", "fused (VIPE)")] {
        let _ = writeln!(out, "| {label} |{}", r.cells(variant, "test", &POSE_KEYS));
    }

    out.push_str("\n### Ablation (Table 6): test split and dark scene\n\n");
    header(&mut out, "model", &["E_pos (mm)", "E_ori (°)", "dark E_pos (mm)", "dark E_ori (°)"]);
    for (variant, label) in [("visible", "no fusion"), ("no-eca", "no ECA"), ("no-msf", "no MSF"), ("full", "VIPE")] {
        let normal = r.cells(variant, "test", &ERROR_KEYS);
        let dark = r.cells(variant, "dark-scene", &ERROR_KEYS);
        let _ = writeln!(out, "| {label} |{normal}{dark}");
    }

    out.push_str("\n### Bins per axis M (Table 7): test split\n\n");
    header(&mut out, "M", &pose_groups);
    for (variant, label) in [("m5", "5"), ("m7", "7"), ("full", "9"), ("m11", "11")] {
        let _ = writeln!(out, "| {label} |{}", r.cells(variant, "test", &POSE_KEYS));
    }

    out.push_str("\n### Perturbations of the visible image (Table 9)\n\n");
    header(
        &mut out,
        "perturbation",
        &["visible E_pos (mm)", "visible E_ori (°)", "fused E_pos (mm)", "fused E_ori (°)"],
    );
    for set in PERTURBATIONS {
        let visible = r.cells("visible", set, &ERROR_KEYS);
        let fused = r.cells("full", set, &ERROR_KEYS);
        let _ = writeln!(out, "| {set} |{visible}{fused}");
    }

    if !r.missing.is_empty() {
        let _ = write!(out, "\nMissing reports (`–` above): {}.\n", r.missing.join(", "));
    }
    out
}

/// Runs `orbpose results`.
pub fn run(a: &ResultsArgs) -> Result<(), String> {
    if !a.dir.is_dir() {
        return Err(format!("{} is not a folder", a.dir.display()));
    }
    let md = tables(&a.dir);
    match &a.out {
        Some(path) => std::fs::write(path, md).map_err(|e| format!("cannot write {}: {e}", path.display())),
        None => {
            print!("{md}");
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_quote_the_reports_and_list_the_missing_ones() {
        let dir = std::env::temp_dir().join(format!("orbpose-results-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let report =
            |e_pos: f64, e_ori: f64| format!(r#"{{"e_pos_mm": {e_pos}, "e_ori_deg": {e_ori}, "esa_score": 0.5}}"#);
        std::fs::write(dir.join("full.test.int8.json"), report(123.45, 6.789)).unwrap();
        std::fs::write(dir.join("full.test.float.json"), report(120.0, 6.5)).unwrap();
        std::fs::write(dir.join("visible.gaussian.int8.json"), report(999.0, 42.0)).unwrap();
        let md = tables(&dir);
        // The fused row of Table 5: float then int8 for each figure.
        assert!(md.contains("| fused (VIPE) | 120.0 | 123.5 | 6.50 | 6.79 | 0.5000 | 0.5000 |"), "{md}");
        // M = 9 is the full model.
        assert!(md.contains("| 9 | 120.0 | 123.5 |"), "{md}");
        assert!(md.contains("| gaussian | – | 999.0 | – | 42.00 |"), "{md}");
        assert!(md.contains("Missing reports") && md.contains("m5.test.float.json"), "{md}");
        assert!(!md.contains("full.test.int8.json,"), "{md}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
