#!/usr/bin/env bash
# The compute backend's lanes-per-fiblet sweep (issue 7), one command on the GPU machine: one
# synthetic tractogram (FIBERS, default 3 M fibers = 2.57 G segments at 0.1 mm), the paper's
# protocol at 1920×1080, the compute pipeline with every LANES value (1 = one fiblet per lane,
# sequential decode; 32 = the whole subgroup on one fiblet), culling none and two-pass; then the
# same with FIBLET_COMPUTE_PROFILE=1 (decode, one pixel per fiblet) and 2 (cull only) for
# PROFILE_LANES, which splits a frame into culling, decoding and rasterizing.
# Writes $OUT/lanes-<fibers>.{txt,json} and $OUT/profile<1|2>-<fibers>.{txt,json}.
#   device run, carry [".gpu"]:  FIBLET=.gpu/fiblet bench/compute_lanes.sh
# Knobs: FIBERS, LANES=auto,adaptive,1,2,4,8,16,32 (auto: the default, per culling scheme; adaptive: per batch), PROFILE_LANES=8,32, MAX_SECONDS=3 (per run), FRAMES=315,
# TMP=/tmp (where the tractogram is made).
set -euo pipefail
bin=$(realpath "${FIBLET:-target/release/fiblet}")
out=${OUT:-bench/out}
fibers=${FIBERS:-3000000}
file="${TMP:-/tmp}/fiblet-lanes-$fibers.fiblet"
mkdir -p "$out"
"$bin" synth --fibers "$fibers" --step 0.1 -o "$file" -f --quiet
run() { # name, lanes, culling
  "$bin" bench render "$file" --frames "${FRAMES:-315}" \
    --step-deg 1.14 --size 1920x1080 --pipeline compute --compute-lanes "$2" --culling "$3" \
    --max-seconds "${MAX_SECONDS:-3}" --json "$out/$1-$fibers.json" -f 2>&1 | tee "$out/$1-$fibers.txt"
}
run lanes "${LANES:-auto,adaptive,1,2,4,8,16,32}" none,two-pass
FIBLET_COMPUTE_PROFILE=1 run profile1 "${PROFILE_LANES:-8,32}" none
FIBLET_COMPUTE_PROFILE=2 run profile2 "${PROFILE_LANES:-8,32}" none
rm -f "$file"
