#!/usr/bin/env bash
# Encode throughput of issue 3, CPU encoder against the GPU's code search, in one command:
# `fiblet bench encode` on each real tractogram tiled to at least POINTS points (paper mode)
# or BEST_POINTS (best modes), then on a synthetic one, every encoder on the same machine in
# the same run. Writes $OUT/encode.{txt,json} (and encode-synthetic.*, and encode-2threads.*:
# the GPU path with the codec's side on 2 threads, as on the development machine).
#
# On the GPU machine (see ../shared/gpu/README.md), with the tractograms copied into .gpu/data:
#   device run, carry [".gpu"]:  . .gpu/env.sh && FIBLET=.gpu/fiblet bench/encode.sh
#
# Knobs: DATA=.gpu/data (every *.tck there), POINTS=60000000, BEST_POINTS=8000000,
# MODES=paper,best,best-fast,best-wide, RUNS=3 (fastest reported), CHUNK=4194304 points a chunk (192 MB of points would not fit a 256 MB host-visible device heap),
# SYNTH_FIBERS=400000 (0.5 mm; 0 to skip), THREADS2=1 (empty to skip).
set -euo pipefail
bin=$(realpath "${FIBLET:-target/release/fiblet}")
out=${OUT:-bench/out}
data=${DATA:-.gpu/data}
mkdir -p "$out"
files=("$data"/*.tck)
common=(--min-points "${POINTS:-60000000}" --min-points-best "${BEST_POINTS:-8000000}"
  --modes "${MODES:-paper,best,best-fast,best-wide}" --runs "${RUNS:-3}" --chunk-points "${CHUNK:-4194304}")
"$bin" bench encode "${files[@]}" "${common[@]}" --json "$out/encode.json" 2>&1 | tee "$out/encode.txt"
if [ "${SYNTH_FIBERS:-400000}" != 0 ]; then
  "$bin" bench encode --synth-fibers "${SYNTH_FIBERS:-400000}" "${common[@]}" \
    --json "$out/encode-synthetic.json" 2>&1 | tee "$out/encode-synthetic.txt"
fi
if [ -n "${THREADS2-1}" ]; then
  "$bin" bench encode "${files[@]}" "${common[@]}" --threads 2 --encoders gpu \
    --json "$out/encode-2threads.json" 2>&1 | tee "$out/encode-2threads.txt"
fi
