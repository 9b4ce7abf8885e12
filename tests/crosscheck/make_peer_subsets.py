"""Re-save small subsets of the peer tractograms (shared/peers/make_tractogram.sh output)
with the peer tools themselves, as committed fixtures under tests/data/peers/.

Usage: python make_peer_subsets.py PEER_DATA_DIR OUT_DIR [N]
Needs: dipy 1.12.1, nibabel 5.5.0, trx-python 0.6, vtk 9.3.1, fury<=1.0 and MRtrix3 on PATH.
"""
import subprocess
import sys
from pathlib import Path

import vtk
from dipy.io.stateful_tractogram import Space, StatefulTractogram
from dipy.io.streamline import load_tractogram, save_tractogram

src, out = Path(sys.argv[1]), Path(sys.argv[2])
n = int(sys.argv[3]) if len(sys.argv) > 3 else 40
out.mkdir(parents=True, exist_ok=True)
ref = str(src / "mask.nii.gz")

# DIPY: first n streamlines of its own tracking, saved by DIPY in each format.
sft = load_tractogram(str(src / "dipy_det.trk"), "same", bbox_valid_check=False)
sub = StatefulTractogram(sft.streamlines[:n], sft, Space.RASMM)
for ext in ("trk", "tck", "trx", "vtk"):
    save_tractogram(sub, str(out / f"dipy_det_{n}.{ext}"), bbox_valid_check=False)

# VTK itself: the same polydata as legacy 4.2 BINARY and 5.1 ASCII.
r = vtk.vtkPolyDataReader()
r.SetFileName(str(out / f"dipy_det_{n}.vtk"))
r.Update()
for name, version, binary in (("v42_binary", 42, True), ("v51_ascii", 51, False)):
    w = vtk.vtkPolyDataWriter()
    w.SetInputData(r.GetOutput())
    w.SetFileName(str(out / f"vtk_{name}_{n}.vtk"))
    if version == 42:
        w.SetFileVersion(42)
    if binary:
        w.SetFileTypeToBinary()
    else:
        w.SetFileTypeToASCII()
    w.Write()

# MRtrix: first n streamlines via tckedit, and its own ASCII VTK via tckconvert.
for stem in ("mrtrix_sdstream", "mrtrix_tensordet", "mrtrix_ifod2"):
    subprocess.run(["tckedit", "-quiet", "-force", "-number", str(n),
                    str(src / f"{stem}.tck"), str(out / f"{stem}_{n}.tck")], check=True)
subprocess.run(["tckconvert", "-quiet", "-force", str(out / f"mrtrix_sdstream_{n}.tck"),
                str(out / f"mrtrix_sdstream_{n}.vtk")], check=True)
