#!/usr/bin/env bash
# The render benchmark of issues 5–7 in one command: the paper's protocol (1920×1080, a camera
# turning 1.14° per frame, 315 frames or fewer under a time budget) on synthetic tractograms of
# about 0.43 G, 2.6 G and 8 G segments (500 k, 3 M, 10 M fibers at 0.1 mm), every pipeline
# (mesh, mesh-serial, lines, compute) and culling scheme (frustum, none, two-pass) from the same
# run on the same card. Writes bench/out/render-<fibers>.{txt,json} (or under $OUT).
#
# On the GPU machine (see ../shared/gpu/README.md):
#   cargo build --release -p fiblet-viewer && ../shared/gpu/prepare-carry.sh target/release/fiblet
#   device run, carry [".gpu"]:  . .gpu/env.sh && FIBLET=.gpu/fiblet bench/render.sh
# Knobs: FIBERS="500000 3000000 10000000", FRAMES=315, MAX_SECONDS=20 (per pipeline and
# culling), PIPELINES=mesh,mesh-serial,lines,compute, CULLING=frustum,none,two-pass.
set -euo pipefail
bin=${FIBLET:-target/release/fiblet}
out=${OUT:-bench/out}
mkdir -p "$out"
for fibers in ${FIBERS:-500000 3000000 10000000}; do
  echo "== $fibers fibers, 0.1 mm =="
  "$bin" bench render --synth-fibers "$fibers" --synth-step 0.1 \
    --frames "${FRAMES:-315}" --step-deg 1.14 --size 1920x1080 \
    --pipeline "${PIPELINES:-mesh,mesh-serial,lines,compute}" \
    --culling "${CULLING:-frustum,none,two-pass}" \
    --max-seconds "${MAX_SECONDS:-20}" \
    --json "$out/render-$fibers.json" -f 2>&1 | tee "$out/render-$fibers.txt"
done
