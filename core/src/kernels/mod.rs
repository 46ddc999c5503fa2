//! int8 operators.
//!
//! [`reference`](mod@reference) holds the readable reference kernels: the definition of
//! each operator's semantics (TFLite's reference kernels, exactly).
//! [`optimized`] holds faster kernels beside them with the same signatures,
//! checked against them by randomized tests and bit-exact with them.

pub mod geometry;
pub mod optimized;
pub mod reference;

pub use geometry::{Axis, Geometry};
