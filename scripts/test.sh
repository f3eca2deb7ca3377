#!/usr/bin/env bash
# The one command that runs every test: style (cargo fmt --check, cargo clippy -D
# warnings), Rust unit, integration and end-to-end tests, the dependency arrows
# (scripts/deps.sh), the import graph (scripts/imports.py), the Python
# interoperability checks (pymavlink, MAVSDK, onnx, onnxruntime) in a venv this script
# creates, and the Pi's build
# (scripts/pi.sh: cross-built for aarch64, its tests and a SITL mission under qemu, the
# Debian package). Exits non-zero when anything fails, after running everything else. It
# ends with the time each part took: the host's tests, and what the Pi's build added
# after them.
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
jobs_to_stop=()
trap 'kill "${jobs_to_stop[@]}" 2>/dev/null || true' EXIT

# Style first (seconds): the tree is formatted. rustfmt and clippy come with rustup's
# default profile; a minimal toolchain gets them here.
cargo fmt --version >/dev/null 2>&1 || rustup component add rustfmt || true
cargo clippy --version >/dev/null 2>&1 || rustup component add clippy || true
phase "cargo fmt --check"
cargo fmt --all --check || failed+=("cargo fmt --check")

if [ "$pi" != 0 ]; then
    mkdir -p "$pi_dir"
    rm -f "$pi_dir/toolchain.ok"
    # The Pi's cross build runs beside the host's build and tests, in this session, at
    # idle priority: it takes only the CPU they leave (about half of two cores while the
    # tests wait on simulated flight in real time). SCHED_IDLE where chrt can set it (an
    # unprivileged process may lower itself): a waking test process preempts it at once,
    # where a nice 19 task may finish its slice first. (Setpoint gaps over the tests'
    # 100 ms bound were seen with the build at nice 19, 119 ms, and without it, 116 ms:
    # the build is not their only cause.)
    # Debian's toolchain (apt: mostly network) installs first.
    background=(nice -n 19)
    if chrt --idle 0 true 2>/dev/null; then background+=(chrt --idle 0); fi
    phase "the Pi's toolchain, then its cross build beside the host's (logs: $pi_dir/)"
    (
        bash scripts/pi.sh toolchain >"$pi_dir/toolchain.log" 2>&1 || exit 1
        touch "$pi_dir/toolchain.ok"
        exec "${background[@]}" bash scripts/pi.sh build >"$pi_dir/build.log" 2>&1
    ) &
    pi_build=$!
    jobs_to_stop+=("$pi_build")
fi

# The venv's wheels download while the host builds.
phase "python venv ($venv), beside the build"
venv_log=$(mktemp)
(
    # pyrealsense2's and Open3D's wheels load the system's libusb-1.0 even without a
    # device; Debian's libusb-1.0-0 where it is missing and we may install it.
    if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1\.0\.so\.0' && [ "$(id -u)" = 0 ] &&
        command -v apt-get >/dev/null; then
        apt-get install -y -q libusb-1.0-0 || { apt-get update -q && apt-get install -y -q libusb-1.0-0; } ||
            echo "libusb-1.0-0 could not be installed: the RealSense and Open3D tests will fail"
    fi
    [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
        -r tests/requirements.txt
) >"$venv_log" 2>&1 &
venv_job=$!
jobs_to_stop+=("$venv_job")

# Every target with `test = true` (`--tests`): libraries, binaries and integration tests,
# but not a target marked `test = false` (a library or binary without unit tests, whose
# harness would be one more compile and link with tract and burn; `--lib --bins` would
# build it anyway). Examples and benchmarks are left to `cargo clippy --all-targets`
# (linking each one would cost CI a minute apiece), and the crates have no doctests
# (their doc blocks are `text`). This also builds the binaries the Python tests run
# (every package with a binary has integration tests). The same
# selection builds and runs: another one (a plain `cargo build`, say) resolves the
# dev-dependencies' features apart and builds tract and burn twice.
cargo_tests=(cargo test --workspace --locked --no-fail-fast --tests)
phase "rust build"
"${cargo_tests[@]}" --no-run

# Seconds, from the lock file (offline: the build fetched every crate): the simulator
# and the MAVLink edge do not link the firmware or tract.
phase "dependency arrows (scripts/deps.sh)"
bash scripts/deps.sh || failed+=("dependency arrows")
# Seconds, from the sources: no file-level import cycle and no cycle of modules, in any
# crate.
phase "import cycles (scripts/imports.py)"
python3 scripts/imports.py || failed+=("import cycles")

# The core alone, with nothing that links std in its graph (as on a bare-metal target):
# inside the workspace another crate's std can hide a call into it (f32::acos did).
phase "the no_std core on its own (cargo check -p hestia-core)"
cargo check -p hestia-core --locked || failed+=("no_std core")

phase "rust tests"
"${cargo_tests[@]}" || failed+=("rust tests")

# Clippy (a check build of its own, examples and benchmarks included) beside the Python
# tests, below them in priority: they mostly wait on sockets and simulated flight.
phase "cargo clippy, beside the python tests"
clippy_log=$(mktemp)
nice -n 10 cargo clippy --workspace --all-targets --locked -- -D warnings >"$clippy_log" 2>&1 &
clippy_job=$!
jobs_to_stop+=("$clippy_job")

if wait "$venv_job"; then
    phase "python interoperability tests"
    export HESTIA_BIN_DIR="${CARGO_TARGET_DIR:-$PWD/target}/debug"
    "$venv/bin/python" -m pytest -q tests/python || failed+=("python tests")
else
    cat "$venv_log"
    failed+=("the python venv")
fi
rm -f "$venv_log"
if ! wait "$clippy_job"; then
    tail -n 60 "$clippy_log"
    failed+=("cargo clippy")
fi
rm -f "$clippy_log"
phase "host tests done"
host_done=$SECONDS

if [ "$pi" != 0 ]; then
    phase "waiting for the Pi's cross build"
    if wait "$pi_build"; then
        cat "$pi_dir/toolchain.log"
        grep '^== pi' "$pi_dir/build.log"
        phase "the Pi's tests, SITL mission and package (scripts/pi.sh)"
        bash scripts/pi.sh test sitl deb || failed+=("the Pi's build")
    elif [ ! -e "$pi_dir/toolchain.ok" ]; then
        cat "$pi_dir/toolchain.log"
        failed+=("the Pi's toolchain")
    else
        tail -n 40 "$pi_dir/build.log"
        failed+=("the Pi's cross build")
    fi
fi

echo "== time: the host's build and tests $host_done s"
[ "$pi" = 0 ] || echo "== time: the Pi's build added $((SECONDS - host_done)) s after them"
if [ ${#failed[@]} -gt 0 ]; then
    phase "FAILED: ${failed[*]}"
    exit 1
fi
phase "all tests passed"
