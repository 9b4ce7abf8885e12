"""Dump what the reference readers load from each fixture, for the Rust fixture tests.

Usage: python dump_expected.py FILE... (writes DIR/expected/NAME.json and NAME.f32 next to
each FILE). Readers: nibabel (.tck/.trk), VTK's vtkPolyDataReader (.vtk), trx-python (.trx).
NAME.f32 is little-endian float32: the points (RAS+ mm, xyz per point), then each listed
point_data array, then each streamline_data array, row-major.
"""
import json
import sys
from pathlib import Path

import numpy as np


def load_nibabel(p):
    import nibabel as nib
    t = nib.streamlines.load(str(p))
    sl = list(t.streamlines)
    dpp = {k: np.concatenate(list(v)) if len(v) else np.zeros((0, 1))
           for k, v in t.tractogram.data_per_point.items()}
    dps = {k: np.asarray(v) for k, v in t.tractogram.data_per_streamline.items()}
    return "nibabel " + nib.__version__, sl, dpp, dps


def load_vtk(p):
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy
    r = vtk.vtkPolyDataReader()
    r.SetFileName(str(p))
    r.Update()
    pd = r.GetOutput()
    pts = vtk_to_numpy(pd.GetPoints().GetData()).astype(np.float32)
    lines = pd.GetLines()
    offs = vtk_to_numpy(lines.GetOffsetsArray())
    conn = vtk_to_numpy(lines.GetConnectivityArray())
    sl = [pts[conn[offs[i]:offs[i + 1]]] for i in range(len(offs) - 1)]
    def arrays(data, n):
        out = {}
        for i in range(data.GetNumberOfArrays()):
            a = data.GetArray(i)
            if a is None:
                continue
            v = vtk_to_numpy(a).reshape(n, -1)
            out[a.GetName()] = v
        return out
    dpp = arrays(pd.GetPointData(), pd.GetNumberOfPoints())
    # reorder point data like the streamlines (connectivity order)
    dpp = {k: v[conn] for k, v in dpp.items()}
    dps = arrays(pd.GetCellData(), pd.GetNumberOfCells())
    return "vtk " + vtk.VTK_VERSION, sl, dpp, dps


def load_trx(p):
    import trx.trx_file_memmap as tmm
    t = tmm.load(str(p))
    sl = list(t.streamlines)
    dpp = {k: np.asarray(v._data).reshape(len(v._data), -1) for k, v in t.data_per_vertex.items()}
    dps = {k: np.asarray(v).reshape(len(sl), -1) for k, v in t.data_per_streamline.items()}
    return "trx-python 0.6", sl, dpp, dps


def dump(p):
    p = Path(p)
    outdir = p.parent / "expected"
    outdir.mkdir(exist_ok=True)
    loader = {".tck": load_nibabel, ".trk": load_nibabel, ".vtk": load_vtk, ".trx": load_trx}[p.suffix]
    meta = {"file": p.name}
    try:
        reader, sl, dpp, dps = loader(p)
    except Exception as e:  # malformed on purpose: record that the reader refuses it
        meta["error"] = f"{type(e).__name__}: {e}"
        (outdir / (p.name + ".json")).write_text(json.dumps(meta, indent=1) + "\n")
        return
    lens = [len(s) for s in sl]
    meta.update(reader=reader, n_streamlines=len(sl), n_points=int(sum(lens)),
                offsets=[0] + np.cumsum(lens).tolist(),
                point_data=[{"name": k, "columns": int(v.shape[1])} for k, v in dpp.items()],
                streamline_data=[{"name": k, "columns": int(v.shape[1])} for k, v in dps.items()])
    parts = [np.concatenate(sl).astype("<f4").ravel() if sl else np.zeros(0, "<f4")]
    parts += [np.asarray(v, dtype="<f4").ravel() for v in dpp.values()]
    parts += [np.asarray(v, dtype="<f4").ravel() for v in dps.values()]
    np.concatenate(parts).astype("<f4").tofile(outdir / (p.name + ".f32"))
    (outdir / (p.name + ".json")).write_text(json.dumps(meta, indent=1) + "\n")


if __name__ == "__main__":
    for f in sys.argv[1:]:
        dump(f)
