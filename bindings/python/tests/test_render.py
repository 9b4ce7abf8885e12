"""`fiblets.render` on lavapipe (software Vulkan), checked against an independent CPU
projection of the points with the returned camera: the fiber-id buffer is nonzero exactly
where the projected streamlines land, within a pixel, and names a streamline found there."""

import numpy as np
import pytest

import fiblets
from conftest import PEERS

pytestmark = pytest.mark.skipif(not fiblets.HAS_RENDER, reason="built without render")


def helices(n=12, points=200, step=0.5):
    """`n` helices of constant step around different axes (a tractogram with gaps)."""
    rng = np.random.default_rng(7)
    pts, offs = [], [0]
    for i in range(n):
        t = np.arange(points) * step / 6.0
        centre = rng.uniform(-30, 30, 3)
        p = np.stack([5 * np.cos(t), 5 * np.sin(t), t * 1.2], 1) + centre
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1).mean()
        p = centre + (p - centre) * (step / seg)
        pts.append(p)
        offs.append(offs[-1] + points)
    return fiblets.Tractogram(np.concatenate(pts), offs)


def project(t, cam, sub=8):
    """Pixel (col, row) and streamline of points sampled along every segment."""
    m = cam["projection"].astype(np.float64) @ cam["view"].astype(np.float64)
    cols, rows, ids = [], [], []
    for i, s in enumerate(t):
        s = s.astype(np.float64)
        a, b = s[:-1], s[1:]
        f = (np.arange(sub) / sub)[:, None, None]
        q = (a[None] * (1 - f) + b[None] * f).reshape(-1, 3)
        q = np.concatenate([q, s[-1:]])
        h = np.concatenate([q, np.ones((len(q), 1))], 1) @ m.T
        ndc = h[:, :3] / h[:, 3:4]
        ok = (h[:, 3] > 0) & (ndc[:, 2] >= 0) & (ndc[:, 2] <= 1)
        cols.append((ndc[ok, 0] * 0.5 + 0.5) * cam["width"])
        rows.append((ndc[ok, 1] * 0.5 + 0.5) * cam["height"])
        ids.append(np.full(ok.sum(), i + 1))
    return np.concatenate(cols), np.concatenate(rows), np.concatenate(ids)


def dilate(mask):
    out = mask.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out |= np.roll(np.roll(mask, dy, 0), dx, 1)
    return out


@pytest.mark.parametrize("pipeline", ["lines", "mesh", "compute"])
def test_ids_land_where_the_cpu_projection_does(pipeline):
    t = helices()
    r = fiblets.render(t, size=(320, 240), camera={"azimuth": 30, "elevation": 20},
                       shading="fiber", pipeline=pipeline, culling="none")
    # at this size a camera 2° off already leaves pixels drawn away from the projection
    h, w = 240, 320
    assert r.rgba.shape == (h, w, 4) and r.rgba.dtype == np.uint8
    assert r.ids.shape == (h, w) and r.ids.dtype == np.uint32
    cols, rows, ids = project(t, r.camera)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    assert inside.mean() > 0.99  # the whole tractogram fits the default view
    c, rr, ii = cols[inside].astype(int), rows[inside].astype(int), ids[inside]
    hit = np.zeros((h, w), bool)
    hit[rr, c] = True
    drawn = r.ids > 0
    assert drawn.sum() > 100
    # every drawn pixel is within a pixel of the projection, and every projected pixel is drawn
    assert not (drawn & ~dilate(hit)).any(), "pixels drawn where no streamline projects"
    assert not (hit & ~dilate(drawn)).any(), "projected pixels left empty"
    # each drawn pixel names a streamline that projects within a pixel of it
    near = {}
    for y, x, i in zip(rr, c, ii):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                near.setdefault((y + dy, x + dx), set()).add(int(i))
    ys, xs = np.nonzero(drawn)
    wrong = sum(int(r.ids[y, x]) not in near.get((y, x), ()) for y, x in zip(ys, xs))
    assert wrong == 0
    # the image shows something where ids are set and is uniform elsewhere
    bg = r.rgba[~drawn]
    assert (bg == bg[0]).all()
    assert (r.rgba[drawn] != bg[0]).any(axis=1).mean() > 0.95


