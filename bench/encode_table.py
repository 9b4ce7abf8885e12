#!/usr/bin/env python3
"""Markdown table of `fiblet bench encode --json` files: one row per input, mode and encoder.

Usage: python3 bench/encode_table.py OUT/encode.json [OUT/encode-2threads.json ...]
"""
import json
import sys


def main(paths):
    print("| input | mode | encoder (device) | points | M points/s | dispatch M points/s "
          "| prepare / upload / dispatch / download / finish (s) | mean / max µm | same stream as the CPU |")
    print("|---|---|---|---|---|---|---|---|---|")
    for path in paths:
        with open(path) as f:
            rows = json.load(f)
        for r in rows:
            gpu = r["encoder"] == "gpu"
            parts = (" / ".join(f"{r[k]:.3f}" for k in
                                ("prepare_s", "upload_s", "kernel_s", "download_s", "finish_s"))
                     if gpu else "")
            kernel = f"{r['kernel_points_per_s'] / 1e6:.1f}" if gpu else ""
            same = ""
            if r.get("blocks_differing_from_cpu") is not None:
                same = ("yes" if r["blocks_differing_from_cpu"] == 0
                        and r.get("same_table_and_report_as_cpu") else
                        f"no: {r['blocks_differing_from_cpu']} blocks differ")
            print(f"| {r['input']} | {r['mode']} | {r['encoder']} ({r['device']}) | "
                  f"{r['points'] / 1e6:.1f} M | {r['points_per_s'] / 1e6:.2f} | {kernel} | {parts} | "
                  f"{r['mean_error_um']:.2f} / {r['max_error_um']:.2f} | {same} |")


if __name__ == "__main__":
    main(sys.argv[1:])
