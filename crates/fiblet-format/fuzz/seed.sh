#!/usr/bin/env bash
# Copies the committed fixtures into corpus/<target>/ as seeds (the copies are not
# committed: corpus/ is in .gitignore). Run from anywhere; re-running is harmless.
# The .fiblet seeds are written by examples/fiblet_seed.rs (no container is committed).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
data="$root/tests/data"
corpus="$here/corpus"

copy() { # target, files...
    local t="$1"
    shift
    mkdir -p "$corpus/$t"
    for f in "$@"; do
        [ -f "$f" ] && cp "$f" "$corpus/$t/seed-$(basename "$f")"
    done
    return 0
}

shopt -s nullglob
copy tck "$data"/*/*.tck
copy trk "$data"/*/*.trk
copy vtk "$data"/*/*.vtk
copy trx "$data"/*/*.trx
copy fft "$root"/crates/fiblet-format/tests/*.fft
copy stats "$data"/*/*.tck "$data"/*/*.trk
copy nifti "$data"/*/*.nii.gz
# The same image uncompressed, and its 348-byte header alone.
for f in "$data"/*/*.nii.gz; do
    b="$(basename "$f" .nii.gz)"
    gzip -dc "$f" >"$corpus/nifti/seed-$b.nii"
    head -c 348 "$corpus/nifti/seed-$b.nii" >"$corpus/nifti/seed-$b-header.nii"
done

mkdir -p "$corpus/fiblet" "$corpus/fiblet_crc"
(cd "$here" && cargo +nightly run --quiet --example fiblet_seed -- "$corpus/fiblet")
cp "$corpus"/fiblet/*.fiblet "$corpus/fiblet_crc/"

for t in tck trk vtk trx fiblet fiblet_crc fft nifti stats; do
    echo "$t: $(ls "$corpus/$t" | wc -l) files"
done
