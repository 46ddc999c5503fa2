//! Links the bin with esp-hal's `linkall.x` (memory layout, sections, ROM
//! symbols; esp-hal's build script puts it on the search path).

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rustc-link-arg-bins=-Tlinkall.x");
}
