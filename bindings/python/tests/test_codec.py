"""The codec from Python: the encoder's report equals the CLI's report for the same input and
settings, decode gives back the points within that error, compare agrees with
`fiblet compare`, bad parameters raise ValueError."""

import json

import numpy as np
import pytest

import fiblets
from conftest import PEERS

REPORT_KEYS = ["fibers", "points", "blocks", "bytes", "bytes_per_point", "mean_error_um",
               "p99_error_um", "max_error_um", "worst_streamline", "clamped_codes",
               "flagged_streamlines", "mode", "points_per_fiblet"]


@pytest.mark.parametrize("src,mode,n", [("mrtrix_sdstream_40.tck", "best", 60),
                                        ("dipy_det_40.trk", "paper", 60),
                                        ("dipy_det_40.trk", "best", 124)])
def test_encode_report_equals_the_cli(tmp_path, run_cli, src, mode, n):
    t = fiblets.load(PEERS / src)
    data, report = fiblets.encode(t.points, t.offsets, mode=mode, points_per_fiblet=n)
    out = tmp_path / "c.fiblet"
    run_cli("convert", PEERS / src, out, "--mode", mode, "--points-per-fiblet", n,
            "--report", tmp_path / "r.json", "--quiet")
    cli = json.loads((tmp_path / "r.json").read_text())
    for k in REPORT_KEYS:
        assert report[k] == pytest.approx(cli[k], rel=1e-12, abs=1e-12), k
    # the decoded error is the report's
    back = fiblets.decode(data)
    c = fiblets.compare(t, back)
    assert c["mean_um"] == pytest.approx(report["mean_error_um"], rel=1e-3, abs=1e-3)
    assert c["max_um"] == pytest.approx(report["max_error_um"], rel=1e-3, abs=1e-3)
    # and equals what the CLI's own file decodes to
    cli_back = fiblets.load(out)
    np.testing.assert_array_equal(cli_back.points, back.points)
    np.testing.assert_array_equal(cli_back.offsets, back.offsets)


def test_compare_agrees_with_the_cli(tmp_path, run_cli):
    src = PEERS / "mrtrix_sdstream_40.tck"
    out = tmp_path / "c.fiblet"
    run_cli("convert", src, out, "--quiet")
    cli = json.loads(run_cli("compare", src, out, "--json").stdout)
    c = fiblets.compare(src, out)
    assert c["streamlines"] == cli["streamlines"] and c["points"] == cli["points"]
    assert c["mean_um"] == pytest.approx(cli["mean_um"], rel=1e-9)
    assert c["max_um"] == pytest.approx(cli["max_um"], rel=1e-9)
    assert c["worst_streamline"] == cli["worst_streamline"]
    # the CLI's p99 is a histogram's, within 0.1 % above the exact one
    assert c["p99_um"] <= cli["p99_um"] <= c["p99_um"] * 1.001 + 1e-9


def test_decode_an_archive_and_resample():
    t = fiblets.load(PEERS / "mrtrix_ifod2_40.tck")  # iFOD2: the step is not constant
    with pytest.raises(ValueError, match="streamline"):
        fiblets.encode(t.points, t.offsets)
    data, report = fiblets.encode(t, resample=0.5, zstd_level=3)
    assert data[:4] == b"\x28\xb5\x2f\xfd"  # zstd magic
    back = fiblets.decode(data)
    assert back.n_streamlines == t.n_streamlines
    assert report["points"] == back.n_points


def test_compare_needs_one_topology():
    a = fiblets.Tractogram(np.zeros((5, 3)), [0, 2, 5])
    b = fiblets.Tractogram(np.ones((5, 3)), [0, 3, 5])
    with pytest.raises(ValueError, match="streamline 0"):
        fiblets.compare(a, b)
    c = fiblets.compare(a, fiblets.Tractogram(np.ones((5, 3)), [0, 2, 5]))
    assert c["max_um"] == pytest.approx(np.sqrt(3) * 1000)


@pytest.mark.parametrize("kw,match", [({"mode": "fast"}, "mode"),
                                      ({"points_per_fiblet": 61}, "points per fiblet"),
                                      ({"irregular": "maybe"}, "irregular")])
def test_bad_parameters_raise_value_error(kw, match):
    t = fiblets.load(PEERS / "mrtrix_sdstream_40.tck")
    with pytest.raises(ValueError, match=match):
        fiblets.encode(t.points, t.offsets, **kw)


def test_bad_arrays_raise_value_error():
    with pytest.raises(ValueError, match="offsets"):
        fiblets.encode(np.zeros((10, 3), np.float32), np.array([0, 11], np.uint64))
    with pytest.raises(ValueError):
        fiblets.encode(np.zeros((10, 3), np.float32), np.array([0, 4, 2, 10], np.uint64))
