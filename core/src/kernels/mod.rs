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

use crate::KernelError;
use crate::layout::{Tensor, TensorMut};
use reference::conv::{ConvParams, ConvWeights};

/// The signature the dense convolutions share, forward and transposed,
/// reference and optimised: what a caller that picks one at run time (the
/// conformance runner, the `kernels` fuzz target) holds.
pub type ConvKernel = fn(Tensor<'_>, &ConvWeights<'_>, &ConvParams, TensorMut<'_>) -> Result<(), KernelError>;
