"""The GIL is released while the extension reads, encodes, decodes and renders: another Python
thread keeps running meanwhile. With the GIL held it would not run until the call returned:
`ticks_during(lambda: sorted(two_million_floats))` (0.6 s in C with the GIL) gives 1 tick."""

import threading
import time

import numpy as np

import fiblets


def big(n=3000, points=200, step=0.5):
    rng = np.random.default_rng(1)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = np.arange(points)[None, :, None] * step
    pts = (rng.uniform(-50, 50, (n, 1, 3)) + d[:, None, :] * t).reshape(-1, 3)
    return fiblets.Tractogram(pts, np.arange(n + 1) * points)


def ticks_during(fn):
    """How many times the main thread ran a Python loop while `fn` ran in another thread."""
    done = threading.Event()
    out = {}

    def work():
        t0 = time.perf_counter()
        out["r"] = fn()
        out["s"] = time.perf_counter() - t0
        done.set()

    th = threading.Thread(target=work)
    ticks = 0
    th.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    th.join()
    return ticks, out["s"]


def test_encode_and_load_run_beside_python(tmp_path):
    t = big()
    ticks, secs = ticks_during(lambda: fiblets.encode(t.points, t.offsets, mode="best"))
    # ~1 ms a tick: a thread blocked on the GIL would tick once or twice in all
    assert secs > 0.05 and ticks > 10, (ticks, secs)
    p = tmp_path / "b.tck"
    t.save(p)
    ticks, secs = ticks_during(lambda: [fiblets.load(p) for _ in range(5)])
    assert ticks > 5, (ticks, secs)


def test_decode_and_render_run_beside_python():
    t = big(1500)
    data, _ = fiblets.encode(t.points, t.offsets, mode="best-fast")
    ticks, secs = ticks_during(lambda: [fiblets.decode(data) for _ in range(5)])
    assert ticks > 5, (ticks, secs)
    if fiblets.HAS_RENDER:
        ticks, secs = ticks_during(lambda: fiblets.render(t, size=(320, 240)))
        assert ticks > 10, (ticks, secs)
