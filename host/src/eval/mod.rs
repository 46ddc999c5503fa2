//! Evaluation the way the papers report it.
//!
//! - [`metrics`]: pose accuracy (VIPE's `E_pos` / `E_ori`, per-axis error
//!   distributions with histograms, the ESA/SPEED+ score) and the quality of
//!   a fused visible + IR image (EN, SD, AG, SF, `Q^AB/F`), all in `f64`,
//!   with JSON output for `orbpose eval --json` and later plots;
//! - [`add`]: ADD and ADD-S at 0.1 · diameter, for objects with a known 3D
//!   model (the implicit-pose family);
//! - [`pipeline`]: the pipeline they measure, int8 (the core) or float (the
//!   checkpoints), on fused, visible-only or IR-only input.

pub mod add;
pub mod metrics;
pub mod pipeline;
