#!/usr/bin/env bash
# The viewer's frame against bench render's (issue 17) in one GPU-machine call: makes the
# paper's 3 M-fiber synthetic tractogram (2.57 G segments at 0.1 mm) in place, then
# `fiblet bench view`: 1920×1080, the 315-frame orbit at 1.14° a frame, two-pass culling; each
# frame drawn as the window draws it (compute raster, shading, blit into a BGRA8 image, egui
# panels and overlay painted over it) and as `bench render` draws it (raster only), both on
# the same scene, card and run.
# On the GPU machine (../shared/gpu/README.md): carry .gpu, then
#   . .gpu/env.sh && FIBLET=.gpu/fiblet bench/view.sh
# Knobs: FIBERS=3000000, FRAMES=315, OUT=bench/out, TMP=/tmp.
set -euo pipefail
bin=$(realpath "${FIBLET:-target/release/fiblet}")
out=${OUT:-bench/out}
tmp=${TMP:-/tmp}
mkdir -p "$out"
file="$tmp/fiblet-view-${FIBERS:-3000000}.fiblet"
"$bin" synth --fibers "${FIBERS:-3000000}" --step 0.1 -o "$file" -f --quiet
"$bin" bench view "$file" --frames "${FRAMES:-315}" --size 1920x1080 --culling two-pass \
  --json "$out/view.json" -f | tee "$out/view.txt"
