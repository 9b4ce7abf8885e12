#!/usr/bin/env python3
"""Markdown table of `fiblet bench render --json` files (bench/render.sh writes them).

Usage: python3 bench/render_table.py OUT/render-*.json

Columns: G seg/s drawn = segments drawn / frame time; G seg/s of the scene = all segments of
the tractogram / frame time (what culling buys); block GB/s = bytes of the fiblet blocks that
were decoded (76 bytes per 60-point fiblet) / frame time, to set against the card's memory
bandwidth (H100 SXM HBM3: 3.35 TB/s). steady ms = median of the frames after the first (the
paper's and two-pass culling decode everything in their first frame, which has no previous one;
slow pipelines under a time budget draw only a few frames, so their median is not their steady
state). Rates use the steady time where there is one.
"""
import json
import sys


def rows(path):
    d = json.load(open(path))
    segs = d["segments"]
    fiblets = d["fiblets"]
    for r in d["runs"]:
        if "error" in r:
            yield f"| {segs / 1e9:.2f} G | {r['pipeline']} | – | – | – | – | – | – | – | – | – | {r['error']} |"
            continue
        steady = r.get("median_after_first_ms")
        ms = steady if steady is not None else r["median_ms"]
        block_bytes = 76 if r["pipeline"] != "lines" else 0
        decoded = r["fiblets_decoded_mean"]
        frac = f"{100 * decoded / fiblets:.1f} %" if r["pipeline"] != "lines" else "–"
        gbs = f"{block_bytes * decoded / ms / 1e6:.0f}" if block_bytes else "–"
        wrong = r.get("wrong_pixels")
        # the first frame of the coverage schemes has no previous one: it is not compared
        wrong = "–" if wrong is None else f"max {max(wrong[1:] or wrong)} / frame"
        yield (
            f"| {segs / 1e9:.2f} G | {r['pipeline']} | {r['culling']} | {r['frames']} | "
            f"{r['median_ms']:.2f} | {'–' if steady is None else f'{steady:.2f}'} | "
            f"{r['p95_ms']:.2f} | {frac} | {r['segments_drawn_mean'] / ms / 1e6:.2f} | "
            f"{segs / ms / 1e6:.2f} | {gbs} | {wrong} |"
        )


print("| segments | pipeline | culling | frames | median ms | steady ms | p95 ms | fiblets decoded | "
      "G seg/s drawn | G seg/s of the scene | block GB/s | wrong pixels |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
for p in sys.argv[1:]:
    for row in rows(p):
        print(row)
