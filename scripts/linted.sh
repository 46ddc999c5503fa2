# Sourced by scripts/test-all.sh and scripts/build-targets.sh.
#
# clippy-driver is rustc with clippy's lints added: set as cargo's workspace
# wrapper it lints every workspace crate it compiles and still emits the real
# artifacts. `cargo clippy` does the same in check mode, so a clippy step
# followed by a build compiles every crate twice; `linted cargo build|test`
# lints (-D warnings) and builds in one pass. Its artifacts are compiled with
# MIR optimisations off (clippy's driver sets that), which is fine for tests
# but not for a binary whose instructions are counted: the QEMU tests' nested
# firmware builds drop the wrapper (tests/src/qemu.rs), and
# scripts/build-targets.sh lints the firmware in check mode and builds it plain.
clippy_driver="$(rustc --print sysroot)/bin/clippy-driver"
linted() { RUSTC_WORKSPACE_WRAPPER="$clippy_driver" CLIPPY_ARGS=-Dwarnings "$@"; }

started=${started:-$(date +%s)}
step() { printf '\n==> [%4ss] %s\n' "$(($(date +%s) - started))" "$*"; }
