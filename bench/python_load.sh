#!/usr/bin/env bash
# `fiblets.load` (the Python bindings) against `nib.streamlines.load` and `trx.io.load` on the
# same >= 1 GB .tck and .trk, from the page cache: best wall time of RUNS fresh interpreters
# each, and each loader's peak RSS. Not a test. One command:
#   bash bench/python_load.sh [WORKDIR]
# WORKDIR (default /tmp/fiblet-bench) holds the ~2 GB of files (the same big.tck / big.trk as
# bench/read_throughput.sh) and the venv. Env: STREAMLINES (100000), POINTS (834: a 1.0 GB
# .tck), RUNS (3), PYTHON (python3, to make the venv).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
WORK="${1:-/tmp/fiblet-bench}"
N="${STREAMLINES:-100000}"
M="${POINTS:-834}"
RUNS="${RUNS:-3}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
mkdir -p "$WORK"
cd "$ROOT"
cargo build --release -q -p fiblet-cli
cargo build --release -q -p fiblet-format --example make_big
VENV="$WORK/venv"
[ -x "$VENV/bin/python" ] || "${PYTHON:-python3}" -m venv "$VENV"
"$VENV/bin/pip" install -q -r bindings/python/requirements-test.txt
"$VENV/bin/pip" install -q ./bindings/python
TCK="$WORK/big.tck"
TRK="$WORK/big.trk"
REF="$ROOT/tests/data/peers/mask.nii.gz"
[ -s "$TCK" ] || "$CARGO_TARGET_DIR/release/examples/make_big" "$TCK" "$N" "$M"
[ -s "$TRK" ] || "$CARGO_TARGET_DIR/release/fiblet" convert "$TCK" "$TRK" -f --quiet --reference "$REF"
echo "== fiblets $("$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("fiblets"), "nibabel", m.version("nibabel"), "trx-python", m.version("trx-python"), "dipy", m.version("dipy"))')"
REFERENCE="$REF" "$VENV/bin/python" bench/python_load.py "$RUNS" "$TCK" "$TRK"
