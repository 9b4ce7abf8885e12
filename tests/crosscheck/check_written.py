"""Check that files written by `fiblet convert` are read back by independent readers with
the same points: nibabel (.tck, .trk), VTK's vtkPolyDataReader (.vtk), trx-python (.trx).

Usage: python tests/crosscheck/check_written.py OUTDIR [--fiblet PATH]
Converts committed fixtures into OUTDIR with every output format, loads the input with its
own reference reader and the output with the output's reference reader, and compares the
streamlines (offsets exactly, points to 1e-4 mm). Prints one line per case and a final
`N passed, N failed` line; exits 1 if anything failed (2 if it could not run at all).
"""
import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from dump_expected import load_nibabel, load_trx, load_vtk  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
REFERENCE = DATA / "peers" / "mask.nii.gz"
INPUTS = [
    DATA / "peers" / "dipy_det_40.trk",
    DATA / "peers" / "mrtrix_sdstream_40.tck",
    DATA / "peers" / "dipy_det_40.vtk",
    DATA / "peers" / "mrtrix_sdstream_40.vtk",
    DATA / "peers" / "dipy_det_40.trx",
    DATA / "dipy" / "tracks300.trk",
    DATA / "nibabel" / "complex.trk",
    DATA / "nibabel" / "standard.LPS.trk",
    DATA / "nibabel" / "simple.tck",
]
OUTPUTS = ["tck", "trk", "vtk", "trx"]
LOADERS = {".tck": load_nibabel, ".trk": load_nibabel, ".vtk": load_vtk, ".trx": load_trx}


def find_fiblet(arg):
    for c in [arg, os.environ.get("FIBLET"), shutil.which("fiblet"),
              ROOT / "target" / "release" / "fiblet", ROOT / "target" / "debug" / "fiblet"]:
        if c and Path(c).is_file():
            return str(c)
    sys.exit("check_written.py: no fiblet binary (pass --fiblet PATH or set FIBLET)")


def compare(a, b):
    _, sa, _, _ = a
    _, sb, _, _ = b
    if len(sa) != len(sb):
        return f"{len(sa)} vs {len(sb)} streamlines"
    for i, (x, y) in enumerate(zip(sa, sb)):
        if len(x) != len(y):
            return f"streamline {i}: {len(x)} vs {len(y)} points"
        d = np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64))
        if d.size and d.max() > 1e-4:
            return f"streamline {i}: max point difference {d.max():.3g} mm"
    return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("outdir")
    ap.add_argument("--fiblet")
    args = ap.parse_args()
    fiblet = find_fiblet(args.fiblet)
    out = Path(args.outdir)
    out.mkdir(parents=True, exist_ok=True)
    passed = failed = 0
    for src in INPUTS:
        expected = LOADERS[src.suffix](src)
        for ext in OUTPUTS:
            dst = out / f"{src.parent.name}_{src.stem}_from_{src.suffix[1:]}.{ext}"
            case = f"{src.relative_to(DATA)} -> .{ext}"
            cmd = [fiblet, "convert", str(src), str(dst), "-f", "--quiet"]
            if ext in ("trk", "trx"):
                cmd += ["--reference", str(REFERENCE)]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                print(f"FAIL {case}: fiblet exited {r.returncode}: {r.stderr.strip()}")
                failed += 1
                continue
            try:
                got = LOADERS["." + ext](dst)
                problem = compare(expected, got)
            except Exception as e:  # a reader refusing our file is a failure, not a crash
                problem = f"{type(e).__name__}: {e}"
            if problem:
                print(f"FAIL {case}: {problem}")
                failed += 1
            else:
                print(f"ok   {case} ({got[0]})")
                passed += 1
    print(f"{passed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
