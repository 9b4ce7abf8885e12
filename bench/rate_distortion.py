#!/usr/bin/env python3
"""Rate against distortion against the peers, in one run (issue 19).

For every input `.tck`: bytes per point, largest and mean point error (µm) and encode time of
  * `.fiblet` and `.fiblet.zst` (`fiblet convert`) at each `--max-error` bound and at the
    default (no bound); error = point to point (every decoder order, as the encoder checks it);
  * float32 `.tck` as written by nibabel, and the same `.tck` through zstd (lossless);
  * float16 positions in a TRX (trx-python `TrxFile.from_sft(..., positions float16)`, saved
    with deflate); error = point to point;
  * DIPY `compress_streamlines` (linearisation) at the same tolerances, saved as float32 `.tck`
    (and that through zstd); error = distance from each input point to the reconstructed
    polyline (the method keeps no point correspondence), a looser measure than ours.
Bytes per point are file bytes over the input's points. Writes `results.json`, `table.md` and
`rate_distortion.png` into OUT.

Usage: rate_distortion.py --fiblet BIN --out DIR [--bounds 1,2,5,10] [--zstd-level 19] FILES...
"""
import argparse
import io
import json
import os
import subprocess
import sys
import tempfile
import time
import zipfile

import numpy as np


def load(path):
    import nibabel as nib

    t = nib.streamlines.load(path)
    return [np.asarray(s, dtype=np.float32) for s in t.streamlines], t


def save_tck(streamlines, path):
    import nibabel as nib

    tg = nib.streamlines.Tractogram(streamlines, affine_to_rasmm=np.eye(4))
    nib.streamlines.save(tg, path)


def zstd_bytes(data, level):
    import zstandard

    return len(zstandard.ZstdCompressor(level=level).compress(data))


def point_errors_um(a, b):
    e = []
    for s, t in zip(a, b):
        e.append(np.linalg.norm(s.astype(np.float64) - t.astype(np.float64), axis=1))
    e = np.concatenate(e) * 1000.0 if e else np.zeros(0)
    return float(e.max(initial=0.0)), float(e.mean() if e.size else 0.0)


def polyline_errors_um(orig, comp):
    """Distance (µm) from each original point to the compressed polyline of its streamline."""
    out = []
    for s, c in zip(orig, comp):
        p = s.astype(np.float64)
        c = c.astype(np.float64)
        if len(c) < 2:
            out.append(np.linalg.norm(p - c[0], axis=1))
            continue
        a, b = c[:-1], c[1:]
        ab = b - a
        l2 = np.maximum((ab * ab).sum(1), 1e-30)
        # points × segments
        t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(2) / l2[None], 0.0, 1.0)
        q = a[None] + t[..., None] * ab[None]
        out.append(np.sqrt(((p[:, None, :] - q) ** 2).sum(2)).min(1))
    e = np.concatenate(out) * 1000.0
    return float(e.max()), float(e.mean())


def run_fiblet(fiblet, src, work, bound, level):
    """Encode (with a bound or not), then pack to .fiblet.zst; sizes, errors, times."""
    tag = "default" if bound is None else f"{bound:g}um"
    out = os.path.join(work, f"{tag}.fiblet")
    rep = os.path.join(work, f"{tag}.json")
    cmd = [fiblet, "convert", src, out, "-f", "-q", "--irregular-step", "encode", "--report", rep]
    if bound is not None:
        cmd += ["--max-error", f"{bound:g}"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    t_enc = time.perf_counter() - t0
    if r.returncode != 0:
        return {"bound_um": bound, "failed": r.stderr.strip().splitlines()[-1] if r.stderr else str(r.returncode)}
    report = json.load(open(rep))
    zst = out + ".zst"
    t0 = time.perf_counter()
    r = subprocess.run(
        [fiblet, "convert", out, zst, "-f", "-q", "--zstd-level", str(level)],
        capture_output=True,
        text=True,
    )
    t_zst = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"packing {out}: {r.stderr}")
    return {
        "bound_um": bound,
        "fiblet_bytes": os.path.getsize(out),
        "zst_bytes": os.path.getsize(zst),
        "max_um": report["max_error_um"],
        "checked_max_um": report.get("checked_max_error_um"),
        "mean_um": report["mean_error_um"],
        "points_per_fiblet": report["points_per_fiblet"],
        "encode_s": t_enc,
        "pack_s": t_zst,
    }


