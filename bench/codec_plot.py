#!/usr/bin/env python3
"""Error against bytes and against encode time, from `fiblet bench codec --json` (issue 3).

Usage: python3 bench/codec_plot.py BENCH.json OUT.svg

Two panels, log–log: mean point error (µm) against bytes per point, and against encode
throughput (M points/s, one thread). One colour per setting, one marker per input file. Rows
without error (raw float32) or without an encode time are left out of the panel they cannot sit
in. Plain SVG written by hand: no plotting library to install.
"""
import json
import math
import sys

W, H = 520, 400  # one panel
M = dict(left=62, right=16, top=30, bottom=48)
COLOURS = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
    "#bcbd22", "#17becf", "#000000", "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5",
    "#c49c94", "#f7b6d2", "#dbdb8d", "#9edae5", "#393b79", "#637939",
]
MARKERS = ["circle", "square", "triangle", "diamond", "cross", "down", "star"]


def marker(kind, x, y, colour):
    r = 4.5
    if kind == "circle":
        return f'<circle cx="{x:.1f}" cy="{y:.1f}" r="{r}" fill="{colour}"/>'
    if kind == "square":
        return f'<rect x="{x - r:.1f}" y="{y - r:.1f}" width="{2 * r}" height="{2 * r}" fill="{colour}"/>'
    pts = {
        "triangle": [(0, -r * 1.2), (r * 1.1, r * 0.8), (-r * 1.1, r * 0.8)],
        "down": [(0, r * 1.2), (r * 1.1, -r * 0.8), (-r * 1.1, -r * 0.8)],
        "diamond": [(0, -r * 1.3), (r * 1.1, 0), (0, r * 1.3), (-r * 1.1, 0)],
        "star": [(r * 1.3 * math.sin(a * math.pi / 5) * (1 if a % 2 == 0 else 0.45),
                  -r * 1.3 * math.cos(a * math.pi / 5) * (1 if a % 2 == 0 else 0.45))
                 for a in range(10)],
    }
    if kind in pts:
        p = " ".join(f"{x + dx:.1f},{y + dy:.1f}" for dx, dy in pts[kind])
        return f'<polygon points="{p}" fill="{colour}"/>'
    return (f'<path d="M{x - r},{y - r}L{x + r},{y + r}M{x - r},{y + r}L{x + r},{y - r}" '
            f'stroke="{colour}" stroke-width="2"/>')


def log_axis(lo, hi):
    a, b = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    return a, max(b, a + 1)


def panel(rows, xkey, xlabel, ox, colour_of, marker_of, xscale=1.0):
    pts = [(r[xkey] * xscale, r["mean_um"], r) for r in rows
           if r.get(xkey) and r.get("mean_um") and r["mean_um"] > 0]
    if not pts:
        return ""
    xa, xb = log_axis(min(p[0] for p in pts), max(p[0] for p in pts))
    ya, yb = log_axis(min(p[1] for p in pts), max(p[1] for p in pts))
    pw, ph = W - M["left"] - M["right"], H - M["top"] - M["bottom"]

    def sx(v):
        return ox + M["left"] + (math.log10(v) - xa) / (xb - xa) * pw

    def sy(v):
        return M["top"] + ph - (math.log10(v) - ya) / (yb - ya) * ph

    out = [f'<rect x="{ox + M["left"]}" y="{M["top"]}" width="{pw}" height="{ph}" '
           f'fill="none" stroke="#444"/>']
    for e in range(xa, xb + 1):
        x = sx(10 ** e)
        out.append(f'<line x1="{x:.1f}" y1="{M["top"]}" x2="{x:.1f}" y2="{M["top"] + ph}" stroke="#ddd"/>')
        out.append(f'<text x="{x:.1f}" y="{M["top"] + ph + 16}" text-anchor="middle">{10 ** e:g}</text>')
    for e in range(ya, yb + 1):
        y = sy(10 ** e)
        out.append(f'<line x1="{ox + M["left"]}" y1="{y:.1f}" x2="{ox + M["left"] + pw}" y2="{y:.1f}" stroke="#ddd"/>')
        out.append(f'<text x="{ox + M["left"] - 6}" y="{y + 4:.1f}" text-anchor="end">{10 ** e:g}</text>')
    out.append(f'<text x="{ox + M["left"] + pw / 2}" y="{H - 10}" text-anchor="middle">{xlabel}</text>')
    out.append(f'<text transform="translate({ox + 16},{M["top"] + ph / 2}) rotate(-90)" '
               f'text-anchor="middle">mean error (µm)</text>')
    for x, y, r in pts:
        out.append(marker(marker_of[r["input"]], sx(x), sy(y), colour_of[r["setting"]]))
    return "\n".join(out)


def main():
    rows = json.load(open(sys.argv[1]))
    for r in rows:
        r["input"] = r["input"].rsplit("/", 1)[-1]
    settings = list(dict.fromkeys(r["setting"] for r in rows))
    inputs = list(dict.fromkeys(r["input"] for r in rows))
    colour_of = {s: COLOURS[i % len(COLOURS)] for i, s in enumerate(settings)}
    marker_of = {f: MARKERS[i % len(MARKERS)] for i, f in enumerate(inputs)}
    legend_rows = max(len(settings), len(inputs))
    total_h = H + 20 + 18 * legend_rows
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{2 * W}" height="{total_h}" '
             f'font-family="sans-serif" font-size="12">',
             f'<rect width="{2 * W}" height="{total_h}" fill="white"/>',
             f'<text x="{W / 2}" y="18" text-anchor="middle" font-weight="bold">error against bytes</text>',
             f'<text x="{W * 1.5}" y="18" text-anchor="middle" font-weight="bold">'
             f'error against encode time (one thread)</text>',
             panel(rows, "bytes_per_point", "bytes per point", 0, colour_of, marker_of),
             panel(rows, "encode_pts_per_s", "encode, M points/s", W, colour_of, marker_of, 1e-6)]
    y0 = H + 20
    for i, s in enumerate(settings):
        parts.append(f'<rect x="{M["left"]}" y="{y0 + 18 * i - 9}" width="10" height="10" fill="{colour_of[s]}"/>')
        parts.append(f'<text x="{M["left"] + 16}" y="{y0 + 18 * i}">{s}</text>')
    for i, f in enumerate(inputs):
        parts.append(marker(marker_of[f], W + M["left"] + 5, y0 + 18 * i - 4, "#333"))
        parts.append(f'<text x="{W + M["left"] + 16}" y="{y0 + 18 * i}">{f}</text>')
    parts.append("</svg>")
    with open(sys.argv[2], "w") as out:
        out.write("\n".join(parts) + "\n")


if __name__ == "__main__":
    main()
