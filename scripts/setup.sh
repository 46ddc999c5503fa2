#!/usr/bin/env bash
# Installs everything the test command needs on a fresh machine of this kind:
# the pinned toolchain's embedded targets and llvm-tools, QEMU 10 for Arm and
# RISC-V (from bookworm-backports, through a private apt configuration so that
# /etc/apt is left alone), and cargo-fuzz for the nightly fuzz runs.
# Idempotent: each step is skipped when its result is already present.
set -euo pipefail
cd "$(dirname "$0")/.."

log() { printf '[setup] %s\n' "$*"; }

# 1. Toolchain pieces (rust-toolchain.toml pins the version and lists them;
#    rustup installs them on first use, this makes it explicit and offline-safe).
toolchain=$(sed -n 's/^channel *= *"\(.*\)"/\1/p' rust-toolchain.toml)
installed_targets=$(rustup target list --installed --toolchain "$toolchain")
# riscv32imafc: the ESP32-P4 board (boards/esp32p4), built in CI, not run.
for t in thumbv7em-none-eabihf riscv32imac-unknown-none-elf riscv32imafc-unknown-none-elf; do
    if ! grep -qx "$t" <<<"$installed_targets"; then
        log "adding target $t"
        rustup target add --toolchain "$toolchain" "$t"
    fi
done
if ! rustup component list --installed --toolchain "$toolchain" | grep -q '^llvm-tools'; then
    log "adding llvm-tools"
    rustup component add --toolchain "$toolchain" llvm-tools
fi
if ! rustup toolchain list | grep -q '^nightly'; then
    log "installing nightly (cargo-fuzz needs it)"
    rustup toolchain install nightly --profile minimal
fi

# 2. QEMU system emulators for the two CI boards.
need_qemu=0
for q in qemu-system-arm qemu-system-riscv32; do
    command -v "$q" >/dev/null 2>&1 || need_qemu=1
done
if [ "$need_qemu" = 1 ]; then
    log "installing qemu-system-arm and qemu-system-riscv from bookworm-backports"
    apt_dir=$(mktemp -d /tmp/orbpose-apt.XXXXXX)
    mkdir -p "$apt_dir/parts" "$apt_dir/lists/partial" "$apt_dir/cache/archives/partial"
    cat >"$apt_dir/sources.list" <<LIST
deb http://deb.debian.org/debian bookworm main
deb http://deb.debian.org/debian bookworm-updates main
deb http://deb.debian.org/debian-security bookworm-security main
deb http://deb.debian.org/debian bookworm-backports main
LIST
    apt_opts=(-o "Dir::Etc::SourceList=$apt_dir/sources.list"
              -o "Dir::Etc::SourceParts=$apt_dir/parts"
              -o "Dir::State::Lists=$apt_dir/lists"
              -o "Dir::Cache=$apt_dir/cache")
    apt-get "${apt_opts[@]}" update -qq
    DEBIAN_FRONTEND=noninteractive apt-get "${apt_opts[@]}" install -y -qq \
        --no-install-recommends -t bookworm-backports qemu-system-arm qemu-system-riscv
    rm -rf "$apt_dir"
fi
qemu-system-arm --version | head -n 1
qemu-system-riscv32 --version | head -n 1

# 3. cargo-fuzz (runs on the nightly toolchain).
if ! command -v cargo-fuzz >/dev/null 2>&1; then
    log "installing cargo-fuzz"
    cargo install --locked cargo-fuzz
fi
log "done"
