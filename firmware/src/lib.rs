//! # orbpose-firmware
//!
//! The on-board programs of orbpose, one bin per board, and the code they
//! share.
//!
//! ## Guarantees
//!
//! - **`no_std`, no `alloc`, no panics.** The library builds for the host as
//!   well as for `thumbv7em-none-eabihf` and `riscv32imac-unknown-none-elf`;
//!   everything it computes is a `static` or a stack array sized by
//!   constants, and every failure is a value
//!   ([`KernelError`](orbpose_core::KernelError),
//!   [`PipelineError`](orbpose_core::model::pipeline::PipelineError)). `clippy::unwrap_used`, `expect_used`, `panic` and
//!   `indexing_slicing` are denied outside tests.
//! - **Same code everywhere.** [`smoke::run`] and [`vipe::run`] are what
//!   the board bins run and what the host tests compare them against, so the
//!   two can only agree if the int8 core is deterministic across targets.
//!
//! ## Layout
//!
//! [`smoke`] holds the smoke network; [`vipe`] runs the whole VIPE pipeline
//! (fusion and pose networks, orientation decode) on the frame pair of the
//! build-time [`fixture`]; [`report`] prints both results in the line format
//! the QEMU tests parse; [`static_buffer`] gives the bins their large
//! buffers as statics; [`program`] is the sequence every bin runs (smoke,
//! then VIPE, then the implicit-pose network, then the report);
//! [`implicit`] runs the implicit-pose network, DP-PnP and the EPnP
//! baseline on one region of interest; [`boards`] has one module per board, compiled only
//! for that board's feature and architecture; [`drivers`] configures the
//! cameras (OV5640 over SCCB, the Lepton's CCI) through `embedded-hal`
//! traits. The bins in `src/bin/` wire a board to the runs:
//!
//! | bin | feature | target | QEMU machine |
//! |---|---|---|---|
//! | `qemu-m7` | `qemu-m7` | `thumbv7em-none-eabihf` | `mps2-an500` (Cortex-M7) |
//! | `qemu-rv32` | `qemu-rv32` | `riscv32imac-unknown-none-elf` | `virt` (RV32) |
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

#[cfg(test)]
extern crate std;

pub mod boards;
pub mod downlink;
pub mod drivers;
pub mod fixture;
pub mod flight;
pub mod frame_loop;
pub mod implicit;
pub mod placed;
pub mod program;
pub mod report;
pub mod smoke;
pub mod stack;
pub mod static_buffer;
pub mod vipe;
