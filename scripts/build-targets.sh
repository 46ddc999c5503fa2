#!/usr/bin/env bash
# The builds of scripts/test-all.sh that need no host test result: core alone
# and the QEMU firmware for both embedded targets, the two real-board crates,
# and the fuzz targets. Each has a target directory of its own and is mostly
# one long single-threaded stretch (fat LTO, one codegen unit, nine fuzz
# binaries linked one after another), so test-all.sh runs them in the
# background at the lowest priority, in the core time rustdoc and the host
# build and tests leave idle.
#
# They are two lanes, each one step after another:
#
#   firmware   the QEMU firmware (all the QEMU tests need)
#   boards     the real boards, then the fuzz targets
#
# `build-targets.sh LANE` builds one; with no argument both run side by side
# and each one's log is shown when both are done (it runs alone so). After
# the host tests the background had the machine to itself, and one lane left
# a core idle through every single-threaded link: the cold run's last 247 s
# were this script alone. test-all.sh starts the lanes as two jobs and runs
# the QEMU tests as soon as the firmware lane is done, beside the other.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/linted.sh

embedded_targets=(thumbv7em-none-eabihf riscv32imac-unknown-none-elf)
declare -A board_of=([thumbv7em-none-eabihf]=qemu-m7 [riscv32imac-unknown-none-elf]=qemu-rv32)
# Core's features for each target's lint: the M7 firmware turns on the DSP
# dot products (`arm-dsp`), which only an Arm build compiles.
declare -A core_features_of=([thumbv7em-none-eabihf]=arm-dsp [riscv32imac-unknown-none-elf]=)
# The firmware is built where the QEMU tests build it, so they reuse it.
firmware_target_dir="$PWD/target/qemu"

qemu_firmware() {
    for target in "${embedded_targets[@]}"; do
        board=${board_of[$target]}
        step "core is no_std + no alloc on $target; firmware $board links with no allocator (clippy)"
        # Core alone (no features but the target's DSP one) in the firmware's
        # target directory and profile, so that both share their dependencies'
        # builds.
        CARGO_TARGET_DIR="$firmware_target_dir" cargo clippy --locked --release -p orbpose-core \
            --features "${core_features_of[$target]}" --target "$target" -- -D warnings
        # Linted in check mode, then built by plain rustc: clippy's driver
        # compiles with MIR optimisations off, and the QEMU tests run (and
        # count the instructions of) the binary as it is flashed, built where
        # they reuse this build's dependencies.
        CARGO_TARGET_DIR="$firmware_target_dir" cargo clippy --locked --release -p orbpose-firmware \
            --features "$board" --bins --target "$target" -- -D warnings
        CARGO_TARGET_DIR="$firmware_target_dir" cargo build --locked --release -p orbpose-firmware \
            --features "$board" --bins --target "$target"
    done
}

# The real boards: built and linted, never run (boards/*/README.md). Each is
# its own workspace whose .cargo/config.toml sets the target and the flash
# runner, so cargo runs in its folder; they share one target directory.
boards_target_dir="$PWD/target/boards"
llvm_size="$(rustc --print sysroot)/lib/rustlib/$(rustc -vV | sed -n 's/^host: //p')/bin/llvm-size"
[ -x "$llvm_size" ] || llvm_size=llvm-size  # llvm-tools missing: the system one
declare -A board_elf=([stm32h743]=thumbv7em-none-eabihf/release/orbpose-stm32h743
                      [esp32p4]=riscv32imafc-unknown-none-elf/release/orbpose-esp32p4)
boards_and_fuzz() {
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

    step "fuzz targets: build (nightly, sanitizers)"
    cargo +nightly fuzz build --fuzz-dir fuzz
}

case "${1:-}" in
    firmware) qemu_firmware; exit ;;
    boards) boards_and_fuzz; exit ;;
    "") ;;
    *) echo "usage: $0 [firmware|boards]" >&2; exit 2 ;;
esac

logs=$(mktemp -d)
qemu_firmware >"$logs/firmware" 2>&1 &
firmware_pid=$!
boards_and_fuzz >"$logs/boards" 2>&1 &
boards_pid=$!
firmware_rc=0 boards_rc=0
wait "$firmware_pid" || firmware_rc=$?
wait "$boards_pid" || boards_rc=$?
for lane in firmware boards; do
    echo "--- lane: $lane"
    cat "$logs/$lane"
done
rm -rf "$logs"
if [ "$firmware_rc" != 0 ] || [ "$boards_rc" != 0 ]; then
    echo "a lane FAILED: QEMU firmware exit $firmware_rc, real boards and fuzz exit $boards_rc"
    exit 1
fi
step "targets built"
