#!/usr/bin/env bash
# Every check orbpose has, in the order a reviewer cares about them. This is
# the README's test command and what .ci/run runs. It installs what is
# missing first (scripts/setup.sh), so it passes on a fresh machine.
#
#   ORBPOSE_FUZZ_SECONDS   seconds per fuzz target (default 12)
set -euo pipefail
cd "$(dirname "$0")/.."

fuzz_seconds=${ORBPOSE_FUZZ_SECONDS:-12}
embedded_targets=(thumbv7em-none-eabihf riscv32imac-unknown-none-elf)
declare -A board_of=([thumbv7em-none-eabihf]=qemu-m7 [riscv32imac-unknown-none-elf]=qemu-rv32)
# The firmware is built where the QEMU tests build it, so they reuse it.
firmware_target_dir="$PWD/target/qemu"

# clippy-driver is rustc with clippy's lints added: set as cargo's workspace
# wrapper it lints every workspace crate it compiles and still emits the real
# artifacts. `cargo clippy` does the same in check mode, so a clippy step
# followed by a build compiles every crate twice; `linted cargo build|test`
# lints (-D warnings) and builds in one pass. The QEMU tests' nested firmware
# builds inherit the wrapper, so they reuse the linted firmware build.
clippy_driver="$(rustc --print sysroot)/bin/clippy-driver"
linted() { RUSTC_WORKSPACE_WRAPPER="$clippy_driver" CLIPPY_ARGS=-Dwarnings "$@"; }

started=$(date +%s)
step() { printf '\n==> [%4ss] %s\n' "$(($(date +%s) - started))" "$*"; }

step "setup: toolchain targets, QEMU, cargo-fuzz"
bash scripts/setup.sh

step "format"
cargo fmt --all --check
cargo fmt --manifest-path fuzz/Cargo.toml --check

for target in "${embedded_targets[@]}"; do
    board=${board_of[$target]}
    step "core is no_std + no alloc on $target; firmware $board links with no allocator (clippy)"
    # Core alone (no features) in the firmware's target directory and
    # profile, so that both share their dependencies' builds.
    CARGO_TARGET_DIR="$firmware_target_dir" cargo clippy --locked --release -p orbpose-core \
        --target "$target" -- -D warnings
    CARGO_TARGET_DIR="$firmware_target_dir" linted cargo build --locked --release -p orbpose-firmware \
        --features "$board" --bins --target "$target"
done

# The real boards: built and linted, never run (boards/*/README.md). Each is
# its own workspace whose .cargo/config.toml sets the target and the flash
# runner, so cargo runs in its folder; they share one target directory.
boards_target_dir="$PWD/target/boards"
llvm_size="$(rustc --print sysroot)/lib/rustlib/$(rustc -vV | sed -n 's/^host: //p')/bin/llvm-size"
[ -x "$llvm_size" ] || llvm_size=llvm-size  # llvm-tools missing: the system one
declare -A board_elf=([stm32h743]=thumbv7em-none-eabihf/release/orbpose-stm32h743
                      [esp32p4]=riscv32imafc-unknown-none-elf/release/orbpose-esp32p4)
for b in stm32h743 esp32p4; do
    step "real board $b: format, release build with clippy (not run), section sizes"
    (
        cd "boards/$b"
        export CARGO_TARGET_DIR="$boards_target_dir"
        cargo fmt --check
        linted cargo build --locked --release
    )
    python3 boards/sizes.py "$llvm_size" "$b" "$boards_target_dir/${board_elf[$b]}"
done

step "rustdoc"
RUSTDOCFLAGS="-D warnings" cargo doc --locked --workspace --no-deps

step "host: build with clippy (all crates, tests and bins), then tests (unit, property, conformance, blob, int8-vs-float parity; figures shown)"
linted cargo test --locked --workspace --exclude orbpose-tests -- --show-output

step "tests: host-vs-QEMU parity (prints each board's instruction count)"
# --workspace keeps the feature set of the step above (core's dev-dependencies
# turn on getrandom's std, which candle and the host crate see); `-p
# orbpose-tests` alone resolves features afresh and rebuilds them (~110 s).
linted cargo test --locked --workspace --test qemu --test report -- --nocapture

step "fuzz (${fuzz_seconds}s per target)"
# Seed the blob target with a real exported blob, truncated and bit-flipped.
seeds=fuzz/corpus/blob
mkdir -p "$seeds"
# The orbpose binary the test step built for the host's integration tests:
# `cargo run -p orbpose-host` would resolve features for that package alone
# and rebuild the host crate and candle first.
orbpose_bin="${CARGO_TARGET_DIR:-target}/debug/orbpose"
for model in vipe-fusion test-net; do
    "$orbpose_bin" quantize --model "$model" --init-seed 7 --out "$seeds/$model.blob"
done
python3 - "$seeds" <<'PY'
import sys, pathlib
d = pathlib.Path(sys.argv[1])
for name in ["vipe-fusion", "test-net"]:
    b = bytearray((d / f"{name}.blob").read_bytes())
    (d / f"{name}-truncated.blob").write_bytes(b[: len(b) * 2 // 3])
    for i, at in enumerate([5, 50, 200, len(b) // 2, len(b) - 2]):
        c = bytearray(b); c[at] ^= 1 << (i % 8); (d / f"{name}-flip{i}.blob").write_bytes(c)
PY

# All targets built in one cargo call, then run as many at a time as there
# are cores (each libFuzzer run is one thread).
cargo +nightly fuzz build --fuzz-dir fuzz
fuzz_logs=$(mktemp -d)
fuzz_one() {
    local rc=0
    cargo +nightly fuzz run --fuzz-dir fuzz "$1" -- -max_total_time="$fuzz_seconds" >"$fuzz_logs/$1.log" 2>&1 || rc=$?
    echo "$rc" >"$fuzz_logs/$1.rc"
}
fuzz_targets=$(cargo +nightly fuzz list --fuzz-dir fuzz)
for target in $fuzz_targets; do
    while [ "$(jobs -rp | wc -l)" -ge "$(nproc)" ]; do wait -n || true; done
    fuzz_one "$target" &
done
wait
fuzz_failed=0
for target in $fuzz_targets; do
    if [ "$(cat "$fuzz_logs/$target.rc")" != 0 ]; then
        tail -n 60 "$fuzz_logs/$target.log"
        echo "fuzz target $target FAILED (reproducer under fuzz/artifacts/$target/)"
        fuzz_failed=1
    else
        echo "fuzz $target: $(grep -E '^#[0-9]+[[:space:]]+DONE' "$fuzz_logs/$target.log" | tail -n 1)"
    fi
done
rm -rf "$fuzz_logs"
[ "$fuzz_failed" = 0 ] || exit 1

step "all checks passed in $(($(date +%s) - started)) s"