def test_render_a_fiblet_path_as_stored(tmp_path):
    src = fiblets.load(PEERS / "mrtrix_sdstream_40.tck")
    p = tmp_path / "c.fiblet"
    src.save(p)
    a = fiblets.render(p, size=(96, 64), camera=(90, 0, 1.0))
    z = tmp_path / "c.fiblet.zst"
    src.save(z)
    np.testing.assert_array_equal(fiblets.render(z, size=(96, 64), camera=(90, 0, 1.0)).ids,
                                  a.ids)
    b = fiblets.render(fiblets.load(p), size=(96, 64), camera=(90, 0, 1.0), pipeline="lines")
    assert (a.ids > 0).sum() > 50
    # the stored fiblets and the decoded line strips cover the same pixels within one
    assert not ((a.ids > 0) & ~dilate(b.ids > 0)).any()
    assert not ((b.ids > 0) & ~dilate(a.ids > 0)).any()


def test_bad_render_options_are_value_errors():
    t = helices(2)
    with pytest.raises(ValueError, match="shading"):
        fiblets.render(t, size=(32, 32), shading="glossy")
    with pytest.raises(ValueError, match="pipeline"):
        fiblets.render(t, size=(32, 32), pipeline="raytrace")
    with pytest.raises(ValueError, match="size"):
        fiblets.render(t, size=(0, 32))


def test_background_and_lit_shading():
    t = helices(4)
    r = fiblets.render(t, size=(64, 48), shading="illuminated", background=(0.2, 0.4, 0.6))
    bg = r.rgba[r.ids == 0]
    assert len(bg) > 0
    np.testing.assert_allclose(bg[:, :3].astype(float), [[51, 102, 153]] * len(bg), atol=1.5)
    flat = fiblets.render(t, size=(64, 48), shading="orientation")
    np.testing.assert_array_equal(flat.ids, r.ids)  # shading does not move lines
    with pytest.raises(ValueError, match="background"):
        fiblets.render(t, size=(8, 8), background=(2, 0, 0))


def test_criteria_and_keep_leave_only_the_kept_streamlines():
    t = helices()
    lengths = np.array([np.linalg.norm(np.diff(s, axis=0), axis=1).sum() for s in t])
    keep = np.arange(len(lengths)) % 3 == 0
    r = fiblets.render(t, size=(240, 180), camera={"azimuth": 30, "elevation": 20},
                       pipeline="compute", keep=keep)
    drawn = set(np.unique(r.ids)) - {0}
    assert drawn and all(keep[i - 1] for i in drawn)
    r = fiblets.render(t, size=(240, 180), camera={"azimuth": 30, "elevation": 20},
                       pipeline="mesh", near=(0.0, 0.0, 0.0, 1e6), max_length=0.0)
    assert not r.ids.any()


def test_box_kept_shows_only_streamlines_with_points_inside():
    t = helices()
    lo, hi = np.array([-20.0, -20.0, -20.0]), np.array([10.0, 10.0, 40.0])
    inside = [bool(np.all((s >= lo) & (s <= hi), axis=1).any()) for s in t]
    spec = ",".join(str(v) for v in [*lo, *hi]) + ":outside"
    for pipeline in ["compute", "mesh"]:
        r = fiblets.render(t, size=(240, 180), camera={"azimuth": 30, "elevation": 20},
                           pipeline=pipeline, cut_box=spec)
        drawn = set(np.unique(r.ids)) - {0}
        assert drawn, pipeline
        assert all(inside[i - 1] for i in drawn), pipeline


def test_colormap_colours_each_streamline_by_its_value():
    t = helices()
    values = np.linspace(0.0, 1.0, t.n_streamlines, dtype=np.float32)
    r = fiblets.render(t, size=(240, 180), camera={"azimuth": 30, "elevation": 20},
                       shading="colormap", color_by=values, colormap="grey", range=(0, 1),
                       pipeline="compute")
    ids = r.ids
    grey = r.rgba[..., 0].astype(int)
    fib = ids > 0
    want = np.round(values[ids[fib] - 1] * 255).astype(int)
    assert np.abs(grey[fib] - want).max() <= 1
    e = fiblets.render(t, size=(240, 180), camera={"azimuth": 30, "elevation": 20},
                       shading="endpoints", pipeline="compute")
    assert (e.rgba != r.rgba).any()
    with pytest.raises(ValueError):
        fiblets.render(t, size=(64, 48), clip="w>3")
    with pytest.raises(ValueError):
        fiblets.render(t, size=(64, 48), pipeline="lines", min_length=3.0)
