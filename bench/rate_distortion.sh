#!/usr/bin/env bash
# Rate against distortion against the peers, every peer and us in one run (issue 19):
# bytes per point, max / mean error and encode time of .fiblet and .fiblet.zst at bounds
# 1, 2, 5, 10 µm and at the default, float32 .tck (and zstd), TRX float16 (deflate) and DIPY
# compress_streamlines at the same tolerances. Table (table.md), raw numbers (results.json)
# and plot (rate_distortion.png) in OUT.
#
# Usage: bash bench/rate_distortion.sh [FILES...]
#   FIBLET  the binary (default: target/release/fiblet; built if missing)
#   PYTHON  a python with nibabel, dipy, trx-python, zstandard, matplotlib
#   OUT     output folder (default bench/results/rate-distortion)
#   BOUNDS  default 1,2,5,10;  ZSTD_LEVEL default 19 (for .tck.zst and .fiblet.zst alike)
#   SYNTH_FIBERS  also two synthetic 0.1 mm tractograms of this many fibers (default 300; 0: none)
# Without FILES: the peer-tool subsets in tests/data/peers (DIPY, MRtrix3 SD_Stream,
# Tensor_Det, iFOD2; 40 streamlines each, 0.5 mm).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
FIBLET="${FIBLET:-$ROOT/target/release/fiblet}"
PYTHON="${PYTHON:-python3}"
OUT="${OUT:-$ROOT/bench/results/rate-distortion}"
BOUNDS="${BOUNDS:-1,2,5,10}"
ZSTD_LEVEL="${ZSTD_LEVEL:-19}"
SYNTH_FIBERS="${SYNTH_FIBERS:-300}"
if [ ! -x "$FIBLET" ]; then
  (cd "$ROOT" && cargo build --release -p fiblet-cli)
  FIBLET="${CARGO_TARGET_DIR:-$ROOT/target}/release/fiblet"
fi
mkdir -p "$OUT"
FILES=("$@")
if [ ${#FILES[@]} -eq 0 ]; then
  P="$ROOT/tests/data/peers"
  FILES=("$P/dipy_det_40.tck" "$P/mrtrix_sdstream_40.tck" "$P/mrtrix_tensordet_40.tck" "$P/mrtrix_ifod2_40.tck")
fi
if [ "$SYNTH_FIBERS" != 0 ]; then
  SYN="$(mktemp -d)"
  for preset in ifod sdstream; do
    f="$SYN/synth_${preset}_0.1.tck"
    "$FIBLET" synth -o "$f" --fibers "$SYNTH_FIBERS" --step 0.1 --preset "$preset" --seed 19 -f 2>/dev/null \
      || "$FIBLET" synth -o "$f" --fibers "$SYNTH_FIBERS" --step 0.1 --preset "$preset" --seed 19
    FILES+=("$f")
  done
fi
{
  echo "# $(date -u +%FT%TZ) $(uname -n) $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
  echo "# fiblet: $("$FIBLET" --version 2>/dev/null || echo ?) at $(git -C "$ROOT" rev-parse --short HEAD 2>/dev/null || echo ?)"
} > "$OUT/machine.txt"
"$PYTHON" "$ROOT/bench/rate_distortion.py" --fiblet "$FIBLET" --out "$OUT" --bounds "$BOUNDS" \
  --zstd-level "$ZSTD_LEVEL" --reference "$ROOT/tests/data/peers/mask.nii.gz" "${FILES[@]}"
cat "$OUT/machine.txt"
