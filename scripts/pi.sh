#!/usr/bin/env bash
# The companion on the Raspberry Pi's architecture (aarch64): cross-built with Debian's
# Rust, its tests run under qemu as a Pi 4 (Cortex-A72) and a Pi 5 (Cortex-A76), a SITL
# mission flown by the aarch64 build under qemu against the host's vehicle, and the
# Debian package built, installed and removed in a throwaway root.
#
#   scripts/pi.sh [STEP...]      STEP: toolchain build test sitl deb (default: all, in order)
#
# rustup cannot fetch the aarch64 standard library on these machines, so the Pi build
# uses Debian's toolchain (rustc-web, /usr/bin/rustc and /usr/bin/cargo) with
# libstd-rust-web-dev:arm64; the host build stays on rustup's. Both build the same
# Cargo.lock (--locked). The `toolchain` step installs what is missing (as root, from
# Debian's packages). The host's binaries (`hestia`, `hestia-vehicle`) come from the
# workspace's debug build, made here if missing.
#
# Environment: HESTIA_PI_TARGET_DIR (default target/pi) holds the aarch64 build, apart
# from the host's so neither toolchain invalidates the other's.

set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

readonly TRIPLE=aarch64-unknown-linux-gnu
# The aarch64 C library qemu runs the binaries with: Debian's multiarch libc6:arm64
# (/lib/ld-linux-aarch64.so.1), not the cross linker's copy in /usr/aarch64-linux-gnu.
# Under this qemu (7.2) the cross package's glibc (2.36-8cross1) spins forever in
# pthread_create, even for a C program: every test binary (libtest spawns a thread per
# test) and the companion's workers hung; the multiarch glibc (2.36-9+deb12u*) runs them.
readonly LOADER=/lib/ld-linux-aarch64.so.1
readonly DEB_RUSTC=/usr/bin/rustc
readonly DEB_CARGO=/usr/bin/cargo
readonly CPUS=(cortex-a72 cortex-a76)
export CARGO_TARGET_DIR=${HESTIA_PI_TARGET_DIR:-$ROOT/target/pi}
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}
OUT=$CARGO_TARGET_DIR/$TRIPLE/release
HOST_BIN=${HESTIA_BIN_DIR:-$ROOT/target/debug}

t_start=$(date +%s)
step_start=$t_start
say() { printf '== pi: %s\n' "$*"; }
die() {
    printf 'pi.sh: error: %s\n' "$*" >&2
    exit 1
}
took() {
    local now
    now=$(date +%s)
    say "$1 took $((now - step_start)) s"
    step_start=$now
}

# Debian's cargo and rustc for the aarch64 target, linked by the cross gcc. Without
# the release profile's debug info: the package strips it anyway, and generating it for
# optimised tract is build time (symbols stay, so backtraces under qemu keep names).
deb_cargo() {
    RUSTC=$DEB_RUSTC RUSTDOC=/usr/bin/rustdoc CARGO_PROFILE_RELEASE_DEBUG=false \
        CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
        "$DEB_CARGO" "$@"
}

qemu_runner() {
    printf 'qemu-aarch64 -cpu %s -L /' "$1"
}

