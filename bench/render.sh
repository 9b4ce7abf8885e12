#!/usr/bin/env bash
# The render benchmark of issues 4–7 in one command: on the GPU machine, make the synthetic
# tractograms in place with `fiblet synth` (timed: issue 4), then run the paper's protocol
# (1920×1080, a camera turning 1.14° per frame, 315 frames or fewer under a time budget) on
# about 0.43 G, 2.6 G and 8.6 G segments (500 k, 3 M, 10 M fibers at 0.1 mm), every pipeline
# (compute, mesh, mesh-serial, lines) and culling scheme (none, frustum, paper, two-pass) from
# the same run on the same card. Writes $OUT/synth.txt and $OUT/render-<fibers>.{txt,json}.
#
# On the GPU machine (see ../shared/gpu/README.md):
#   cargo build --release -p fiblet-viewer && strip … && ../shared/gpu/prepare-carry.sh <binary>
#   device run, carry [".gpu"]:  . .gpu/env.sh && FIBLET=.gpu/fiblet bench/render.sh
# Knobs: FIBERS="500000 3000000 10000000", FRAMES=315, MAX_SECONDS=5 (per pipeline and
# culling: slow pipelines draw fewer frames), PIPELINES=compute,mesh,mesh-serial,lines,
# CULLING=none,frustum,paper,two-pass, WRONG_PIXELS=1 (also count, every frame, the pixels that
# differ from the same pipeline unculled: each frame is drawn twice), COMPUTE_LANES=1,8,32 (the
# compute pipeline once per lanes-per-fiblet value; default: the backend's), TMP=/tmp (where the tractograms are made; 10 M fibers
# take 11.4 GB). A pipeline that does not fit the card (lines at 8.6 G segments need 103 GB of
# float32) is reported as such by `bench render` and the run goes on.
set -euo pipefail
bin=$(realpath "${FIBLET:-target/release/fiblet}")
out=${OUT:-bench/out}
tmp=${TMP:-/tmp}
mkdir -p "$out"
for fibers in ${FIBERS:-500000 3000000 10000000}; do
  file="$tmp/fiblet-bench-$fibers.fiblet"
  start=$(date +%s%N)
  "$bin" synth --fibers "$fibers" --step 0.1 -o "$file" -f --quiet
  end=$(date +%s%N)
  echo "synth $fibers fibers at 0.1 mm on $(nproc) cores: $(( (end - start) / 1000000 )) ms, $(stat -c %s "$file") bytes" \
    | tee -a "$out/synth.txt"
  echo "== $fibers fibers, 0.1 mm =="
  "$bin" bench render "$file" \
    --frames "${FRAMES:-315}" --step-deg 1.14 --size 1920x1080 \
    --pipeline "${PIPELINES:-compute,mesh,mesh-serial,lines}" \
    --culling "${CULLING:-none,frustum,paper,two-pass}" \
    --max-seconds "${MAX_SECONDS:-5}" ${WRONG_PIXELS:+--wrong-pixels} \
    ${COMPUTE_LANES:+--compute-lanes "$COMPUTE_LANES"} \
    --json "$out/render-$fibers.json" -f 2>&1 | tee "$out/render-$fibers.txt" || true
  rm -f "$file"
done
