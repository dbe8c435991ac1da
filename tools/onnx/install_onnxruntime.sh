#!/usr/bin/env bash
# Installs the ONNX Runtime shared library that econ-learned loads at run time (ort's
# load-dynamic mode): downloads the onnxruntime 1.24.4 wheel with pip and extracts
# libonnxruntime.so to .econ/onnxruntime/libonnxruntime.so (git-ignored).
#
# Usage (from the repository root):  tools/onnx/install_onnxruntime.sh [DEST_DIR]
# The library is self-contained (needs only libc/libstdc++). econ-learned expects exactly
# ONNX Runtime 1.24.x (ort's api-24).
set -euo pipefail
VERSION=1.24.4
DEST_DIR="${1:-.econ/onnxruntime}"
WHEEL_DIR="$(mktemp -d)"
trap 'rm -rf "$WHEEL_DIR"' EXIT
python3 -m pip download "onnxruntime==${VERSION}" --no-deps --only-binary=:all: \
    --python-version 3.11 --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
    -d "$WHEEL_DIR" >&2
WHEEL="$(ls "$WHEEL_DIR"/onnxruntime-${VERSION}-*.whl | head -n 1)"
mkdir -p "$DEST_DIR"
python3 - "$WHEEL" "$DEST_DIR" "$VERSION" <<'PY'
import sys, zipfile, shutil, os
wheel, dest, version = sys.argv[1:4]
member = f"onnxruntime/capi/libonnxruntime.so.{version}"
with zipfile.ZipFile(wheel) as z, z.open(member) as src, open(os.path.join(dest, "libonnxruntime.so"), "wb") as out:
    shutil.copyfileobj(src, out)
PY
echo "installed $DEST_DIR/libonnxruntime.so (ONNX Runtime ${VERSION})"
