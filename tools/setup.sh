#!/usr/bin/env bash
# Installs what the tests and the GPU/ONNX nodes need on a fresh Debian machine, idempotently:
# Mesa's lavapipe Vulkan driver (wgpu on CPU-only machines) and the ONNX Runtime shared
# library from its PyPI wheel (ort loads it at run time; no build-time downloads).
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
for pkg in mesa-vulkan-drivers libvulkan1; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

if [ ! -f .econ/onnxruntime/libonnxruntime.so ]; then
  tools/onnx/install_onnxruntime.sh
fi
