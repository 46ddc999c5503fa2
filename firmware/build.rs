//! Picks the memory layout for the target being built, links the board bins
//! with their runtime's `link.x`, and stages the VIPE fixture.
//!
//! Bare-metal targets built for a QEMU bin (feature `qemu-m7` or
//! `qemu-rv32`) get `memory/<board>.x` copied to `OUT_DIR/memory.x`,
//! where the runtime's linker script (cortex-m-rt, riscv-rt with its `memory`
//! feature) includes it. `-Tlink.x` goes to the bins only, so the library and
//! its host tests link normally. Host targets get no layout.
//!
//! Every target gets the fixture files that `src/fixture.rs` embeds:
//! copies of [`FIXTURE_FILES`] from the directory named by
//! `ORBPOSE_VIPE_FIXTURE`, or empty files when it is unset or empty. Cargo
//! runs this script in `firmware/`, so a relative path is taken from there:
//! give an absolute one (the QEMU tests do).

use std::env;
use std::error::Error;
use std::fs;
use std::path::{Path, PathBuf};

/// The environment variable naming the fixture directory.
const FIXTURE_ENV: &str = "ORBPOSE_VIPE_FIXTURE";

/// The fixture's files: the visible frames (RGB565) and the IR frames
/// (VoSPI segments) the simulated cameras send, and the implicit-pose
/// network's scene.
const FIXTURE_FILES: [&str; 3] = ["visible.rgb565", "infrared.vospi", "implicit.scene"];

/// The memory layout for `target`, if it is one of the boards' targets.
fn memory_layout(target: &str) -> Option<&'static str> {
    match target {
        "thumbv7em-none-eabihf" => Some("memory/mps2-an500.x"),
        t if t.starts_with("riscv32") && t.ends_with("-none-elf") => Some("memory/qemu-virt-rv32.x"),
        _ => None,
    }
}

/// Writes `bytes` to `path` unless it already holds exactly them (an
/// untouched file keeps its mtime, so nothing downstream rebuilds).
fn write_if_changed(path: &Path, bytes: &[u8]) -> Result<(), Box<dyn Error>> {
    if fs::read(path).is_ok_and(|old| old == bytes) {
        return Ok(());
    }
    fs::write(path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}

/// Stages the fixture files in `out_dir`.
fn stage_fixture(out_dir: &Path) -> Result<(), Box<dyn Error>> {
    println!("cargo:rerun-if-env-changed={FIXTURE_ENV}");
    let dir = env::var_os(FIXTURE_ENV).filter(|d| !d.is_empty()).map(PathBuf::from);
    for file in FIXTURE_FILES {
        let bytes = match &dir {
            Some(dir) => {
                let source = dir.join(file);
                println!("cargo:rerun-if-changed={}", source.display());
                fs::read(&source).map_err(|e| format!("{FIXTURE_ENV}: cannot read {}: {e}", source.display()))?
            }
            None => Vec::new(),
        };
        write_if_changed(&out_dir.join(file), &bytes)?;
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn Error>> {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=memory");
    let out_dir = PathBuf::from(env::var("OUT_DIR")?);
    stage_fixture(&out_dir)?;
    let target = env::var("TARGET")?;
    // Only the QEMU bins link with these layouts; a board crate that uses
    // this library brings its own memory.x.
    let qemu_bin = env::var_os("CARGO_FEATURE_QEMU_M7").is_some() || env::var_os("CARGO_FEATURE_QEMU_RV32").is_some();
    let Some(layout) = memory_layout(&target).filter(|_| qemu_bin) else {
        return Ok(());
    };
    println!("cargo:rerun-if-changed={layout}");
    let manifest_dir = PathBuf::from(env::var("CARGO_MANIFEST_DIR")?);
    fs::copy(manifest_dir.join(layout), out_dir.join("memory.x"))?;
    println!("cargo:rustc-link-search={}", out_dir.display());
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    Ok(())
}
