#!/usr/bin/env bash
# The render benchmark of issues 5–7 in one command, sized to fit one 10-minute call on the GPU
# machine: make the synthetic tractograms in place with `fiblet synth`, then run the paper's
# protocol (1920×1080, a camera turning 1.14° per frame, 315 frames or fewer under a time
# budget) on about 0.43 G, 2.6 G and 8.6 G segments (500 k, 3 M, 10 M fibers at 0.1 mm), every
# pipeline and culling scheme from the same run on the same card. Writes $OUT/synth.txt and
# $OUT/render-<fibers>.{txt,json}; `python3 bench/render_table.py $OUT/render-*.json` makes the
# table.
#
# On the GPU machine (see ../shared/gpu/README.md):
#   cargo build --release -p fiblet-cli && strip … && ../shared/gpu/prepare-carry.sh <binary>
#   device run, carry [".gpu"]:  . .gpu/env.sh && FIBLET=.gpu/fiblet bench/render.sh
#
# The next tractogram is made (on the CPU) while the current one is measured (on the GPU), so
# the synth times in synth.txt are those of a machine that is also benchmarking. Every
# pipeline and scheme is measured on every size; the slow comparison pipelines only without
# culling (PIPELINES' `mesh-serial=none`: its culled frames would only repeat the mesh
# pipeline's culling counts at 4× the time). Frustum culling alone is left out by default: the
# orbit keeps the whole tractogram on screen, so it is the unculled run again.
#
# Knobs: FIBERS="500000 3000000 10000000", FRAMES=315, MAX_SECONDS=3 (per pipeline and
# culling: slow pipelines draw fewer frames), MIN_FRAMES=2 (drawn past the budget: the
# coverage schemes' first frame decodes everything, `steady ms` is the median of the others),
# PIPELINES=compute,mesh,mesh-serial=none,lines, CULLING=none,paper,two-pass,
# WRONG_PIXELS=1 (also count, every frame, the pixels that differ from the same pipeline
# unculled: each culled frame is drawn twice; empty to skip), COMPUTE_LANES=auto,adaptive,1,32
# (the compute pipeline once per decode: auto = the default, one fiblet a lane without
# occlusion culling and the whole subgroup with it; adaptive = chosen per batch; N lanes a
# fiblet), TMP=/tmp (where the tractograms are made;
# 10 M fibers take 11.4 GB). A pipeline that does not fit the card (lines at 8.6 G segments
# need 103 GB of float32) is reported as such by `bench render` and the run goes on.
set -euo pipefail
bin=$(realpath "${FIBLET:-target/release/fiblet}")
out=${OUT:-bench/out}
tmp=${TMP:-/tmp}
mkdir -p "$out"
sizes=(${FIBERS:-500000 3000000 10000000})
wrong=${WRONG_PIXELS-1}

make() { # fibers: writes the tractogram and its line in synth.txt
  local file="$tmp/fiblet-bench-$1.fiblet" start end
  start=$(date +%s%N)
  "$bin" synth --fibers "$1" --step 0.1 -o "$file" -f --quiet
  end=$(date +%s%N)
  echo "synth $1 fibers at 0.1 mm on $(nproc) cores: $(( (end - start) / 1000000 )) ms, $(stat -c %s "$file") bytes" \
    >> "$out/synth.txt"
}

make "${sizes[0]}"
for i in "${!sizes[@]}"; do
  fibers=${sizes[$i]}
  next=${sizes[$((i + 1))]:-}
  maker=""
  if [ -n "$next" ]; then make "$next" & maker=$!; fi
  echo "== $fibers fibers, 0.1 mm =="
  "$bin" bench render "$tmp/fiblet-bench-$fibers.fiblet" \
    --frames "${FRAMES:-315}" --step-deg 1.14 --size 1920x1080 \
    --pipeline "${PIPELINES:-compute,mesh,mesh-serial=none,lines}" \
    --culling "${CULLING:-none,paper,two-pass}" \
    --max-seconds "${MAX_SECONDS:-3}" --min-frames "${MIN_FRAMES:-2}" \
    ${wrong:+--wrong-pixels} \
    --compute-lanes "${COMPUTE_LANES:-auto,adaptive,1,32}" \
    --json "$out/render-$fibers.json" -f 2>&1 | tee "$out/render-$fibers.txt" || true
  rm -f "$tmp/fiblet-bench-$fibers.fiblet"
  if [ -n "$maker" ]; then wait "$maker"; fi
done
cat "$out/synth.txt"
