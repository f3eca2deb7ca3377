#!/usr/bin/env bash
# An aarch64 Python as a Pi has it (Debian 12's python3.11 and python3-numpy, unpacked
# into DIR, not installed) with PyPI's aarch64 depthai wheel (the version
# tests/requirements.txt pins), run under qemu-user: the OAK-D bridge as a Pi runs it.
#
#   scripts/aarch64-python.sh DIR
#   HESTIA_BRIDGE_PYTHON=DIR/py .venv/bin/python -m pytest tests/python/test_oakd_bridge.py
#
# Needs qemu-user (qemu-aarch64), apt with the arm64 architecture (dpkg
# --add-architecture arm64 and apt-get update: scripts/pi.sh's toolchain step does both)
# and a pip (.venv's). The packages are downloaded with apt-get download and unpacked
# with dpkg -x: nothing is installed on this machine.
set -euo pipefail
[ $# -eq 1 ] || { echo "usage: $0 DIR" >&2; exit 2; }
repo=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$1"
dir=$(cd "$1" && pwd)
command -v qemu-aarch64 >/dev/null || { echo "no qemu-aarch64 (apt-get install qemu-user)" >&2; exit 1; }
dpkg --print-foreign-architectures | grep -qx arm64 ||
    { echo "apt has no arm64 architecture (dpkg --add-architecture arm64 && apt-get update)" >&2; exit 1; }
version=$(sed -n 's/^depthai==//p' "$repo/tests/requirements.txt")
[ -n "$version" ] || { echo "no depthai pin in tests/requirements.txt" >&2; exit 1; }
pip=${PIP:-$repo/.venv/bin/pip}

# Python 3.11, numpy and what they load, as Debian 12 (Raspberry Pi OS 12's base) has them.
packages=(libc6 libstdc++6 libgcc-s1 zlib1g libexpat1 libffi8 libbz2-1.0 liblzma5 libssl3
    libsqlite3-0 libuuid1 libtinfo6 libncursesw6 libreadline8 libcrypt1 libnsl2 libtirpc3
    libdb5.3 python3.11-minimal libpython3.11-minimal libpython3.11-stdlib python3-numpy
    libblas3 liblapack3 libgfortran5)
mkdir -p "$dir/debs" "$dir/root" "$dir/pkgs"
(cd "$dir/debs" && apt-get download -q "${packages[@]/%/:arm64}" >/dev/null)
for d in "$dir"/debs/*.deb; do dpkg -x "$d" "$dir/root"; done
"$pip" download -q --no-deps --only-binary=:all: --platform manylinux_2_28_aarch64 \
    --python-version 3.11 -d "$dir/debs" "depthai==$version"
(cd "$dir/pkgs" && python3 -m zipfile -e "$dir"/debs/depthai-"$version"-*aarch64.whl .)

# BLAS and LAPACK are where Debian's alternatives would point.
cat >"$dir/py" <<EOF
#!/bin/sh
export PYTHONPATH=$dir/pkgs:$dir/root/usr/lib/python3/dist-packages
export PYTHONHOME=$dir/root/usr
exec qemu-aarch64 -E LD_LIBRARY_PATH=/usr/lib/aarch64-linux-gnu/blas:/usr/lib/aarch64-linux-gnu/lapack \\
    -L $dir/root $dir/root/usr/bin/python3.11 "\$@"
EOF
chmod 0755 "$dir/py"
"$dir/py" -c "import platform, numpy, depthai; print(platform.machine(), 'numpy', numpy.__version__, 'depthai', depthai.__version__)" 2>/dev/null
echo "$dir/py"
