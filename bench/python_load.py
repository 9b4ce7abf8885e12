"""Times and peak memory of loading one tractogram in Python with fiblets, nibabel and
trx-python, each run in a fresh interpreter (so peak RSS is the loader's own: the interpreter,
the modules, the file's mapped pages and the arrays), best of RUNS; imports are not timed.
Not a test. Usage: python bench/python_load.py RUNS FILE... (bench/python_load.sh sets it up)
Prints a markdown table: loader, file, best wall seconds, GB/s, peak RSS (GiB), × nibabel."""

import os
import subprocess
import sys
import time

# (imports, timed load): each loader's modules are imported before the clock starts
LOADERS = {
    "fiblets.load": ("import fiblets", "t = fiblets.load(P); n = len(t.points)"),
    "nib.streamlines.load": ("import nibabel as nib",
                             "t = nib.streamlines.load(P); n = len(t.streamlines.get_data())"),
    # bounded memory: whole streamlines by chunks of ~1 M points, none kept
    "fiblets.open().chunks()": ("import fiblets",
                                "n = sum(len(c.points) for c in fiblets.open(P).chunks())"),
    # trx-python's generic loader: .tck/.trk through DIPY's load_tractogram (a reference is
    # needed for .tck: "same" is not allowed there)
    "trx.io.load": ("from trx.io import load",
                    "t = load(P, R); n = len(t.streamlines.get_data())"),
}


def run(code, path: str, reference: str):
    setup, timed = code
    prog = (f"import time; P = {path!r}; R = {reference!r}\n{setup}\n"
            f"t0 = time.perf_counter()\n{timed}\nprint(time.perf_counter() - t0, n)")
    p = subprocess.Popen([sys.executable, "-c", prog], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(p.pid, 0)
    out, err = p.stdout.read(), p.stderr.read()
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise SystemExit(f"{code[1]} on {path} failed:\n{err}")
    secs, n = out.split()
    return float(secs), int(n), usage.ru_maxrss * 1024  # ru_maxrss is in KiB on Linux


def main():
    runs = int(sys.argv[1])
    reference = os.environ.get("REFERENCE", "")
    print(f"{os.cpu_count()} cores, load {open('/proc/loadavg').read().split()[:3]}, "
          f"best of {runs} runs, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print()
    print("| file | loader | best s | GB/s | peak RSS GiB | points | × nibabel |")
    print("|---|---|---|---|---|---|---|")
    for path in sys.argv[2:]:
        size = os.path.getsize(path)
        subprocess.run(["cat", path], stdout=subprocess.DEVNULL, check=True)  # page cache
        res = {}
        for name, code in LOADERS.items():
            best, peak, n = None, 0, 0
            for _ in range(runs):
                s, n, rss = run(code, path, reference)
                best = s if best is None else min(best, s)
                peak = max(peak, rss)
            res[name] = (best, peak, n)
        nib_s = res["nib.streamlines.load"][0]
        for name, (s, peak, n) in res.items():
            print(f"| {os.path.basename(path)} ({size / 1e9:.2f} GB) | `{name}` | {s:.3f} | "
                  f"{size / 1e9 / s:.2f} | {peak / 2**30:.2f} | {n} | {nib_s / s:.1f}× |")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
