#!/usr/bin/env bash
# Installs the system packages the tests need: lavapipe (software Vulkan with mesh shaders,
# from bookworm-backports), the Vulkan loader and validation layers, the shader compiler, and
# for the viewer's window test an X server (Xvfb), xdotool, xwd and the keyboard library winit loads.
# The backports source is derived from the machine's own first apt stanza, so no host is named here.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive
src=/etc/apt/sources.list.d/debian.sources
bp=/etc/apt/sources.list.d/backports.sources
if [ ! -f "$bp" ]; then
  awk 'BEGIN{RS="";ORS="\n\n"} NR==1{print}' "$src" | sed -E 's/^Suites:.*/Suites: bookworm-backports/' > "$bp"
fi
need=0
for p in mesa-vulkan-drivers libvulkan1 vulkan-tools vulkan-validationlayers glslang-tools spirv-tools xvfb xdotool x11-apps libxkbcommon-x11-0; do
  dpkg -s "$p" >/dev/null 2>&1 || need=1
done
if ! dpkg -s mesa-vulkan-drivers 2>/dev/null | grep -q '^Version: 2[5-9]'; then need=1; fi
if [ "$need" = 1 ]; then
  apt-get update -qq
  apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers >/dev/null
  apt-get install -y -qq libvulkan1 vulkan-tools vulkan-validationlayers glslang-tools spirv-tools \
    xvfb xdotool x11-apps libxkbcommon-x11-0 >/dev/null
fi
