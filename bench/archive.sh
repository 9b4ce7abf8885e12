#!/bin/bash
# Does zstd pay on .fiblet files at rest? For each input and codec mode: the .fiblet, its
# .fiblet.zst archives at zstd levels 3, 9 (the default) and 19, bytes per point of each, and
# the time to read each back to .tck. Prints a markdown table.
#   FIBLET=target/release/fiblet bash bench/archive.sh FILE.tck... > table.md
# Inputs whose step is not constant (iFOD2) are resampled to RESAMPLE mm (default 0.4954).
set -euo pipefail
FIBLET=${FIBLET:-target/release/fiblet}
RESAMPLE=${RESAMPLE:-0.4954}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
now() { date +%s.%N; }
echo "| file | mode | points | .fiblet B/pt | zstd 3 | zstd 9 | zstd 19 | archive ÷ .fiblet (9) | write .fiblet / .zst 9 s | read .fiblet / .zst 9 → .tck s |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for f in "$@"; do
  name=$(basename "$f" .tck)
  for mode in paper best; do
    extra=()
    if ! "$FIBLET" convert "$f" "$work/probe.fiblet" -f -q --mode paper --beam 1 >/dev/null 2>&1; then
      extra=(--resample "$RESAMPLE")
    fi
    t0=$(now); "$FIBLET" convert "$f" "$work/a.fiblet" -f -q --mode $mode "${extra[@]}" 2>/dev/null; t1=$(now)
    "$FIBLET" convert "$f" "$work/a.fiblet.zst" -f -q --mode $mode "${extra[@]}" 2>/dev/null; t2=$(now)
    sizes=()
    for l in 3 9 19; do
      "$FIBLET" convert "$f" "$work/l$l.fiblet.zst" -f -q --mode $mode --zstd-level $l "${extra[@]}" 2>/dev/null
      sizes+=("$(stat -c %s "$work/l$l.fiblet.zst")")
    done
    t3=$(now); "$FIBLET" convert "$work/a.fiblet" "$work/a.tck" -f -q; t4=$(now)
    "$FIBLET" convert "$work/a.fiblet.zst" "$work/b.tck" -f -q; t5=$(now)
    cmp -s "$work/a.tck" "$work/b.tck" || { echo "archive read back differs for $f $mode" >&2; exit 1; }
    pts=$("$FIBLET" info "$work/a.fiblet" | awk '/^points /{print $2}')
    plain=$(stat -c %s "$work/a.fiblet")
    python3 - "$name" "$mode" "$pts" "$plain" "${sizes[@]}" "$t0" "$t1" "$t2" "$t3" "$t4" "$t5" <<'PY'
import sys
name, mode, pts, plain, s3, s9, s19, t0, t1, t2, t3, t4, t5 = sys.argv[1:]
pts, plain = int(pts), int(plain)
s3, s9, s19 = int(s3), int(s9), int(s19)
t0, t1, t2, t3, t4, t5 = map(float, (t0, t1, t2, t3, t4, t5))
bp = lambda b: f"{b / pts:.3f}"
print(f"| {name} | {mode} | {pts} | {bp(plain)} | {bp(s3)} | {bp(s9)} | {bp(s19)} | {s9 / plain:.2f} | {t1 - t0:.2f} / {t2 - t1:.2f} | {t4 - t3:.2f} / {t5 - t4:.2f} |")
PY
  done
done
