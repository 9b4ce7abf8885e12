#!/bin/bash
# Decode throughput, 3 rounds alternating two builds of the throughput example (paper and best):
#   OLD=/path/to/target-before NEW=/path/to/target-after bash bench/decode_rounds.sh > out.txt
# (each a CARGO_TARGET_DIR where `cargo build --release -p fiblet-codec --example throughput` ran;
# files from shared/peers/make_tractogram.sh and the MRtrix3 runs named in BENCHMARKS.md)
FILES="${FILES:-/tmp/peer-data/dipy_det.tck /tmp/peer-data/mrtrix_ifod2.tck /tmp/peer-data/mrtrix_sdstream.tck /tmp/peer-data/mrtrix_tensordet.tck /tmp/codec-data/mrtrix_ifod1_0.1.tck /tmp/codec-data/mrtrix_ifod1_0.5.tck /tmp/codec-data/mrtrix_sdstream_0.1.tck}"
for r in 1 2 3; do
  for b in "$OLD" "$NEW"; do
    for s in paper best; do
      echo "# round $r binary $(basename $b) setting $s $(date -u +%H:%M:%S) load $(cut -d' ' -f1 /proc/loadavg)"
      $b/release/examples/throughput --seq-only --reps 1 --dec-reps 40 --only $s $FILES
    done
  done
done
