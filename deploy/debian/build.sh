#!/usr/bin/env bash
# Builds hestia-companion_VERSION_arm64.deb from an aarch64 `hestia-firmware`:
#
#   deploy/debian/build.sh BINARY OUTDIR
#
# The files and their places are deploy/install.sh's (run with --root into a staging
# folder), so a package install and a scripted one lay out the same system; only the
# unit moves to /usr/lib/systemd/system, where packages put theirs (/etc/systemd/system
# is the administrator's). The maintainer scripts beside this file create the `hestia`
# user and its state directory.
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 BINARY OUTDIR" >&2; exit 2; }
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
bin=$1
out=$2

version=$(sed -n 's/^version = "\(.*\)"$/\1/p' "$repo/Cargo.toml" | head -n 1)
[ -n "$version" ] || { echo "no workspace version in Cargo.toml" >&2; exit 1; }
glibc=$(aarch64-linux-gnu-objdump -T "$bin" | grep -o 'GLIBC_[0-9.]*' | sed 's/GLIBC_//' | sort -V | tail -n 1)
[ -n "$glibc" ] || { echo "$bin: no versioned glibc symbols (not an aarch64 glibc build?)" >&2; exit 1; }

stage=$(mktemp -d)
trap 'rm -rf "$stage"' EXIT
pkg=$stage/pkg
bash "$repo/deploy/install.sh" --root "$pkg" --binary "$bin" --models "$repo/models" >"$stage/install.log" 2>&1 ||
    { cat "$stage/install.log" >&2; exit 1; }
install -d -m 0755 "$pkg/usr/lib/systemd/system"
mv "$pkg/etc/systemd/system/hestia-firmware.service" "$pkg/usr/lib/systemd/system/"
# The camera bridges' units (installed, not enabled: the postinst leaves them alone).
mv "$pkg/etc/systemd/system/hestia-realsense.service" "$pkg/etc/systemd/system/hestia-oakd.service" \
    "$pkg/usr/lib/systemd/system/"
rmdir "$pkg/etc/systemd/system" "$pkg/etc/systemd"
# scripts/pi.sh builds without debug info already; a binary built with the release
# profile's line tables (for a host's backtraces) gets them stripped here.
aarch64-linux-gnu-strip --strip-debug "$pkg/usr/bin/hestia-firmware"
cat >"$pkg/usr/share/doc/hestia/copyright" <<COPYRIGHT
Format: https://www.debian.org/doc/packaging-manuals/copyright-format/1.0/
Upstream-Name: hestia
Files: *
License: MIT OR Apache-2.0
COPYRIGHT

install -d -m 0755 "$pkg/DEBIAN"
size=$(du -sk "$pkg" | cut -f1)
sed -e "s/@VERSION@/$version/" -e "s/@GLIBC@/$glibc/" -e "s/@SIZE@/$size/" \
    "$here/control.in" >"$pkg/DEBIAN/control"
echo /etc/hestia/hestia.toml >"$pkg/DEBIAN/conffiles"
install -m 0755 "$here/postinst" "$here/prerm" "$here/postrm" "$pkg/DEBIAN/"
(cd "$pkg" && find . -path ./DEBIAN -prune -o -type f -printf '%P\0' | sort -z |
    xargs -0 md5sum >DEBIAN/md5sums)

mkdir -p "$out"
deb="$out/hestia-companion_${version}_arm64.deb"
dpkg-deb --root-owner-group -Zxz --build "$pkg" "$deb" >/dev/null
echo "built $deb ($(du -k "$deb" | cut -f1) KiB; Depends: libc6 (>= $glibc))"
