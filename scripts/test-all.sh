#!/usr/bin/env bash
# Every check orbpose has, in the order a reviewer cares about them. This is
# the README's test command and what .ci/run runs. It installs what is
# missing first (scripts/setup.sh), so it passes on a fresh machine.
#
#   ORBPOSE_FUZZ_SECONDS   seconds per fuzz target (default 12)
set -euo pipefail
cd "$(dirname "$0")/.."

fuzz_seconds=${ORBPOSE_FUZZ_SECONDS:-12}
source scripts/linted.sh

step "setup: toolchain targets, QEMU, cargo-fuzz"
bash scripts/setup.sh

step "format"
cargo fmt --all --check
cargo fmt --manifest-path fuzz/Cargo.toml --check

# The embedded, real-board and fuzz builds (scripts/build-targets.sh, two
# lanes: the QEMU firmware; the real boards, then the fuzz targets) run in
# the background beside rustdoc and the host build and tests, at the lowest
# priority: the host build and tests are the longest chain, and they leave a
# core idle for long stretches (candle-core and the host crate compiling
# alone, single-threaded tests), which the background fills. At equal
# priority the two fought for the cores and the cold run took 900 s, little
# better than one after the other. Each lane is a job of its own, so that
# the QEMU tests start as soon as the firmware lane is done, beside the
# other lane's single-threaded links. Each lane's log (times from its own
# start) is shown, and its result checked, when the step that needs it
# comes; if a step here fails first, the exit trap stops both.
step "background: embedded core and firmware, real boards, fuzz build (logs below, after the host tests)"
declare -A lane_pid lane_log
# Job control gives each job a process group of its own, for the trap's
# kill, inside this session: a session of its own (setsid) would also be a
# scheduler autogroup of its own where autogroups are on (as on the 2-core
# machine), which gets an equal share of the cores whatever its nice value.
set -m
for lane in firmware boards; do
    lane_log[$lane]=$(mktemp)
    nice -n 19 bash scripts/build-targets.sh "$lane" </dev/null >"${lane_log[$lane]}" 2>&1 &
    lane_pid[$lane]=$!
done
set +m
trap 'for pid in "${lane_pid[@]}"; do kill -- -"$pid" 2>/dev/null || true; done' EXIT
# Waits for a lane, shows its log and fails the run if the lane failed.
wait_lane() {
    local rc=0
    wait "${lane_pid[$1]}" || rc=$?
    sed 's/^/    | /' "${lane_log[$1]}"
    rm -f "${lane_log[$1]}"
    if [ "$rc" != 0 ]; then
        echo "background lane $1 FAILED (exit $rc): the log above says which step"
        exit 1
    fi
}

step "rustdoc"
RUSTDOCFLAGS="-D warnings" cargo doc --locked --workspace --no-deps

step "host: build with clippy (all crates, tests and bins), then tests (unit, property, conformance, blob, int8-vs-float parity; figures shown)"
linted cargo test --locked --workspace --exclude orbpose-tests -- --show-output

step "background: QEMU firmware lane: waiting, then its log"
wait_lane firmware

step "tests: host-vs-QEMU parity (prints each board's instruction count)"
# --workspace keeps the feature set of the step above (core's dev-dependencies
# turn on getrandom's std, which candle and the host crate see); `-p
# orbpose-tests` alone resolves features afresh and rebuilds them (~110 s).
linted cargo test --locked --workspace --test qemu --test report -- --nocapture

step "background: real boards and fuzz build lane: waiting, then its log"
wait_lane boards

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

# All targets were built in one cargo call (scripts/build-targets.sh); they
# run as many at a time as there are cores (each libFuzzer run is one thread).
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
