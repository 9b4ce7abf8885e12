#!/usr/bin/env python3
"""Best-of-rounds decode table from the throughput example's `--seq-only` lines, for two
binaries run in alternating rounds (`# round R binary B setting S` lines before each run):

    python3 bench/decode_table.py bench/results/decode-session6/throughput.txt BEFORE AFTER

Checks that both binaries decoded the same bits (the `seq` hash of every file and setting).
"""
import re
import sys
from collections import defaultdict

path, before, after = sys.argv[1:4]
best = defaultdict(float)
hashes = defaultdict(set)
binary = None
for line in open(path):
    m = re.match(r"# round \d+ binary (\S+) setting (\S+)", line)
    if m:
        binary = m.group(1)
        continue
    m = re.match(r"(\S+)\s+(\S+)\s+pts\s+(\d+).*?dec\s+([\d.]+) Mp/s(?: reused\s+([\d.]+) Mp/s)?.*seq ([0-9a-f]+)", line)
    if not m:
        continue
    name, setting, _, dec, reused, seq = m.groups()
    key = (name, setting)
    best[key + (binary, "dec")] = max(best[key + (binary, "dec")], float(dec))
    if reused:
        best[key + (binary, "reused")] = max(best[key + (binary, "reused")], float(reused))
    hashes[key].add(seq)
keys = sorted({k[:2] for k in best}, key=lambda k: (k[1], k[0]))
print("| file | setting | before: decode_sequential | after: decode_sequential | after: into a reused buffer |")
print("|---|---|---|---|---|")
for k in keys:
    print(f"| {k[0]} | {k[1]} | {best[k + (before, 'dec')]:.1f} | {best[k + (after, 'dec')]:.1f} | {best[k + (after, 'reused')]:.1f} |")
bad = [k for k in keys if len(hashes[k]) != 1]
print()
print("same decoded bits in both binaries:", "yes" if not bad else f"NO: {bad}")