toolchain() {
    local missing=()
    [ -x "$DEB_RUSTC" ] && [ -x "$DEB_CARGO" ] || missing+=(rustc-web cargo-web)
    [ -d /usr/lib/rustlib/$TRIPLE/lib ] || missing+=(libstd-rust-web-dev:arm64)
    [ -e $LOADER ] || missing+=(libc6:arm64)
    command -v aarch64-linux-gnu-gcc >/dev/null || missing+=(gcc-aarch64-linux-gnu)
    # The C runtime's start files (crt1.o, crti.o) the cross linker links every binary
    # with: only a Recommends of the cross gcc, so --no-install-recommends leaves it out.
    [ -e /usr/aarch64-linux-gnu/lib/crti.o ] || missing+=(libc6-dev-arm64-cross)
    command -v qemu-aarch64 >/dev/null || missing+=(qemu-user)
    command -v dpkg-deb >/dev/null || missing+=(dpkg)
    if [ ${#missing[@]} -gt 0 ]; then
        [ "$(id -u)" -eq 0 ] || die "missing ${missing[*]}: as root run: dpkg --add-architecture arm64 && apt-get update && apt-get install ${missing[*]}"
        say "installing ${missing[*]} (Debian's packages)"
        dpkg --add-architecture arm64
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    fi
    say "$("$DEB_RUSTC" --version) for $TRIPLE; $(qemu-aarch64 --version | head -n 1)"
    took toolchain
}

build() {
    say "cross-building hestia-firmware and the core's, the MAVLink edge's and firmware's tests (release, --locked)"
    # One invocation builds the binary the package ships and the test binaries: a
    # separate `cargo build` resolves the dev-dependencies' features apart and builds
    # tract (most of the time) twice.
    deb_cargo test --release --locked --target $TRIPLE \
        -p hestia-core -p hestia-report -p hestia-mavlink -p hestia-firmware --tests --no-run
    file "$OUT/hestia-firmware" 2>/dev/null || true
    took build
}

test_under_qemu() {
    local cpu
    for cpu in "${CPUS[@]}"; do
        say "core, MAVLink edge and firmware tests under $(qemu_runner "$cpu")"
        # The runner is not part of the build's fingerprint: nothing is rebuilt. One run;
        # the golden test's figure is read back from its log.
        local log=$CARGO_TARGET_DIR/tests-$cpu.log
        if ! CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER=$(qemu_runner "$cpu") \
            deb_cargo test --release --locked --target $TRIPLE \
            -p hestia-core -p hestia-report -p hestia-mavlink -p hestia-firmware \
            --tests --no-fail-fast -- --show-output 2>&1 | tee "$log" |
            grep -E '^test result|FAILED|largest difference'; then
            die "tests failed under $cpu (log: $log)"
        fi
        took "tests on $cpu"
    done
}

host_bins() {
    if [ ! -x "$HOST_BIN/hestia" ] || [ ! -x "$HOST_BIN/hestia-vehicle" ]; then
        say "building the host's binaries (rustup's toolchain)"
        (unset CARGO_TARGET_DIR && cargo test --workspace --locked --tests --no-run)
    fi
}

sitl() {
    host_bins
    local wrapper=$CARGO_TARGET_DIR/hestia-firmware-qemu
    # The aarch64 build stands in for the host's `hestia-firmware`, under qemu as a Pi 4.
    cat >"$wrapper" <<EOF
#!/bin/sh
exec $(qemu_runner cortex-a72) "$OUT/hestia-firmware" "\$@"
EOF
    chmod +x "$wrapper"
    say "SITL missions: the aarch64 companion under qemu (Cortex-A72), both autopilots"
    # The test command's own selection (a narrower one would resolve features apart
    # and rebuild dependencies), filtered down to the one ignored test.
    (unset CARGO_TARGET_DIR && HESTIA_FIRMWARE=$wrapper HESTIA_BIN_DIR=$HOST_BIN \
        cargo test --workspace --locked --tests -- --ignored --exact --nocapture \
        pi::the_aarch64_companion_under_qemu_flies_the_shipped_policy_on_both_autopilots)
    took sitl
}

deb() {
    say "Debian package"
    bash deploy/debian/build.sh "$OUT/hestia-firmware" "$CARGO_TARGET_DIR/deb"
    bash deploy/debian/test.sh "$CARGO_TARGET_DIR"/deb/hestia-companion_*_arm64.deb
    took deb
}

steps=("$@")
[ ${#steps[@]} -gt 0 ] || steps=(toolchain build test sitl deb)
for s in "${steps[@]}"; do
    case "$s" in
        toolchain) toolchain ;;
        build) build ;;
        test) test_under_qemu ;;
        sitl) sitl ;;
        deb) deb ;;
        *) die "unknown step $s (toolchain build test sitl deb)" ;;
    esac
done
say "all done in $(($(date +%s) - t_start)) s"
