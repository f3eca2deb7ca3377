#!/usr/bin/env bash
# Installs, checks, removes and purges a hestia-companion .deb in a throwaway root, and
# verifies its unit with systemd-analyze. Exits non-zero on the first failed check.
#
#   deploy/debian/test.sh hestia-companion_VERSION_arm64.deb
#
# dpkg runs as on a Pi but into the folder (--root) and without chrooting into it
# (--force-script-chrootless: the root has no shell of its own; the maintainer scripts
# honour DPKG_ROOT). The folder has no libc6 package registered, so dependencies are
# not checked (--force-depends); the architecture is registered as on a Pi.
set -euo pipefail
[ $# -eq 1 ] || { echo "usage: $0 PACKAGE.deb" >&2; exit 2; }
deb=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")
R=$(mktemp -d)
trap 'rm -rf "$R"' EXIT
fails=0
check() {
    local what=$1
    shift
    if "$@"; then
        echo "  ok: $what"
    else
        echo "  FAILED: $what" >&2
        fails=$((fails + 1))
    fi
}
mode_owner() { stat -c '%a %u:%g' "$R$1"; }
id_of() { awk -F: -v n="$2" '$1 == n { print $3 }' "$R/etc/$1"; }

mkdir -p "$R/var/lib/dpkg/info" "$R/var/lib/dpkg/updates" "$R/etc" "$R/usr/sbin"
touch "$R/var/lib/dpkg/status" "$R/var/lib/dpkg/available"
printf 'root:x:0:0:root:/root:/bin/sh\n' >"$R/etc/passwd"
printf 'root:x:0:\n' >"$R/etc/group"
printf 'root:*:19000:0:99999:7:::\n' >"$R/etc/shadow"
printf 'root:*::\n' >"$R/etc/gshadow"
dpkg --root="$R" --add-architecture arm64
dpkg_r() { DPKG_ROOT="$R" dpkg --root="$R" --force-script-chrootless --force-depends "$@"; }

echo "== install $(basename "$deb") into $R"
dpkg_r --install "$deb" >"$R.log" 2>&1 || { cat "$R.log" >&2; rm -f "$R.log"; exit 1; }
rm -f "$R.log"
uid=$(id_of passwd hestia)
gid=$(id_of group hestia)
check "the hestia user and group exist" test -n "$uid" -a -n "$gid"
check "the user cannot log in" grep -q '^hestia:.*:/var/lib/hestia:/usr/sbin/nologin$' "$R/etc/passwd"
check "the binary is installed, executable" [ "$(mode_owner /usr/bin/hestia-firmware)" = "755 0:0" ]
check "the binary is aarch64" sh -c "file -b '$R/usr/bin/hestia-firmware' | grep -q 'ARM aarch64'"
check "the shipped model and its card" test -f "$R/usr/share/hestia/models/hestia-default.onnx" -a -f "$R/usr/share/hestia/models/hestia-default.md"
check "the example config" [ -f "$R/usr/share/hestia/hestia.toml.example" ]
check "the config: root:hestia 0640" [ "$(mode_owner /etc/hestia/hestia.toml)" = "640 0:$gid" ]
check "the state directory: hestia:hestia 0750" [ "$(mode_owner /var/lib/hestia)" = "750 $uid:$gid" ]
unit=/usr/lib/systemd/system/hestia-firmware.service
check "the unit is where packages put theirs" [ -f "$R$unit" ]
check "the RealSense bridge and its unit" test -x "$R/usr/lib/hestia/hestia_realsense.py" -a -f "$R/usr/lib/systemd/system/hestia-realsense.service"
check "the OAK-D bridge and its unit" test -x "$R/usr/lib/hestia/hestia_oakd.py" -a -f "$R/usr/lib/systemd/system/hestia-oakd.service"
check "the bridges' shared wire and server" [ -f "$R/usr/lib/hestia/hestia_bridge.py" ]
check "the D435i and OAK-D example configs" test -f "$R/usr/share/hestia/d435i.toml.example" -a -f "$R/usr/share/hestia/oak-d.toml.example"
check "dpkg knows the package" sh -c "dpkg --root='$R' -s hestia-companion | grep -q '^Status: install ok installed'"
check "the config is a conffile" sh -c "dpkg --root='$R' -s hestia-companion | grep -q '/etc/hestia/hestia.toml'"

# systemd-analyze checks the unit's syntax, its dependencies and that its ExecStart
# binary exists, all in the root. A Pi's system has systemd's own units (sysinit.target
# and the rest its default dependencies name): the host's stand in for them.
echo "== systemd-analyze verify"
for u in /usr/lib/systemd/system/* /lib/systemd/system/*; do
    [ -e "$R/usr/lib/systemd/system/$(basename "$u")" ] || cp -a "$u" "$R/usr/lib/systemd/system/" 2>/dev/null || true
done
if out=$(systemd-analyze verify --root="$R" "$unit" 2>&1); then
    check "systemd-analyze verify accepts the unit" true
else
    echo "$out" >&2
    check "systemd-analyze verify accepts the unit" false
fi
[ -z "$out" ] || echo "$out"
# The bridges' units run a venv's interpreter the operator makes (deploy/README.md): a
# stand-in for it, so that verify checks the rest of each unit.
for b in realsense oakd; do
    mkdir -p "$R/opt/hestia-$b/bin"
    printf '#!/bin/sh\n' >"$R/opt/hestia-$b/bin/python3"
    chmod 0755 "$R/opt/hestia-$b/bin/python3"
    if out=$(systemd-analyze verify --root="$R" "/usr/lib/systemd/system/hestia-$b.service" 2>&1); then
        check "systemd-analyze verify accepts hestia-$b.service" true
    else
        echo "$out" >&2
        check "systemd-analyze verify accepts hestia-$b.service" false
    fi
    [ -z "$out" ] || echo "$out"
    rm -r "$R/opt/hestia-$b"
done

echo "== an edited config survives a reinstall"
echo "# edited by the operator" >>"$R/etc/hestia/hestia.toml"
dpkg_r --force-confold --install "$deb" >/dev/null 2>&1
check "the operator's edit is kept" grep -q 'edited by the operator' "$R/etc/hestia/hestia.toml"

echo "== remove"
dpkg_r --remove hestia-companion >/dev/null
check "the binary is gone" [ ! -e "$R/usr/bin/hestia-firmware" ]
check "the unit is gone" [ ! -e "$R$unit" ]
check "the bridges are gone" [ ! -e "$R/usr/lib/hestia/hestia_oakd.py" -a ! -e "$R/usr/lib/hestia/hestia_bridge.py" ]
check "the config stays until a purge" [ -f "$R/etc/hestia/hestia.toml" ]
check "the state stays until a purge" [ -d "$R/var/lib/hestia" ]

echo "== purge"
dpkg_r --purge hestia-companion >/dev/null
check "the config is gone" [ ! -e "$R/etc/hestia/hestia.toml" ]
check "the state is gone" [ ! -e "$R/var/lib/hestia" ]
check "dpkg forgot the package" sh -c "! dpkg --root='$R' -s hestia-companion >/dev/null 2>&1"

[ "$fails" -eq 0 ] || { echo "$fails check(s) failed" >&2; exit 1; }
echo "== the package installs, verifies and removes cleanly"
