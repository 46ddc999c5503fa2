//! Puts this board's `memory.x` on the linker's search path and links the
//! bin with cortex-m-rt's `link.x` (which includes it).
//!
//! `orbpose-firmware`'s build script publishes a `memory.x` too (the QEMU
//! mps2-an500 layout, for the same target triple). Cargo passes this
//! package's search paths first, so the linker finds this one; should that
//! ever change, `src/main.rs` references a symbol that only this `memory.x`
//! defines, and the link fails instead of placing the buffers wrongly.

use std::env;
use std::error::Error;
use std::fs;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn Error>> {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=memory.x");
    let out_dir = PathBuf::from(env::var("OUT_DIR")?);
    let manifest_dir = PathBuf::from(env::var("CARGO_MANIFEST_DIR")?);
    fs::copy(manifest_dir.join("memory.x"), out_dir.join("memory.x"))?;
    println!("cargo:rustc-link-search={}", out_dir.display());
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    Ok(())
}
