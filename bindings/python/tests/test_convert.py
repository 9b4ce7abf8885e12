"""nibabel and DIPY conversions: `to_nibabel` output saved by nibabel reads back equal,
`to_dipy` round trips through `dipy.io.streamline`, and the reverse constructors give the
same tractogram as reading the file."""

import warnings

import nibabel as nib
import numpy as np
import pytest

import fiblets
from conftest import PEERS, TOL_MM, assert_same_streamlines


@pytest.mark.parametrize("src,out", [("dipy_det_40.trk", "o.trk"), ("dipy_det_40.trk", "o.tck"),
                                     ("mrtrix_ifod2_40.tck", "o.tck")])
def test_to_nibabel_saved_by_nibabel_reads_back_equal(tmp_path, src, out):
    t = fiblets.load(PEERS / src)
    tg = t.to_nibabel()
    assert isinstance(tg, nib.streamlines.Tractogram)
    assert isinstance(tg.streamlines, nib.streamlines.ArraySequence)
    assert np.shares_memory(tg.streamlines._data, t.points)  # no copy
    path = tmp_path / out
    header = t.nibabel_header() if out.endswith(".trk") else None
    nib.streamlines.save(tg, str(path), header=header)
    back = nib.streamlines.load(str(path))
    assert_same_streamlines(t.points, t.offsets, list(back.streamlines))
    again = fiblets.load(path)
    assert_same_streamlines(again.points, again.offsets, list(back.streamlines))
    if out.endswith(".trk"):
        for k, v in t.point_data.items():
            np.testing.assert_allclose(np.concatenate(list(back.tractogram.data_per_point[k])),
                                       v, atol=1e-6)


def test_from_nibabel_equals_load():
    ref = nib.streamlines.load(str(PEERS / "dipy_det_40.trk"))
    t = fiblets.Tractogram.from_nibabel(ref)
    u = fiblets.load(PEERS / "dipy_det_40.trk")
    np.testing.assert_allclose(t.points, u.points, atol=TOL_MM)
    np.testing.assert_array_equal(t.offsets, u.offsets)
    np.testing.assert_allclose(t.affine, u.affine, atol=1e-6)
    for k in u.point_data:
        np.testing.assert_allclose(t.point_data[k], u.point_data[k], atol=1e-6)
    # a nibabel Tractogram in voxel space is moved to RAS+ mm
    vox = ref.tractogram.copy().apply_affine(np.linalg.inv(u.affine))
    vox.affine_to_rasmm = u.affine
    w = fiblets.Tractogram.from_nibabel(vox)
    np.testing.assert_allclose(w.points, u.points, atol=TOL_MM)


@pytest.mark.parametrize("out", ["o.trk", "o.tck", "o.trx"])
def test_to_dipy_round_trips_through_dipy_io(tmp_path, out):
    from dipy.io.stateful_tractogram import Space
    from dipy.io.streamline import load_tractogram, save_tractogram

    t = fiblets.load(PEERS / "dipy_det_40.trk")
    sft = t.to_dipy()
    assert sft.space == Space.RASMM
    path = tmp_path / out
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        save_tractogram(sft, str(path), bbox_valid_check=False)
        back = load_tractogram(str(path), str(PEERS / "mask.nii.gz") if out == "o.tck" else "same",
                               bbox_valid_check=False)
    back.to_rasmm()
    u = fiblets.Tractogram.from_dipy(back)
    assert_same_streamlines(u.points, u.offsets, list(sft.streamlines))
    np.testing.assert_allclose(u.affine, t.affine, atol=1e-5)
    # and fiblets reads what DIPY wrote
    v = fiblets.load(path, reference=PEERS / "mask.nii.gz")
    assert_same_streamlines(v.points, v.offsets, list(t))


