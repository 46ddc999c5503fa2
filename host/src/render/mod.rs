//! # BVPE-synth: registered visible + LWIR pairs of a spacecraft, on demand
//!
//! The VIPE paper's BVPE data set (registered visible/IR pairs of a
//! satellite model with ground-truth pose) is not public; this renderer
//! makes data like it, **byte-identical for the same command and seed on
//! any machine**, for training, evaluation, parity and firmware tests.
//!
//! Guarantees:
//!
//! - **Deterministic.** Every random choice about pair `i` comes from
//!   streams keyed by `(seed, split, i, purpose)` (`render/rng.rs`), never from
//!   thread order; pixel values are decided by IEEE-exact arithmetic and
//!   `libm` (pure Rust), not the platform's maths library.
//! - **One frame convention.** Poses, the camera frame, the Euler order and
//!   the camera are `orbpose_core::pose`'s: `Camera::VIPE_1920` resampled to
//!   the output size (640×512 by default), `R = Rz·Ry·Rx`.
//! - **Registered.** The IR image is rendered through the same camera in
//!   the same pass as the visible one.
//! - **IR is physics, not a filter.** It depends on the sun, the Earth and
//!   the materials' α and ε, never on the visible exposure or light level.
//!
//! Data flow: [`scene::sample_scene`] (pose, sun, Earth) →
//! [`renderer::Renderer::render`] (shadow map, thermal balance, z-buffer,
//! shading, sensors) → [`condition`] (the paper's perturbations) →
//! [`dataset::write_dataset`] (PNGs, `labels.csv`, `manifest.json`).
//!
//! For the implicit-pose family (GDR-Net style) the renderer also knows
//! several [`objects`] (the spacecraft, a rocket body, a panel fragment),
//! places them together ([`scene::sample_companions`]) and gives
//! [`ground_truth`] beside each pair: instance mask, model-coordinate map,
//! surface-region map, boxes and visibility. Single-object output without
//! ground truth is byte-identical to what it was before these existed.

pub mod cli;
pub mod condition;
pub mod dataset;
pub mod ground_truth;
pub mod image;
pub mod import;
pub mod material;
pub mod mesh;
pub mod objects;
mod raster;
pub mod renderer;
mod rng;
pub mod scene;
pub mod spacecraft;
pub mod thermal;

use std::fmt;
use std::path::PathBuf;

pub use condition::Condition;
pub use dataset::{DatasetSpec, OutputOptions, Pair, render_pair, write_dataset};
pub use ground_truth::{GroundTruth, ObjectTruth, XyzEncoding};
pub use image::{Grey16Image, Rgb16Image, RgbImage};
pub use mesh::{Mesh, MeshError};
pub use objects::{ObjectModel, Symmetry, catalogue};
pub use renderer::{Frame, RenderSettings, Renderer};
pub use scene::{PairKey, Scene, Split, sample_companions, sample_scene};
pub use spacecraft::default_spacecraft;
pub use thermal::IrCalibration;

/// Why rendering could not be done. Every variant prints as one line.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum RenderError {
    /// A file or folder could not be read or written.
    Io {
        /// The path.
        path: PathBuf,
        /// The operating system's reason.
        message: String,
    },
    /// A model file could not be loaded.
    Model {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The mesh is unusable.
    Mesh(MeshError),
    /// A PNG could not be encoded.
    Png {
        /// The file it was for.
        path: PathBuf,
        /// The encoder's reason.
        message: String,
    },
    /// A setting or argument is invalid.
    Settings(String),
}

impl fmt::Display for RenderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { path, message } => write!(f, "{}: {message}", path.display()),
            Self::Model { path, reason } => write!(f, "cannot load model {}: {reason}", path.display()),
            Self::Mesh(e) => write!(f, "unusable model: {e}"),
            Self::Png { path, message } => write!(f, "cannot encode {}: {message}", path.display()),
            Self::Settings(message) => f.write_str(message),
        }
    }
}

impl std::error::Error for RenderError {}