def measure_file(path, args):
    name = os.path.basename(path)
    streamlines, _ = load(path)
    n = int(sum(len(s) for s in streamlines))
    rows = []
    work = tempfile.mkdtemp(prefix="rd-")

    # float32 .tck (nibabel) and zstd of it
    t0 = time.perf_counter()
    tck = os.path.join(work, "f32.tck")
    save_tck(streamlines, tck)
    t_tck = time.perf_counter() - t0
    data = open(tck, "rb").read()
    t0 = time.perf_counter()
    zb = zstd_bytes(data, args.zstd_level)
    t_z = time.perf_counter() - t0
    rows.append(dict(method="float32 .tck", bound_um=None, bytes=len(data), max_um=0.0, mean_um=0.0, encode_s=t_tck))
    rows.append(dict(method=f"float32 .tck + zstd -{args.zstd_level}", bound_um=None, bytes=zb, max_um=0.0, mean_um=0.0, encode_s=t_tck + t_z))

    # float16 positions in a TRX, deflated as trx-python writes it
    from dipy.io.stateful_tractogram import Space, StatefulTractogram
    from trx.trx_file_memmap import TrxFile, load as trx_load, save as trx_save

    ref = args.reference
    t0 = time.perf_counter()
    sft = StatefulTractogram(streamlines, ref, Space.RASMM)
    # from_sft takes the tractogram's own dtypes over its argument: set them there
    sft.dtype_dict = {"positions": np.float16, "offsets": np.uint32, "dpp": {}, "dps": {}}
    trx = TrxFile.from_sft(sft)
    assert trx.streamlines._data.dtype == np.float16
    trxp = os.path.join(work, "f16.trx")
    trx_save(trx, trxp, compression_standard=zipfile.ZIP_DEFLATED)
    t_trx = time.perf_counter() - t0
    back = trx_load(trxp)
    pts16 = np.asarray(back.streamlines._data, dtype=np.float32)
    offs = np.cumsum([0] + [len(s) for s in streamlines])
    b16 = [pts16[offs[i]:offs[i + 1]] for i in range(len(streamlines))]
    mx, mn = point_errors_um(streamlines, b16)
    rows.append(dict(method="TRX float16 (deflate)", bound_um=None, bytes=os.path.getsize(trxp), max_um=mx, mean_um=mn, encode_s=t_trx))
    back.close()

    # DIPY linearisation at each tolerance
    from dipy.tracking.streamlinespeed import compress_streamlines

    for b in args.bounds:
        t0 = time.perf_counter()
        comp = compress_streamlines(streamlines, tol_error=b / 1000.0)
        p = os.path.join(work, f"dipy{b:g}.tck")
        save_tck(comp, p)
        t_c = time.perf_counter() - t0
        d = open(p, "rb").read()
        t0 = time.perf_counter()
        zc = zstd_bytes(d, args.zstd_level)
        t_cz = time.perf_counter() - t0
        mx, mn = polyline_errors_um(streamlines, comp)
        rows.append(dict(method="DIPY compress_streamlines .tck", bound_um=b, bytes=len(d), max_um=mx, mean_um=mn, encode_s=t_c))
        rows.append(dict(method=f"DIPY compress_streamlines .tck + zstd -{args.zstd_level}", bound_um=b, bytes=zc, max_um=mx, mean_um=mn, encode_s=t_c + t_cz))

    # ours, every bound and the default, on the very file nibabel wrote (same points)
    for b in [None] + list(args.bounds):
        f = run_fiblet(args.fiblet, tck, work, b, args.zstd_level)
        if "failed" in f:
            rows.append(dict(method=".fiblet", bound_um=b, failed=f["failed"]))
            continue
        rows.append(dict(method=".fiblet", bound_um=b, bytes=f["fiblet_bytes"], max_um=f["max_um"], checked_max_um=f["checked_max_um"], mean_um=f["mean_um"], encode_s=f["encode_s"], points_per_fiblet=f["points_per_fiblet"]))
        rows.append(dict(method=f".fiblet.zst -{args.zstd_level}", bound_um=b, bytes=f["zst_bytes"], max_um=f["max_um"], checked_max_um=f["checked_max_um"], mean_um=f["mean_um"], encode_s=f["encode_s"] + f["pack_s"], points_per_fiblet=f["points_per_fiblet"]))
    for r in rows:
        if "bytes" in r:
            r["bytes_per_point"] = r["bytes"] / n
            r["mpoints_per_s"] = n / r["encode_s"] / 1e6 if r["encode_s"] > 0 else None
    return dict(file=name, points=n, streamlines=len(streamlines), rows=rows)


