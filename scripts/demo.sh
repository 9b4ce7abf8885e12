#!/usr/bin/env bash
# The main job on a fresh machine: installs what is needed (as root on Debian: Vulkan loader and
# lavapipe when no GPU driver is present), builds `fiblet` in release mode, then renders a
# tractogram headless to fiblets-demo.png. With no argument it renders the built-in synthetic
# tractogram; with FILE (tck, trk, vtk, trx or fiblet) it prints `fiblet info FILE`, compresses it
# to FILE's name + .fiblet beside the PNG and renders that.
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
  in=$1
  "$fiblet" info "$in"
  case "$in" in
    *.fiblet) comp=$in ;;
    *) comp="$out/$(basename "${in%.*}").fiblet"; "$fiblet" convert "$in" "$comp" -f ;;
  esac
  "$fiblet" render "$comp" -o "$out/fiblets-demo.png" -f --camera "$out/fiblets-demo.camera.json"
else
  "$fiblet" render -o "$out/fiblets-demo.png" -f --camera "$out/fiblets-demo.camera.json"
fi
echo "wrote $out/fiblets-demo.png"
