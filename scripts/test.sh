#!/usr/bin/env bash
# The one command that runs every test: Rust unit, integration and end-to-end tests, the
# Python interoperability checks (pymavlink, MAVSDK, onnx, onnxruntime) in a venv this
# script creates, and the Pi's build (scripts/pi.sh: cross-built for aarch64, its tests and
# a SITL mission under qemu, the Debian package). Exits non-zero when anything fails, after
# running everything else.
#
#   HESTIA_PI=0   leaves the Pi's build out (it needs root once, to install Debian's
#                 cross toolchain; see scripts/pi.sh)
set -euo pipefail
cd "$(dirname "$0")/.."

export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}
venv=${HESTIA_VENV:-.venv}
pi=${HESTIA_PI:-1}
pi_dir=${HESTIA_PI_TARGET_DIR:-$PWD/target/pi}
failed=()
phase() { echo "== $1 (at $SECONDS s)"; }

if [ "$pi" != 0 ]; then
    mkdir -p "$pi_dir"
    # Debian's cross toolchain (apt: mostly network) installs while the host builds.
    bash scripts/pi.sh toolchain >"$pi_dir/toolchain.log" 2>&1 &
    toolchain=$!
fi

phase "python venv ($venv)"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r tests/requirements.txt

# Libraries, binaries and test targets: examples and benchmarks are left to
# `cargo clippy --all-targets` (linking each one would cost CI a minute apiece), and the
# crates have no doctests (their doc blocks are `text`). This also builds the binaries
# the Python tests run (every package with a binary has integration tests). The same
# selection builds and runs: another one (a plain `cargo build`, say) resolves the
# dev-dependencies' features apart and builds tract and burn twice.
cargo_tests=(cargo test --workspace --locked --no-fail-fast --lib --bins --tests)
phase "rust build"
"${cargo_tests[@]}" --no-run

if [ "$pi" != 0 ] && ! wait "$toolchain"; then
    # The host's tests still run; the failure is reported with the rest at the end.
    cat "$pi_dir/toolchain.log"
    failed+=("the Pi's toolchain")
    pi=0
fi
if [ "$pi" != 0 ]; then
    cat "$pi_dir/toolchain.log"
    # The Pi's cross build uses the cores the host's tests leave idle: they mostly wait on
    # simulated flight in real time (measured: 45% of two cores; the build took the other
    # 55%, and the tests' setpoint gaps stayed as without it). At nice 19 and in this
    # session (so the kernel's autogroups do not undo the nice), it takes only what they
    # leave.
    phase "the Pi's cross build starts, beside the host's tests (log: $pi_dir/build.log)"
    nice -n 19 bash scripts/pi.sh build >"$pi_dir/build.log" 2>&1 &
    pi_build=$!
    trap 'kill "$pi_build" 2>/dev/null || true' EXIT
fi

phase "rust tests"
"${cargo_tests[@]}" || failed+=("rust tests")

phase "python interoperability tests"
export HESTIA_BIN_DIR="${CARGO_TARGET_DIR:-$PWD/target}/debug"
"$venv/bin/python" -m pytest -q tests/python || failed+=("python tests")
phase "host tests done"
host_done=$SECONDS

if [ "$pi" != 0 ]; then
    phase "waiting for the Pi's cross build"
    if wait "$pi_build"; then
        grep '^== pi' "$pi_dir/build.log"
        phase "the Pi's tests, SITL mission and package (scripts/pi.sh)"
        bash scripts/pi.sh test sitl deb || failed+=("the Pi's build")
    else
        tail -n 40 "$pi_dir/build.log"
        failed+=("the Pi's cross build")
    fi
    trap - EXIT
    echo "== the Pi's build added $((SECONDS - host_done)) s after the host's tests"
fi

if [ ${#failed[@]} -gt 0 ]; then
    phase "FAILED: ${failed[*]}"
    exit 1
fi
phase "all tests passed"
