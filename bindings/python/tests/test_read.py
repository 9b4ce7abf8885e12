"""Every format read by fiblets equals what an independent reader loads from files written by
other tools: nibabel (.tck, .trk), trx-python (.trx), VTK's vtkPolyDataReader (.vtk, from the
dumps in tests/data/*/expected made by tests/crosscheck/dump_expected.py), within 1e-4 mm."""

import json
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest

import fiblets
from conftest import DATA, FFT_FIXTURE, PEERS, TOL_MM, assert_same_streamlines



def nibabel_refuses(p: Path) -> bool:
    exp = p.parent / "expected" / (p.name + ".json")
    return exp.exists() and "error" in json.loads(exp.read_text())


# nibabel refuses three of its own fixtures on purpose (no magic number, no END): those are
# error cases (test_errors.py), not comparisons
TCK_TRK = sorted(p for d in ("nibabel", "dipy", "peers") for p in (DATA / d).glob("*.t[cr]k")
                 if not nibabel_refuses(p))
assert len(TCK_TRK) >= 19


@pytest.mark.parametrize("path", TCK_TRK, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_tck_trk_equal_nibabel(path):
    ref = nib.streamlines.load(str(path))
    t = fiblets.load(path)
    assert t.points.dtype == np.float32 and t.points.shape[1] == 3
    assert t.offsets.dtype == np.uint64
    assert_same_streamlines(t.points, t.offsets, list(ref.streamlines))
    tg = ref.tractogram
    assert set(t.point_data) == set(tg.data_per_point)
    for k, v in tg.data_per_point.items():
        exp = np.concatenate(list(v)) if len(v) else np.zeros((0, 1))
        np.testing.assert_allclose(t.point_data[k], exp, atol=1e-6)
    assert set(t.streamline_data) == set(tg.data_per_streamline)
    for k, v in tg.data_per_streamline.items():
        np.testing.assert_allclose(t.streamline_data[k], np.asarray(v), atol=1e-6)
    if path.suffix == ".trk":
        from nibabel.streamlines import Field

        np.testing.assert_allclose(t.affine, ref.header[Field.VOXEL_TO_RASMM], atol=1e-6)
        assert list(t.spatial["dimensions"]) == list(ref.header[Field.DIMENSIONS])


def test_points_are_not_copied():
    t = fiblets.load(PEERS / "dipy_det_40.tck")
    # the (N, 3) array is a view of the flat buffer the reader filled, owned by numpy
    assert t.points.flags["C_CONTIGUOUS"]
    assert t.points.base is not None and t.points.base.base is not None
    assert not t.points.flags["OWNDATA"]


@pytest.mark.parametrize("name", ["dipy_det_40.trx"])
def test_trx_equal_trx_python(name):
    import trx.trx_file_memmap as tmm

    ref = tmm.load(str(PEERS / name))
    t = fiblets.load(PEERS / name)
    assert_same_streamlines(t.points, t.offsets, list(ref.streamlines))
    for k, v in ref.data_per_vertex.items():
        np.testing.assert_allclose(t.point_data[k].ravel(), np.asarray(v._data).ravel(),
                                   atol=1e-6)
    for k, v in ref.data_per_streamline.items():
        np.testing.assert_allclose(t.streamline_data[k].ravel(), np.asarray(v).ravel(),
                                   atol=1e-6)
    for k, v in ref.groups.items():
        np.testing.assert_array_equal(t.groups[k], np.asarray(v))
    np.testing.assert_allclose(t.affine, ref.header["VOXEL_TO_RASMM"], atol=1e-6)
    ref.close()


VTK = sorted((PEERS).glob("*.vtk"))


@pytest.mark.parametrize("path", VTK, ids=lambda p: p.name)
def test_vtk_equal_vtk_reader(path):
    meta = json.loads((path.parent / "expected" / (path.name + ".json")).read_text())
    flat = np.fromfile(path.parent / "expected" / (path.name + ".f32"), dtype="<f4")
    n = meta["n_points"]
    t = fiblets.load(path)
    np.testing.assert_array_equal(t.offsets, np.asarray(meta["offsets"], dtype=np.uint64))
    np.testing.assert_allclose(t.points, flat[: 3 * n].reshape(n, 3), atol=TOL_MM)
    at = 3 * n
    for a in meta["point_data"]:
        c = a["columns"]
        np.testing.assert_allclose(t.point_data[a["name"]].reshape(n, c),
                                   flat[at: at + n * c].reshape(n, c), atol=1e-6)
        at += n * c


def test_fft_reads_like_the_cli(tmp_path, run_cli):
    run_cli("convert", FFT_FIXTURE, tmp_path / "f.tck")
    ref = nib.streamlines.load(str(tmp_path / "f.tck"))
    t = fiblets.load(FFT_FIXTURE)
    assert t.n_streamlines > 0
    assert_same_streamlines(t.points, t.offsets, list(ref.streamlines))


@pytest.mark.parametrize("suffix", [".fiblet", ".fiblet.zst"])
def test_fiblet_reads_like_the_cli(tmp_path, run_cli, suffix):
    src = PEERS / "mrtrix_sdstream_40.tck"
    f = tmp_path / ("c" + suffix)
    run_cli("convert", src, f, "--quiet")
    run_cli("convert", f, tmp_path / "back.tck")
    ref = nib.streamlines.load(str(tmp_path / "back.tck"))
    t = fiblets.load(f)
    assert t.format == "fiblet"
    assert_same_streamlines(t.points, t.offsets, list(ref.streamlines))
    assert t.fiblet["mode"] == "best" and t.fiblet["points_per_fiblet"] == 60
    # decoded within the stored report's max error of the original
    c = fiblets.compare(src, t)
    assert c["max_um"] <= t.fiblet["report"]["max_error_um"] + 0.01


def test_reference_gives_a_tck_its_grid():
    t = fiblets.load(PEERS / "dipy_det_40.tck", reference=PEERS / "mask.nii.gz")
    img = nib.load(str(PEERS / "mask.nii.gz"))
    np.testing.assert_allclose(t.affine, img.affine, atol=1e-6)
    assert list(t.spatial["dimensions"]) == list(img.shape[:3])
    t2 = fiblets.load(PEERS / "dipy_det_40.tck", reference=img)
    np.testing.assert_allclose(t2.affine, img.affine, atol=1e-6)


@pytest.mark.parametrize("src", ["dipy_det_40.trk", "dipy_det_40.trx", "dipy_det_40.vtk"])
def test_chunks_add_up_to_the_whole_file(tmp_path, run_cli, src):
    path = PEERS / src
    whole = fiblets.load(path)
    paths = [path]
    if src.endswith(".trk"):
        f = tmp_path / "c.fiblet"
        run_cli("convert", path, f, "--quiet")
        paths.append(f)
    for p in paths:
        whole = fiblets.load(p)
        f = fiblets.open(p)
        assert f.meta["format"] == whole.format
        chunks = list(f.chunks(points=500))
        assert len(chunks) > 1
        longest = int(np.diff(whole.offsets.astype(np.int64)).max())
        for c in chunks:
            assert c.n_streamlines >= 1
            assert c.n_points < 500 + longest
            assert c.offsets[0] == 0 and c.offsets[-1] == c.n_points
        np.testing.assert_array_equal(np.concatenate([c.points for c in chunks]), whole.points)
        lengths = np.concatenate([np.diff(c.offsets) for c in chunks])
        np.testing.assert_array_equal(lengths, np.diff(whole.offsets))
        for k, v in whole.point_data.items():
            np.testing.assert_array_equal(np.concatenate([c.point_data[k] for c in chunks]), v)
        for k, v in whole.streamline_data.items():
            np.testing.assert_array_equal(
                np.concatenate([c.streamline_data[k] for c in chunks]), v)
