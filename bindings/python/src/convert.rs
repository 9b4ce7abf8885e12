//! Tractograms between Rust and Python: a [`Tractogram`] becomes a dict of numpy arrays
//! (`points` (N, 3) float32 RAS+ mm, `offsets` uint64, `point_data` / `streamline_data` /
//! `groups` dicts, `group_data` {group: {name: values}} (TRX `dpg`), `header` a list of (key, value), `spatial` the reference grid or `None`),
//! and `load` / `save` read and write files with the GIL released.
//!
//! The points reach numpy without a copy: the reader's `Vec<[f32; 3]>` is reinterpreted as a
//! `Vec<f32>` of the same allocation and handed to numpy, which frees it with the array.

use std::path::{Path, PathBuf};

use fiblet_format::fiblet_file::{write_fiblet_at_level, FibletMeta, SpatialHeaderJson};
use fiblet_format::{DataArray, Format, SpatialHeader, Tractogram, WriteOptions};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArrayDyn};
use numpy::{PyUntypedArrayMethods, ToPyArray};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::codec::{self, CodecOptions};
use crate::errors::{codec_error, format_error, value_error};

/// `Vec<[f32; 3]>` as an (N, 3) float32 array, reusing the allocation.
pub fn points_array(py: Python<'_>, points: Vec<[f32; 3]>) -> PyResult<Bound<'_, PyAny>> {
    let n = points.len();
    let flat: Vec<f32> = match bytemuck::allocation::try_cast_vec(points) {
        Ok(v) => v,
        // not reachable for [f32; 3] → f32 (same alignment, size a multiple), kept safe anyway
        Err((_, points)) => points.iter().flatten().copied().collect(),
    };
    Ok(PyArray1::from_vec(py, flat).reshape([n, 3])?.into_any())
}

fn data_array<'py>(py: Python<'py>, a: DataArray, rows: usize) -> PyResult<Bound<'py, PyAny>> {
    let columns = a.columns.max(1);
    Ok(PyArray1::from_vec(py, a.data)
        .reshape([rows, columns])?
        .into_any())
}

/// The spatial header as a dict: `affine` (4, 4) float64 voxel → RAS+ mm, `dimensions`,
/// `voxel_sizes`, `voxel_order`.
pub fn spatial_dict<'py>(py: Python<'py>, s: &SpatialHeader) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let flat: Vec<f64> = s.vox_to_ras.iter().flatten().copied().collect();
    d.set_item("affine", PyArray1::from_vec(py, flat).reshape([4, 4])?)?;
    d.set_item("dimensions", s.dimensions.to_vec().to_pyarray(py))?;
    d.set_item("voxel_sizes", s.voxel_sizes.to_vec().to_pyarray(py))?;
    d.set_item("voxel_order", &s.voxel_order)?;
    Ok(d)
}

fn spatial_from(d: &Bound<'_, PyDict>) -> PyResult<SpatialHeader> {
    let get = |k: &str| {
        d.get_item(k)?
            .ok_or_else(|| value_error(format!("spatial header without `{k}`")))
    };
    let aff: PyReadonlyArray2<f64> = get("affine")?.extract()?;
    if aff.shape() != [4, 4] {
        return Err(value_error(format!(
            "spatial `affine` has shape {:?}, expected (4, 4)",
            aff.shape()
        )));
    }
    let a = aff.as_array();
    let mut vox_to_ras = [[0f64; 4]; 4];
    for (r, row) in vox_to_ras.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = a[[r, c]];
        }
    }
    let dims: Vec<u32> = get("dimensions")?.extract()?;
    let dimensions: [u32; 3] = dims
        .try_into()
        .map_err(|_| value_error("spatial `dimensions` needs 3 values"))?;
    let mut s = SpatialHeader::from_affine(vox_to_ras, dimensions);
    if let Some(v) = d.get_item("voxel_sizes")? {
        let v: Vec<f32> = v.extract()?;
        s.voxel_sizes = v
            .try_into()
            .map_err(|_| value_error("spatial `voxel_sizes` needs 3 values"))?;
    }
    if let Some(o) = d.get_item("voxel_order")? {
        s.voxel_order = o.extract()?;
    }
    Ok(s)
}

