//! Cross-crate tests of orbpose (see `tests/`), and the helpers they share.
//!
//! [`qemu`] builds a board's firmware bin, runs it under QEMU with exact
//! instruction counting and parses its report, so the parity test and any
//! later report tool drive the boards the same way. [`fixture`] renders
//! the camera fixture (scenes as the sensors send them) that the firmware
//! embeds, and runs the same flight program on the host.

pub mod fixture;
pub mod qemu;
