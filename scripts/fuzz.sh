#!/usr/bin/env bash
# Fuzzes every parser that meets outside input: `scripts/fuzz.sh SECONDS [TARGET ...]`
# runs each cargo-fuzz target (tests/fuzz/fuzz, nightly + libFuzzer) for SECONDS, from
# seed corpora written by `fuzz-seeds` (our own encoders, the project's config and model
# files, the shared meshes when ../shared/meshes exists), and prints per target the
# executions, coverage and findings. FUZZ_PARALLEL=N runs N targets at once (default 1).
# A finding lands in tests/fuzz/fuzz/artifacts/TARGET/: fix it, then keep it in
# tests/fuzz/regressions/TARGET/, which the test command replays on stable.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=${1:?usage: scripts/fuzz.sh SECONDS [TARGET ...]}
shift
all=(mavlink camera_wire ftp config policy mesh_obj mesh_gltf mesh_stl mesh_ply mesh_off)
targets=("${@:-${all[@]}}")
parallel=${FUZZ_PARALLEL:-1}
fuzz_dir=tests/fuzz/fuzz
logs=$fuzz_dir/logs
mkdir -p "$logs"

if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
    echo "== installing cargo-fuzz"
    cargo +nightly install cargo-fuzz --locked
fi

echo "== seeds"
# The test command's selection: a plain `cargo build` resolves the dev-dependencies'
# features apart and would build tract and burn a second time.
cargo test --workspace --locked --tests --no-run
shared=../shared/meshes
"${CARGO_TARGET_DIR:-target}/debug/fuzz-seeds" "$fuzz_dir/corpus" $([ -d "$shared" ] && echo "$shared")
# A tiny exported policy: a real model the loader checks and runs in milliseconds, where
# the shipped one takes a second an execution.
"${CARGO_TARGET_DIR:-target}/debug/hestia" export --tiny --out "$fuzz_dir/corpus/policy/tiny.onnx" >/dev/null

echo "== build (nightly, address sanitizer, optimised)"
cargo +nightly fuzz build --fuzz-dir "$fuzz_dir" -O

run_one() {
    local t=$1
    mkdir -p "$fuzz_dir/corpus/$t" "$fuzz_dir/artifacts/$t"
    # -rss_limit_mb: an input that makes a parser allocate past 2 GiB is a finding.
    # -timeout: one input over 10 s is a hang.
    cargo +nightly fuzz run --fuzz-dir "$fuzz_dir" -O "$t" "$fuzz_dir/corpus/$t" -- \
        -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
        -artifact_prefix="$fuzz_dir/artifacts/$t/" >"$logs/$t.log" 2>&1 || true
}

echo "== fuzzing ${targets[*]} for $seconds s each, $parallel at a time"
running=0
for t in "${targets[@]}"; do
    run_one "$t" &
    running=$((running + 1))
    if [ "$running" -ge "$parallel" ]; then
        wait -n
        running=$((running - 1))
    fi
done
wait

echo "== results"
printf '%-12s %12s %8s %8s %8s %s\n' target executions exec/s cov ft findings
found=0
for t in "${targets[@]}"; do
    log=$logs/$t.log
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    cov=$(grep -oE 'cov: [0-9]+' "$log" | tail -1 | grep -o '[0-9]*')
    ft=$(grep -oE 'ft: [0-9]+' "$log" | tail -1 | grep -o '[0-9]*')
    n=$(find "$fuzz_dir/artifacts/$t" -type f 2>/dev/null | wc -l)
    found=$((found + n))
    printf '%-12s %12s %8s %8s %8s %s\n' "$t" "${execs:-?}" "${rate:-?}" "${cov:-?}" "${ft:-?}" "$n"
done
if [ "$found" -gt 0 ]; then
    echo "findings under $fuzz_dir/artifacts/ (logs in $logs/)"
    exit 1
fi