/// A tractogram as the dict `fiblets.Tractogram` wraps.
pub fn to_py<'py>(
    py: Python<'py>,
    t: Tractogram,
    format: Option<Format>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let n_points = t.points.len();
    let n_streamlines = t.n_streamlines();
    d.set_item("points", points_array(py, t.points)?)?;
    d.set_item("offsets", PyArray1::from_vec(py, t.offsets))?;
    let pd = PyDict::new(py);
    for a in t.point_data {
        let name = a.name.clone();
        pd.set_item(name, data_array(py, a, n_points)?)?;
    }
    d.set_item("point_data", pd)?;
    let sd = PyDict::new(py);
    for a in t.streamline_data {
        let name = a.name.clone();
        sd.set_item(name, data_array(py, a, n_streamlines)?)?;
    }
    d.set_item("streamline_data", sd)?;
    let groups = PyDict::new(py);
    for (name, idx) in t.groups {
        groups.set_item(name, PyArray1::from_vec(py, idx))?;
    }
    d.set_item("groups", groups)?;
    let gd = PyDict::new(py);
    for (group, a) in t.group_data {
        let g = match gd.get_item(&group)? {
            Some(g) => g.downcast_into::<PyDict>()?,
            None => {
                let g = PyDict::new(py);
                gd.set_item(&group, &g)?;
                g
            }
        };
        g.set_item(a.name, PyArray1::from_vec(py, a.data))?;
    }
    d.set_item("group_data", gd)?;
    d.set_item("header", PyList::new(py, t.header)?)?;
    match &t.spatial {
        Some(s) => d.set_item("spatial", spatial_dict(py, s)?)?,
        None => d.set_item("spatial", py.None())?,
    }
    d.set_item("format", format.map(|f| f.name()))?;
    Ok(d)
}

fn arrays(d: &Bound<'_, PyAny>, rows: usize, what: &str) -> PyResult<Vec<DataArray>> {
    let mut out = Vec::new();
    let d = d.downcast::<PyDict>()?;
    for (k, v) in d.iter() {
        let name: String = k.extract()?;
        let a: PyReadonlyArrayDyn<f32> = v.extract()?;
        let columns = match a.shape() {
            [r] if *r == rows => 1,
            [r, c] if *r == rows && *c > 0 => *c,
            shape => {
                return Err(value_error(format!(
                    "{what} `{name}` has shape {shape:?}, expected ({rows},) or ({rows}, columns)"
                )))
            }
        };
        let data = a.as_slice().map(<[f32]>::to_vec).unwrap_or_else(|_| {
            // not contiguous: copy in logical order
            a.as_array().iter().copied().collect()
        });
        out.push(DataArray {
            name,
            columns,
            data,
        });
    }
    Ok(out)
}

/// Points (N, 3) float32 as a slice of [f32; 3] (no copy); refuses other shapes.
pub fn points_slice<'a>(points: &'a PyReadonlyArray2<'_, f32>) -> PyResult<&'a [[f32; 3]]> {
    if points.shape()[1] != 3 {
        return Err(value_error(format!(
            "points have shape {:?}, expected (N, 3)",
            points.shape()
        )));
    }
    let flat = points
        .as_slice()
        .map_err(|_| value_error("points must be C-contiguous float32 (np.ascontiguousarray)"))?;
    Ok(bytemuck::cast_slice(flat))
}

/// The dict of [`to_py`] back to a [`Tractogram`] (arrays copied once).
pub fn from_py(d: &Bound<'_, PyDict>) -> PyResult<Tractogram> {
    let get = |k: &str| {
        d.get_item(k)?
            .ok_or_else(|| value_error(format!("tractogram without `{k}`")))
    };
    let points: PyReadonlyArray2<f32> = get("points")?.extract()?;
    let offsets: PyReadonlyArray1<u64> = get("offsets")?.extract()?;
    let mut t = Tractogram::new();
    t.points = points_slice(&points)?.to_vec();
    t.offsets = offsets.as_array().to_vec();
    let n_points = t.points.len();
    let n_streamlines = t.n_streamlines();
    if let Some(pd) = d.get_item("point_data")? {
        t.point_data = arrays(&pd, n_points, "point data")?;
    }
    if let Some(sd) = d.get_item("streamline_data")? {
        t.streamline_data = arrays(&sd, n_streamlines, "streamline data")?;
    }
    if let Some(g) = d.get_item("groups")? {
        for (k, v) in g.downcast::<PyDict>()?.iter() {
            let idx: PyReadonlyArray1<u32> = v.extract()?;
            t.groups.push((k.extract()?, idx.as_array().to_vec()));
        }
    }
    if let Some(gd) = d.get_item("group_data")? {
        for (group, arrays) in gd.downcast::<PyDict>()?.iter() {
            let group: String = group.extract()?;
            for (name, v) in arrays.downcast::<PyDict>()?.iter() {
                let a: PyReadonlyArrayDyn<f32> = v.extract()?;
                let data: Vec<f32> = a.as_array().iter().copied().collect();
                let name: String = name.extract()?;
                t.group_data.push((
                    group.clone(),
                    DataArray {
                        name,
                        columns: data.len(),
                        data,
                    },
                ));
            }
        }
    }
    if let Some(h) = d.get_item("header")? {
        t.header = h.extract()?;
    }
    if let Some(s) = d.get_item("spatial")? {
        if !s.is_none() {
            t.spatial = Some(spatial_from(s.downcast::<PyDict>()?)?);
        }
    }
    t.check()
        .map_err(|e| value_error(format!("invalid tractogram: {e}")))?;
    Ok(t)
}

