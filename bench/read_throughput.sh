#!/usr/bin/env bash
# Read throughput of `fiblet info` against nibabel's loader on the same >= 1 GB .tck and .trk,
# from the page cache, best of RUNS runs each; plus peak RSS of a streamed tck -> trk conversion.
# Not a test. Usage: bash bench/read_throughput.sh [WORKDIR] [PYTHON]
#   WORKDIR: where the ~2 GB of files go (default /tmp/fiblet-bench)
#   PYTHON:  a python with nibabel (default: python3)
# Env: STREAMLINES (default 100000), POINTS (default 834, so the .tck is ~1.0 GB), RUNS (default 3).
# `fiblet info` on .tck/.trk uses every core (rayon; RAYON_NUM_THREADS=1 for one).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
WORK="${1:-/tmp/fiblet-bench}"
PY="${2:-python3}"
N="${STREAMLINES:-100000}"
M="${POINTS:-834}"
RUNS="${RUNS:-3}"
TARGET="${CARGO_TARGET_DIR:-$ROOT/target}"
mkdir -p "$WORK"
cd "$ROOT"
cargo build --release -q -p fiblet-cli
cargo build --release -q -p fiblet-format --example make_big
FIBLET="$TARGET/release/fiblet"
TCK="$WORK/big.tck"
TRK="$WORK/big.trk"
[ -s "$TCK" ] || "$TARGET/release/examples/make_big" "$TCK" "$N" "$M"
if [ ! -s "$TRK" ]; then
  echo "== streamed convert tck -> trk (peak RSS)"
  /usr/bin/time -v "$FIBLET" convert "$TCK" "$TRK" -f --quiet \
      --reference "$ROOT/tests/data/peers/mask.nii.gz" 2> "$WORK/convert.time" || { cat "$WORK/convert.time"; exit 1; }
  grep -E "Maximum resident|Elapsed" "$WORK/convert.time"
fi
secs() { local s e; s=$(date +%s.%N); "$@" > /dev/null; e=$(date +%s.%N); awk -v s="$s" -v e="$e" 'BEGIN{printf "%.3f", e - s}'; }
# The shortest of RUNS runs: the others were slowed by something else on the machine.
best() { local b="" t i; for i in $(seq "$RUNS"); do t=$(secs "$@"); b=$(awk -v a="$b" -v t="$t" 'BEGIN{print (a == "" || t < a) ? t : a}'); done; echo "$b"; }
rate() { awk -v b="$1" -v t="$2" 'BEGIN{printf "%.2f", b / 1e9 / t}'; }
echo "== $(nproc) cores, load: $(cut -d' ' -f1-3 /proc/loadavg), best of $RUNS runs"
for f in "$TCK" "$TRK"; do
  bytes=$(stat -c %s "$f")
  cat "$f" > /dev/null   # into the page cache
  t_cat=$(best cat "$f")
  t_fib=$(best "$FIBLET" info "$f")
  t_nib=$(best "$PY" -c "import nibabel as nib, sys; t = nib.streamlines.load(sys.argv[1]); print(len(t.streamlines))" "$f")
  echo "$(basename "$f"): $(rate "$bytes" 1) GB | cat $(rate "$bytes" "$t_cat") GB/s | fiblet info $(rate "$bytes" "$t_fib") GB/s (${t_fib} s) | nibabel $(rate "$bytes" "$t_nib") GB/s (${t_nib} s)"
done
"$FIBLET" info "$TCK" | head -12
echo "== load after: $(cut -d' ' -f1-3 /proc/loadavg)"
