#!/usr/bin/env bash
# The one command that runs every test: Rust unit, integration and end-to-end tests,
# then the Python interoperability checks (pymavlink, onnx, onnxruntime) in a venv
# this script creates. Exits non-zero when anything fails.
set -euo pipefail
cd "$(dirname "$0")/.."

export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}
venv=${HESTIA_VENV:-.venv}

echo "== python venv ($venv)"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r tests/requirements.txt

echo "== build"
# Libraries and binaries; `cargo test` adds the tests and examples. Benchmarks are left
# to `cargo bench` (and `cargo clippy --all-targets`), which keeps them compiling.
cargo build --workspace --locked

echo "== rust tests"
# Libraries, binaries and test targets: examples and benchmarks are left to
# `cargo clippy --all-targets` (linking each one would cost CI a minute apiece), and the
# crates have no doctests (their doc blocks are `text`).
cargo test --workspace --locked --no-fail-fast --lib --bins --tests

echo "== python interoperability tests"
export HESTIA_BIN_DIR="${CARGO_TARGET_DIR:-$PWD/target}/debug"
"$venv/bin/python" -m pytest -q tests/python