/// Reads a tractogram (any format by extension, `.fiblet` and `.fiblet.zst` decoded) with the
/// GIL released; `reference` (a `.nii`/`.nii.gz`, `.trk` or `.trx`) supplies the spatial header
/// of a file that has none. Returns the dict of [`to_py`] plus `warnings` (a list of str) and,
/// for a `.fiblet`, `fiblet` (the codec header and the encoder's report).
#[pyfunction]
#[pyo3(signature = (path, reference=None))]
pub fn load(py: Python<'_>, path: PathBuf, reference: Option<PathBuf>) -> PyResult<PyObject> {
    let format = Format::from_path(&path);
    let read = py.allow_threads(|| {
        // a .fiblet (.zst: unpacked once) is opened here to keep its codec header and report
        let (mut t, warnings, info) = match format {
            Some(Format::Fiblet) => {
                let f = fiblet_format::fiblet_file::FibletFile::open(&path)?;
                let info = (f.header.clone(), f.report.clone());
                (f.to_tractogram()?, Vec::new(), Some(info))
            }
            _ => {
                let (t, w) = fiblet_format::read_with_warnings(&path)?;
                (t, w, None)
            }
        };
        if t.spatial.is_none() {
            if let Some(r) = &reference {
                t.spatial = Some(fiblet_format::read_reference(r)?);
            }
        }
        Ok((t, warnings, info))
    });
    let (t, warnings, info) = read.map_err(format_error)?;
    let d = to_py(py, t, format)?;
    let w: Vec<String> = warnings.iter().map(|w| w.to_string()).collect();
    d.set_item("warnings", w)?;
    if let Some((header, report)) = info {
        d.set_item("fiblet", codec::fiblet_info(py, &header, &report)?)?;
    }
    Ok(d.into_any().unbind())
}

/// Writes a tractogram dict to `path` (format by extension: tck, trk, vtk, trx, or `.fiblet` /
/// `.fiblet.zst` through the encoder with `codec` options). Returns the warnings (what the
/// target cannot hold) and, for a `.fiblet`, the encoder's report (else `None`).
#[pyfunction]
#[pyo3(signature = (path, tractogram, reference=None, vtk_ascii=false, mode="best",
    points_per_fiblet=60, beam=None, irregular="refuse", zstd_level=None))]
#[allow(clippy::too_many_arguments)]
pub fn save(
    py: Python<'_>,
    path: PathBuf,
    tractogram: &Bound<'_, PyDict>,
    reference: Option<PathBuf>,
    vtk_ascii: bool,
    mode: &str,
    points_per_fiblet: u16,
    beam: Option<u16>,
    irregular: &str,
    zstd_level: Option<i32>,
) -> PyResult<(Vec<String>, PyObject)> {
    let mut t = from_py(tractogram)?;
    let format = Format::from_path(&path).ok_or_else(|| {
        value_error(format!(
            "{}: unknown extension; expected .tck, .trk, .vtk, .trx, .fiblet or .fiblet.zst",
            path.display()
        ))
    })?;
    if format == Format::Fiblet {
        let opts = CodecOptions::parse(mode, points_per_fiblet, beam, irregular)?;
        let out = py.allow_threads(|| {
            if let (None, Some(r)) = (&t.spatial, &reference) {
                t.spatial = Some(fiblet_format::read_reference(r).map_err(format_error)?);
            }
            write_fiblet(&path, &mut t, &opts, zstd_level)
        })?;
        let (warnings, report) = out;
        let r = codec::report_dict(py, &report, &opts)?;
        return Ok((warnings, r.into_any().unbind()));
    }
    let warnings = py
        .allow_threads(|| {
            let reference = reference
                .as_deref()
                .map(fiblet_format::read_reference)
                .transpose()?;
            let opts = WriteOptions {
                reference,
                vtk_ascii,
            };
            fiblet_format::write(&path, &t, &opts)
        })
        .map_err(format_error)?;
    Ok((warnings.iter().map(|w| w.to_string()).collect(), py.None()))
}

fn write_fiblet(
    path: &Path,
    t: &mut Tractogram,
    opts: &CodecOptions,
    zstd_level: Option<i32>,
) -> PyResult<(Vec<String>, fiblet_codec::EncodeReport)> {
    let mut warnings = Vec::new();
    let enc = fiblet_codec::encode(&t.points, &t.offsets, &opts.params)
        .map_err(|e| codec_error(path, e))?;
    if enc.header.point_count != t.points.len() as u64 && !t.point_data.is_empty() {
        warnings.push(format!(
            "{}: the encoder kept {} of {} points; per-point data dropped",
            path.display(),
            enc.header.point_count,
            t.points.len()
        ));
        t.point_data.clear();
    }
    let meta = FibletMeta {
        source_format: "python".to_string(),
        spatial: t.spatial.as_ref().map(SpatialHeaderJson::from),
        header: t.header.clone(),
        groups: t.groups.clone(),
    };
    write_fiblet_at_level(
        path,
        &enc,
        meta,
        &t.point_data,
        &t.streamline_data,
        zstd_level,
    )
    .map_err(format_error)?;
    Ok((warnings, enc.report))
}
