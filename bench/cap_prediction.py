#!/usr/bin/env python3
"""How much narrower could best mode's per-fiblet caps be if each step's cap were centred on a
smoothed direction instead of the previous step's direction?

Best mode codes each direction in a cap around the previous direction (the frame follows the
fiber exactly). A frame that only follows a fraction beta of each turn centres the cap on an
exponential average of past directions, which suits trackers that draw each step around a
slowly turning fibre orientation (iFOD1) and hurts smooth ones (deterministic tracking).
The cap a fiblet needs is its largest residual angle; the code cell, and so the error at
8 bits a point, scales with it. This measures the residuals on real files, for several beta
(1 = the current codec):

    python3 bench/cap_prediction.py FILE.tck... [--max-fibers N]

A measurement for the design of a future bitstream, not a test (numpy only).
"""
import sys

import numpy as np

BLOCK_CODES = 58  # codes in a 60-point fiblet


def read_tck(path):
    data = open(path, "rb").read()
    head = data[: data.index(b"END\n")].decode(errors="replace")
    offset = int([l for l in head.split("\n") if l.startswith("file:")][0].split()[-1])
    a = np.frombuffer(data[offset:], dtype="<f4").reshape(-1, 3)
    fibers, start = [], 0
    for i in np.where(~np.isfinite(a[:, 0]))[0]:
        if i > start:
            fibers.append(a[start:i].astype(np.float64))
        start = i + 1
        if np.isinf(a[i, 0]):
            break
    return fibers


def toward(a, d, beta):
    """a turned towards d by beta of the angle between them (both unit)."""
    th = np.arccos(np.clip(a @ d, -1.0, 1.0))
    if th < 1e-12:
        return d.copy()
    v = (np.sin((1 - beta) * th) * a + np.sin(beta * th) * d) / np.sin(th)
    return v / np.linalg.norm(v)


def main():
    args = sys.argv[1:]
    max_fibers = None
    if "--max-fibers" in args:
        i = args.index("--max-fibers")
        max_fibers = int(args[i + 1])
        del args[i : i + 2]
    for path in args:
        fibers = read_tck(path)[:max_fibers]
        print(f"{path} ({len(fibers)} fibers)")
        base = None
        for beta in (1.0, 0.75, 0.5, 0.35, 0.25):
            res, block_max = [], []
            for f in fibers:
                d = np.diff(f, axis=0)
                d /= np.linalg.norm(d, axis=1)[:, None]
                axis, r = d[0], []
                for j in range(1, len(d)):
                    r.append(np.degrees(np.arccos(np.clip(axis @ d[j], -1.0, 1.0))))
                    axis = toward(axis, d[j], beta)
                r = np.array(r)
                res.append(r)
                block_max += [r[k : k + BLOCK_CODES].max() for k in range(0, len(r), BLOCK_CODES)]
            r = np.concatenate(res)
            bm = float(np.mean(block_max))
            base = base or bm
            print(
                f"  beta {beta:4.2f}: residual rms {np.sqrt(np.mean(r * r)):6.2f} deg, "
                f"p99 {np.percentile(r, 99):6.2f}, max {r.max():6.2f} | mean fiblet cap "
                f"{bm:6.2f} deg ({bm / base:.2f} of beta 1)"
            )


if __name__ == "__main__":
    main()
