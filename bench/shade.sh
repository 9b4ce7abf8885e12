#!/usr/bin/env bash
# The shading and interaction benchmark of issue 16 in one GPU-machine call: makes the paper's
# 3 M-fiber synthetic tractogram (2.57 G segments at 0.1 mm) in place, then
#  - `fiblet bench shade`: 1920×1080, the 315-frame orbit at 1.14° a frame, compute backend with
#    two-pass culling; the GPU time of each shading effect (orientation, illuminated, SSAO,
#    FXAA, depth cue, the three together) after every frame, and the raster's frame time with
#    every fiber, a restrictive criterion (the longest tenth) and a restrictive cut (a 10 mm
#    slab);
#  - `fiblet bench render` of the compute backend with the default decode (one order for every
#    scheme) and the per-scheme order (`auto`), unculled and two-pass, wrong pixels counted;
#  - one 1920×1080 PNG with illuminated lines, SSAO and FXAA.
# On the GPU machine (../shared/gpu/README.md): carry .gpu, then
#   . .gpu/env.sh && FIBLET=.gpu/fiblet bench/shade.sh
# Knobs: FIBERS=3000000, FRAMES=315, OUT=bench/out, TMP=/tmp.
set -euo pipefail
bin=$(realpath "${FIBLET:-target/release/fiblet}")
out=${OUT:-bench/out}
tmp=${TMP:-/tmp}
mkdir -p "$out"
file="$tmp/fiblet-shade-${FIBERS:-3000000}.fiblet"
"$bin" synth --fibers "${FIBERS:-3000000}" --step 0.1 -o "$file" -f --quiet
"$bin" bench shade "$file" --frames "${FRAMES:-315}" --size 1920x1080 --json "$out/shade.json" -f \
  | tee "$out/shade.txt"
"$bin" bench render "$file" --frames "${FRAMES:-315}" --step-deg 1.14 --size 1920x1080 \
  --pipeline compute --culling none,two-pass --compute-lanes auto,32 --max-seconds 3 \
  --min-frames 2 --wrong-pixels --json "$out/render.json" -f | tee "$out/render.txt"
"$bin" render "$file" -o "$out/illuminated-ssao-fxaa.png" -f --size 1920x1080 --elevation 10 \
  --pipeline compute --culling two-pass --shading illuminated --ssao --fxaa
