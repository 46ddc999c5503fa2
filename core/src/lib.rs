//! # orbpose-core
//!
//! The on-board half of orbpose: everything that runs on the spacecraft.
//!
//! ## Guarantees
//!
//! - **`no_std`, no `alloc`.** Nothing here allocates; every buffer is a
//!   slice the caller owns (in firmware: a `static`). The crate builds for
//!   `thumbv7em-none-eabihf` and `riscv32imac-unknown-none-elf`, and the
//!   firmware links it without a global allocator.
//! - **No panics from input.** Every public entry point validates shapes and
//!   parameters first and returns a [`KernelError`] for anything
//!   inconsistent; the computation that follows only indexes through checked
//!   access or iterators, and all integer arithmetic is proven in range by
//!   that validation (accumulator depth included) or is explicitly wrapping
//!   where TFLite's reference relies on two's-complement behaviour.
//!   `clippy::unwrap_used`, `expect_used`, `panic` and `indexing_slicing` are
//!   denied outside tests.
//! - **Bit-exact TFLite int8 semantics.** The kernels in
//!   [`kernels::reference`] follow TFLite's reference kernels exactly:
//!   per-channel symmetric int8 weights, asymmetric int8 activations, int32
//!   bias, and requantisation by [`quant::Requant::apply`] (multiplier + shift,
//!   double rounding). They reproduce every CMSIS-NN conformance vector bit
//!   for bit.
//! - **Deterministic.** Integer-only evaluation gives the same bytes on
//!   x86-64, Cortex-M7 and RISC-V. The only floating point in the crate is in
//!   table and multiplier *construction* ([`quant::quantize_multiplier`],
//!   [`kernels::reference::activation::Lut::sigmoid`]), done in `f64` through
//!   the pure-software `libm`, so it too is identical on every target.
//!   The exceptions are the implicit-pose family's geometry, floating point
//!   by nature: [`rotation`] (9D to SO(3) by SVD, `f32`) and [`pnp`] (EPnP,
//!   RANSAC, Gauss–Newton, `f64`), on nalgebra and `libm`; their agreement
//!   across targets is not yet tested.
//!
//! ## Layout
//!
//! Activations are NHWC and weights OHWI; [`layout`] is the one place that
//! defines both. Modules follow the data flow: [`quant`] (arithmetic),
//! [`layout`] (tensors), [`kernels`] (operators), [`model`] (descriptions,
//! blobs, the executor, the pipelines). [`camera`] moves frames from the
//! sensors over DMA (ping-pong buffers, timeouts, overruns); [`frame`],
//! [`vospi`] and [`ir`] decode them; [`register`] maps each camera's image
//! onto the network grid by a calibrated fixed-point affine map,
//! bilinearly; [`telemetry`] packs pose reports and diagnostics as CCSDS
//! space packets (PUS-C, CRC-16) and decodes the telecommands that answer
//! them. [`pose`] fixes the frames and conventions; [`orientation`] is
//! VIPE's soft classification, [`rotation`] and [`pnp`] the implicit-pose
//! family's rotation head and classical PnP baseline.
#![no_std]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing,
        clippy::todo,
        clippy::unimplemented
    )
)]

pub mod camera;
pub mod color;
pub mod error;
pub mod frame;
pub mod ir;
pub mod kernels;
pub mod layout;
pub mod model;
pub mod orientation;
pub mod pnp;
pub mod pose;
pub mod quant;
pub mod register;
pub mod roi;
pub mod rotation;
pub mod telemetry;
pub mod vospi;

pub use error::KernelError;
pub use layout::{Shape, Tensor, TensorMut};
pub use quant::{Activation, Requant};
