#!/usr/bin/env bash
# The dependency arrows that must point one way (issue 33): the simulator (the mock flight
# controller, the SITL camera and launcher) does not link the system it tests, nor its
# inference engine; the report crate both sides read links neither; and the MAVLink edge
# (`hestia-mavlink`: link, signing, FTP server and client, the ground contract, which the
# companion, `hestia flash` and the tests share) links neither, nor the onboard core. Reads the lock
# file only (`cargo tree --locked --offline`): seconds, no build. Exits non-zero, naming
# each package and what it must not depend on, when one does.
#
#   scripts/deps.sh [PACKAGE:FORBIDDEN ...]   other pairs than the ones below (a test of
#                                             the check itself)
set -euo pipefail
cd "$(dirname "$0")/.."

# package:forbidden (a forbidden name matches that crate and every crate named after it
# with a dash: `tract` is tract-core, tract-onnx, ...).
rules=("$@")
if [ ${#rules[@]} -eq 0 ]; then
    rules=(
        hestia-sim:hestia-firmware
        hestia-sim:tract
        hestia-report:hestia-firmware
        hestia-report:tract
        hestia-mavlink:hestia-firmware
        hestia-mavlink:tract
        hestia-mavlink:hestia-core
        hestia-sitl:hestia-firmware
        hestia-sitl:tract
    )
fi

bad=0
for rule in "${rules[@]}"; do
    package=${rule%%:*}
    forbidden=${rule#*:}
    # Normal and build dependencies: what the package's library and binaries link and
    # what builds them. `--prefix none`: one package per line, as `name vX.Y.Z ...`.
    tree=$(cargo tree --locked --offline -p "$package" -e normal,build --prefix none) || {
        echo "deps: cargo tree -p $package failed" >&2
        bad=1
        continue
    }
    found=$(grep -E "^${forbidden}(-[^ ]*)? v" <<<"$tree" | sed 's/ (\*)$//' | sort -u || true)
    if [ -n "$found" ]; then
        echo "deps: $package depends on $forbidden:" >&2
        sed 's/^/    /' <<<"$found" >&2
        bad=1
    else
        echo "deps: $package does not depend on $forbidden"
    fi
done
exit $bad