def test_to_dipy_with_a_nifti_reference_and_back_in_voxel_space():
    from dipy.io.stateful_tractogram import Space

    t = fiblets.load(PEERS / "mrtrix_sdstream_40.tck")
    assert t.spatial is None
    with pytest.raises(ValueError, match="reference"):
        t.to_dipy()
    sft = t.to_dipy(str(PEERS / "mask.nii.gz"))
    sft.to_vox()
    sft.to_corner()
    assert sft.space == Space.VOX
    u = fiblets.Tractogram.from_dipy(sft)  # back to RAS+ mm, voxel centres
    np.testing.assert_allclose(u.points, t.points, atol=TOL_MM)
    assert sft.space == Space.VOX  # not modified


@pytest.mark.parametrize("ext", [".tck", ".trk", ".vtk", ".trx", ".fiblet", ".fiblet.zst"])
def test_save_every_format_reads_back(tmp_path, ext):
    t = fiblets.load(PEERS / "dipy_det_40.trk")
    path = tmp_path / ("o" + ext)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fiblets.FibletWarning)
        report = t.save(path)
    back = fiblets.load(path)
    assert np.array_equal(back.offsets, t.offsets)
    if ext.startswith(".fiblet"):
        assert report["max_error_um"] > 0
        c = fiblets.compare(t, back)
        assert c["max_um"] <= report["max_error_um"] + 0.01
    else:
        assert report is None
        np.testing.assert_allclose(back.points, t.points, atol=TOL_MM)
    if ext in (".trk", ".trx", ".fiblet"):
        np.testing.assert_allclose(back.affine, t.affine, atol=1e-6)


def test_save_warns_about_what_tck_cannot_hold(tmp_path):
    t = fiblets.load(PEERS / "dipy_det_40.trk")
    t.streamline_data["length"] = np.diff(t.offsets).astype(np.float32)[:, None]
    with pytest.warns(fiblets.FibletWarning):
        t.save(tmp_path / "o.tck")


def test_save_nibabel_and_dipy_objects_directly(tmp_path):
    ref = nib.streamlines.load(str(PEERS / "dipy_det_40.trk"))
    fiblets.save(tmp_path / "a.tck", ref)
    fiblets.save(tmp_path / "b.trk", fiblets.load(PEERS / "dipy_det_40.tck"),
                 reference=PEERS / "mask.nii.gz")
    a = fiblets.load(tmp_path / "a.tck")
    b = fiblets.load(tmp_path / "b.trk")
    assert_same_streamlines(a.points, a.offsets, list(ref.streamlines))
    assert_same_streamlines(b.points, b.offsets, list(ref.streamlines))


def test_save_fiblet_with_a_reference_keeps_the_grid(tmp_path):
    t = fiblets.load(PEERS / "mrtrix_sdstream_40.tck")
    assert t.spatial is None
    t.save(tmp_path / "o.fiblet", reference=PEERS / "mask.nii.gz")
    back = fiblets.load(tmp_path / "o.fiblet")
    np.testing.assert_allclose(back.affine, nib.load(str(PEERS / "mask.nii.gz")).affine,
                               atol=1e-6)


def test_trx_groups_and_group_data_round_trip(tmp_path):
    t = fiblets.load(PEERS / "dipy_det_40.trk")
    t.groups = {"left": np.arange(0, 20, dtype=np.uint32), "right": np.arange(20, 40)}
    t.group_data = {"left": {"colour": np.array([1, 0, 0], np.float32)}}
    t.save(tmp_path / "g.trx")
    back = fiblets.load(tmp_path / "g.trx")
    np.testing.assert_array_equal(back.groups["right"], np.arange(20, 40))
    np.testing.assert_array_equal(back.group_data["left"]["colour"], [1, 0, 0])
    import trx.trx_file_memmap as tmm

    ref = tmm.load(str(tmp_path / "g.trx"))  # and trx-python reads them
    np.testing.assert_array_equal(np.asarray(ref.groups["left"]), np.arange(20))
    np.testing.assert_array_equal(np.asarray(ref.data_per_group["left"]["colour"]).ravel(),
                                  [1, 0, 0])
    ref.close()
