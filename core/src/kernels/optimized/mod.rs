//! Optimised int8 kernels: the operators of [`reference`](super::reference)
//! that dominate the networks' instructions, with the same signatures, the
//! same checks and the same outputs bit for bit, restructured for speed in
//! portable safe Rust (the loops a target's compiler vectorises or
//! pipelines), and on the Armv7E-M DSP extension where the `arm-dsp`
//! feature turns it on ([`dsp`]). `core/tests/` runs every randomized case
//! of an operator through both and the model executor calls these.

pub mod attention;
pub mod conv;
mod dot;
pub mod dsp;
pub mod elementwise;
pub mod fully_connected;
pub mod implicit;

pub use attention::scse;
pub use conv::{MAX_IM2COL_TAPS, conv2d, conv2d_im2col, transpose_conv2d};
pub use elementwise::add;
pub use fully_connected::fully_connected;
pub use implicit::implicit_query;
