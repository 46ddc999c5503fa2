//! Reference int8 kernels: TFLite's reference semantics, written plainly.
//!
//! Every kernel takes validated [`Tensor`](crate::Tensor)s, checks all of
//! its parameters against them *before* writing anything, and returns a
//! [`KernelError`] for anything inconsistent.

pub mod activation;
pub mod attention;
pub mod concat;
pub mod conv;
pub mod elementwise;
pub mod fully_connected;
pub mod implicit;
pub mod pad;
pub mod pool;
pub mod resize;

pub use activation::{Lut, clamp, clamp_in_place};
pub use attention::{EcaParams, ScseParams, eca, scse};
pub use concat::{ConcatInput, concat_channels};
pub use conv::{ConvParams, ConvWeights, conv2d, depthwise_conv2d, transpose_conv2d};
pub use elementwise::{AddParams, MulParams, add, mul, mul_broadcast};
pub use fully_connected::{FullyConnectedParams, fully_connected};
pub use implicit::{AxisTable, ImplicitQueryParams, implicit_query, query_axis};
pub use pad::{Padding4, pad};
pub use pool::{PoolParams, avg_pool, global_avg_pool, max_pool};
pub use resize::{ResizeBilinearParams, resize_bilinear};

use crate::KernelError;

/// Sum over `a` and `b` of `(a + a_offset) * (b + b_offset)`.
///
/// The caller has checked the depth with [`crate::quant::check_depth`], so
/// the sum fits in `i32`.
#[inline]
pub(crate) fn dot(a: &[i8], a_offset: i32, b: &[i8], b_offset: i32) -> i32 {
    a.iter().zip(b).map(|(&x, &w)| (i32::from(x) + a_offset) * (i32::from(w) + b_offset)).sum()
}

/// Borrowed element or a [`KernelError::LengthMismatch`]: used where
/// validation already proves the index is in bounds, so the error is
/// unreachable but still a value rather than a panic.
#[inline]
pub(crate) fn get<T: Copy>(data: &[T], index: usize) -> Result<T, KernelError> {
    data.get(index).copied().ok_or(KernelError::LengthMismatch)
}