def fmt(v, d=2):
    return "–" if v is None else f"{v:.{d}f}"


def table(results):
    lines = [
        "| file (points) | method | bound / tolerance µm | B/pt | max µm | mean µm | encode s (M pts/s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for res in results:
        for r in res["rows"]:
            b = "–" if r["bound_um"] is None else f"{r['bound_um']:g}"
            if "failed" in r:
                lines.append(f"| {res['file']} ({res['points']}) | {r['method']} | {b} | not reachable: {r['failed']} | | | |")
                continue
            extra = f" (N = {r['points_per_fiblet']})" if r.get("points_per_fiblet") not in (None, 60) else ""
            lines.append(
                f"| {res['file']} ({res['points']}) | {r['method']}{extra} | {b} | {r['bytes_per_point']:.3f} | "
                f"{fmt(r['max_um'])} | {fmt(r['mean_um'])} | {r['encode_s']:.3f} ({fmt(r['mpoints_per_s'])}) |"
            )
    return "\n".join(lines) + "\n"


def verdicts(results):
    """At each bound: the .fiblet.zst against the smallest peer whose max error is within it."""
    out = []
    for res in results:
        rows = [r for r in res["rows"] if "bytes" in r]
        for b in res_bounds(res):
            ours = [r for r in rows if r["method"].startswith(".fiblet.zst") and r["bound_um"] == b]
            peers = [r for r in rows if not r["method"].startswith(".fiblet") and r["max_um"] <= b
                     and (r["bound_um"] is None or r["bound_um"] <= b)]
            best_peer = min(peers, key=lambda r: r["bytes"]) if peers else None
            if not ours:
                out.append(f"- {res['file']}, {b:g} µm: fiblet cannot hold the bound; smallest peer within it: "
                           f"{best_peer['method']} {best_peer['bytes_per_point']:.3f} B/pt")
                continue
            o = ours[0]
            if best_peer is None:
                out.append(f"- {res['file']}, {b:g} µm: .fiblet.zst {o['bytes_per_point']:.3f} B/pt; no peer within it")
            else:
                word = "smaller" if o["bytes"] < best_peer["bytes"] else "**larger**"
                out.append(f"- {res['file']}, {b:g} µm: .fiblet.zst {o['bytes_per_point']:.3f} B/pt, {word} than "
                           f"{best_peer['method']} {best_peer['bytes_per_point']:.3f} B/pt")
    return "\n".join(out) + "\n"


def summary(results):
    """One row per file and bound: ours against each peer (bytes per point, max error, time)."""
    lines = [
        "| file (points) | bound µm | .fiblet B/pt | .fiblet.zst B/pt | our max µm (N) | our encode s | "
        "DIPY linearised + zstd B/pt (max µm) | TRX float16 B/pt (max µm) | float32 .tck + zstd B/pt | "
        ".fiblet.zst against the smallest peer within the bound |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        rows = res["rows"]
        get = lambda m, b: next((r for r in rows if r["method"].startswith(m) and r["bound_um"] == b), None)
        f16 = get("TRX float16", None)
        f32z = get("float32 .tck + zstd", None)
        for b in [None] + res_bounds(res):
            fib, zst = get(".fiblet", b), get(".fiblet.zst", b)
            if b is None:
                dipy = None
            else:
                dipy = get("DIPY compress_streamlines .tck + zstd", b)
            cap = fib["max_um"] if (b is None and fib and "bytes" in fib) else b
            peers = [r for r in rows if "bytes" in r and not r["method"].startswith(".fiblet")
                     and r["max_um"] <= cap + 1e-9 and (r["bound_um"] is None or r["bound_um"] <= cap)]
            bp = min(peers, key=lambda r: r["bytes"]) if peers else None
            if fib is None or "failed" in fib:
                reach = fib["failed"].split("reachable is about ")[-1].split(" µm")[0] if fib else "?"
                ours = f"| not held (reachable ≈ {reach} µm) | | | |"
                verdict = f"behind: {bp['method']} {bp['bytes_per_point']:.3f}" if bp else "–"
            else:
                n = fib.get("points_per_fiblet")
                ours = (f"| {fib['bytes_per_point']:.3f} | {zst['bytes_per_point']:.3f} | {fib['max_um']:.2f} ({n}) | "
                        f"{zst['encode_s']:.2f} |")
                if bp is None:
                    verdict = "no peer within it"
                elif zst["bytes"] < bp["bytes"]:
                    verdict = f"smaller ({bp['bytes_per_point']:.3f}, {bp['method']})"
                else:
                    verdict = f"**behind** ({bp['bytes_per_point']:.3f}, {bp['method']})"
            d = f"{dipy['bytes_per_point']:.3f} ({dipy['max_um']:.2f})" if dipy else "–"
            btxt = "default" if b is None else f"{b:g}"
            lines.append(
                f"| {res['file']} ({res['points']}) | {btxt} {ours} {d} | "
                f"{f16['bytes_per_point']:.3f} ({f16['max_um']:.2f}) | {f32z['bytes_per_point']:.3f} | {verdict} |"
            )
    return "\n".join(lines) + "\n"


def res_bounds(res):
    return sorted({r["bound_um"] for r in res["rows"] if r["bound_um"] is not None})


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(results)
    cols = min(3, k)
    rows_n = (k + cols - 1) // cols
    fig, axes = plt.subplots(rows_n, cols, figsize=(5.2 * cols, 4.2 * rows_n), squeeze=False)
    style = {
        ".fiblet": ("o-", "C0"),
        ".fiblet.zst": ("s-", "C1"),
        "DIPY compress_streamlines .tck": ("^--", "C2"),
        "DIPY compress_streamlines .tck + zstd": ("v--", "C3"),
        "TRX float16 (deflate)": ("D", "C4"),
        "float32 .tck": ("x", "C5"),
        "float32 .tck + zstd": ("P", "C6"),
    }
    for ax, res in zip(axes.flat, results):
        groups = {}
        for r in res["rows"]:
            if "bytes" not in r:
                continue
            key = r["method"].split(" -")[0]
            groups.setdefault(key, []).append(r)
        for key, rs in groups.items():
            rs = sorted(rs, key=lambda r: r["bytes_per_point"])
            m, c = style.get(key, ("*", "k"))
            # zero error (lossless) drawn at the axis floor
            ys = [max(r["max_um"], 0.05) for r in rs]
            ax.plot([r["bytes_per_point"] for r in rs], ys, m, color=c, label=key, ms=5)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("bytes per point")
        ax.set_ylabel("max error µm (lossless at 0.05)")
        ax.set_title(f"{res['file']} ({res['points']} points)", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[k:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fiblet", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--bounds", default="1,2,5,10")
    ap.add_argument("--zstd-level", type=int, default=19)
    ap.add_argument("--reference", required=True, help="NIfTI for the TRX header")
    ap.add_argument("--tables-only", action="store_true", help="remake the tables from OUT/results.json")
    ap.add_argument("files", nargs="*")
    args = ap.parse_args()
    args.bounds = [float(b) for b in args.bounds.split(",")]
    os.makedirs(args.out, exist_ok=True)
    results = []
    if args.tables_only:
        results = json.load(open(os.path.join(args.out, "results.json")))
    for f in args.files:
        print(f"{f} ...", file=sys.stderr, flush=True)
        results.append(measure_file(f, args))
    json.dump(results, open(os.path.join(args.out, "results.json"), "w"), indent=1)
    t = table(results)
    v = verdicts(results)
    open(os.path.join(args.out, "table.md"), "w").write(t + "\n" + v)
    open(os.path.join(args.out, "summary.md"), "w").write(summary(results))
    print(summary(results))
    plot(results, os.path.join(args.out, "rate_distortion.png"))
    print(t)
    print(v)


if __name__ == "__main__":
    main()
