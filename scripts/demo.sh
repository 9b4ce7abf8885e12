#!/usr/bin/env bash
# The main job on a fresh machine: installs what is needed (as root on Debian: Vulkan loader and
# lavapipe when no GPU driver is present), builds `fiblet` in release mode, then opens the
# desktop viewer (`fiblet demo`) on the built-in synthetic tractogram, saving its first frame
# to fiblets-demo.png; where there is no display, it says so and writes a headless turntable
# of eight views to fiblets-demo.png instead. With FILE (tck, trk, vtk, trx or fiblet) it prints
# `fiblet info FILE` and views that file.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! ldconfig -p 2>/dev/null | grep -q libvulkan.so.1; then
  if [ "$(id -u)" = 0 ] && [ -f /etc/debian_version ]; then
    bash .ci/install-system.sh
  else
    echo "no Vulkan loader found: install libvulkan1 and a driver (mesa-vulkan-drivers or your GPU's)" >&2
    exit 3
  fi
fi
cargo build --release -p fiblet-cli
fiblet=target/release/fiblet
out=${OUT_DIR:-.}
if [ $# -ge 1 ]; then
  "$fiblet" info "$1"
  "$fiblet" view "$@" --screenshot "$out/fiblets-demo.png" -f
else
  "$fiblet" demo --screenshot "$out/fiblets-demo.png" -f
fi
