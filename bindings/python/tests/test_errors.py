"""Errors are Python exceptions whose message names the file and the byte or streamline:
ValueError for bad input, OSError (FileNotFoundError, ...) for the operating system's
failures; no malformed file crashes the interpreter."""

import errno
import random

import numpy as np
import pytest

import fiblets
from conftest import DATA, PEERS


def test_missing_file_is_file_not_found(tmp_path):
    p = tmp_path / "nope.tck"
    with pytest.raises(FileNotFoundError) as e:
        fiblets.load(p)
    assert e.value.errno == errno.ENOENT
    assert str(p) in str(e.value)


def test_unwritable_target_is_os_error(tmp_path):
    t = fiblets.load(PEERS / "dipy_det_40.tck")
    with pytest.raises(OSError) as e:
        t.save(tmp_path / "no" / "such" / "dir" / "o.tck")
    assert "o.tck" in str(e.value)


def test_bad_trk_header_size_names_file_and_byte(tmp_path):
    b = bytearray((DATA / "nibabel" / "standard.trk").read_bytes())
    b[996:1000] = (5).to_bytes(4, "little")  # hdr_size must be 1000
    p = tmp_path / "bad.trk"
    p.write_bytes(bytes(b))
    with pytest.raises(ValueError) as e:
        fiblets.load(p)
    msg = str(e.value)
    assert "bad.trk" in msg and "byte" in msg


def test_nibabels_malformed_tck_is_value_error():
    p = DATA / "nibabel" / "no_magic_number.tck"
    with pytest.raises(ValueError) as e:
        fiblets.load(p)
    assert "no_magic_number.tck" in str(e.value)


def test_corrupt_fiblet_names_the_file(tmp_path):
    t = fiblets.load(PEERS / "mrtrix_sdstream_40.tck")
    data, _ = fiblets.encode(t.points, t.offsets)
    b = bytearray(data)
    b[len(b) // 2] ^= 0xFF
    p = tmp_path / "bad.fiblet"
    p.write_bytes(bytes(b))
    with pytest.raises(ValueError, match="bad.fiblet"):
        fiblets.load(p)
    with pytest.raises(ValueError):
        fiblets.decode(bytes(b))
    with pytest.raises(ValueError):
        fiblets.decode(b"not a fiblet at all")


def test_trk_without_a_grid_is_value_error(tmp_path):
    t = fiblets.load(PEERS / "dipy_det_40.tck")
    with pytest.raises(ValueError, match="o.trk"):
        t.save(tmp_path / "o.trk")


def test_unknown_extension_is_value_error(tmp_path):
    (tmp_path / "x.xyz").write_bytes(b"")
    with pytest.raises(ValueError, match="extension"):
        fiblets.load(tmp_path / "x.xyz")


def test_invalid_tractogram_is_value_error(tmp_path):
    t = fiblets.Tractogram(np.zeros((4, 3)), [0, 2, 3])
    with pytest.raises(ValueError, match="last offset"):
        t.save(tmp_path / "o.tck")


FIXTURES = [PEERS / n for n in ("dipy_det_40.trk", "dipy_det_40.tck", "dipy_det_40.trx",
                                "vtk_v42_binary_40.vtk", "vtk_v51_ascii_40.vtk")]


@pytest.mark.parametrize("src", FIXTURES, ids=lambda p: p.name)
def test_damaged_files_raise_never_crash(tmp_path, src):
    rng = random.Random(src.name)
    data = src.read_bytes()
    p = tmp_path / ("d" + src.suffix)
    for i in range(40):
        b = bytearray(data)
        if i % 2:
            b = b[: rng.randrange(len(b))]
        else:
            for _ in range(8):
                b[rng.randrange(len(b))] = rng.randrange(256)
        p.write_bytes(bytes(b))
        try:
            t = fiblets.load(p)
        except ValueError as e:
            assert "d" + src.suffix in str(e)
        else:
            assert t.offsets[-1] == len(t.points)
