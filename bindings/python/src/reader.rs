//! `fiblets.open(path).chunks(points=…)`: a tractogram read in chunks of whole streamlines,
//! for files larger than memory (`.tck` / `.trk` read incrementally, `.fiblet` decoded chunk
//! by chunk from its map; other formats read whole, then handed out in chunks). Each chunk is
//! the dict of [`crate::convert::to_py`], with offsets from 0.

use std::path::PathBuf;

use fiblet_format::{DataArray, Tractogram, TractogramReader};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{spatial_dict, to_py};
use crate::errors::{format_error, value_error};

/// A tractogram opened for reading by chunks; `next_chunk(points)` returns the next chunk of
/// whole streamlines adding up to about `points` points (at least one streamline), or `None`.
#[pyclass(module = "fiblets._fiblets")]
pub struct Reader {
    path: PathBuf,
    inner: TractogramReader,
    /// Streamlines read from the file but not yet handed out.
    pending: Tractogram,
    done: bool,
}

#[pymethods]
impl Reader {
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Reader> {
        let p = path.clone();
        let inner = py
            .allow_threads(|| TractogramReader::open(&p))
            .map_err(format_error)?;
        let pending = empty_like(&inner);
        Ok(Reader {
            path,
            inner,
            pending,
            done: false,
        })
    }

    /// The file's format, spatial header (or None), header keys and the names and columns of
    /// its per-point and per-streamline data, before any chunk is read.
    fn meta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.inner.meta();
        let d = PyDict::new(py);
        d.set_item("path", self.path.to_string_lossy())?;
        d.set_item("format", m.format.name())?;
        match &m.spatial {
            Some(s) => d.set_item("spatial", spatial_dict(py, s)?)?,
            None => d.set_item("spatial", py.None())?,
        }
        d.set_item("header", m.header.clone())?;
        d.set_item("point_data", m.point_data.clone())?;
        d.set_item("streamline_data", m.streamline_data.clone())?;
        Ok(d)
    }

    /// (bytes read, bytes in the file).
    fn progress(&self) -> (u64, u64) {
        self.inner.progress()
    }

    /// The next chunk (a tractogram dict) of about `points` points, or None at the end.
    #[pyo3(signature = (points=fiblet_format::CHUNK_POINTS))]
    fn next_chunk<'py>(
        &mut self,
        py: Python<'py>,
        points: usize,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        if points == 0 {
            return Err(value_error("points must be at least 1"));
        }
        let chunk = py
            .allow_threads(|| self.take(points))
            .map_err(format_error)?;
        let Some(mut t) = chunk else {
            return Ok(None);
        };
        let m = self.inner.meta();
        t.spatial = m.spatial.clone();
        t.header = m.header.clone();
        let format = m.format;
        let d = to_py(py, t, Some(format))?;
        let w: Vec<String> = self
            .inner
            .warnings()
            .iter()
            .map(|w| w.to_string())
            .collect();
        d.set_item("warnings", w)?;
        Ok(Some(d))
    }
}

impl Reader {
    fn take(&mut self, points: usize) -> Result<Option<Tractogram>, fiblet_format::FormatError> {
        while !self.done && (self.pending.points.len() as u64) < points as u64 {
            match self.inner.next_chunk()? {
                // nothing pending: the chunk itself becomes the buffer (no copy)
                Some(c) if self.pending.offsets.len() <= 1 => self.pending = c,
                Some(c) => append(&mut self.pending, &c),
                None => self.done = true,
            }
        }
        let n = self.pending.n_streamlines();
        if n == 0 {
            return Ok(None);
        }
        let o = &self.pending.offsets;
        let mut b = 0;
        while b < n && o[b] < points as u64 {
            b += 1;
        }
        let b = b.max(1);
        if b == n {
            let empty = empty_like(&self.inner);
            return Ok(Some(std::mem::replace(&mut self.pending, empty)));
        }
        let head = slice(&self.pending, 0, b);
        self.pending = slice(&self.pending, b, n);
        Ok(Some(head))
    }
}

fn empty_like(r: &TractogramReader) -> Tractogram {
    let m = r.meta();
    let arrays = |v: &[(String, usize)]| {
        v.iter()
            .map(|(name, columns)| DataArray {
                name: name.clone(),
                columns: *columns,
                data: Vec::new(),
            })
            .collect()
    };
    let mut t = Tractogram::new();
    t.point_data = arrays(&m.point_data);
    t.streamline_data = arrays(&m.streamline_data);
    t
}

fn append(t: &mut Tractogram, c: &Tractogram) {
    let base = t.points.len() as u64;
    t.points.extend_from_slice(&c.points);
    t.offsets.extend(c.offsets.iter().skip(1).map(|o| o + base));
    for (a, b) in t.point_data.iter_mut().zip(&c.point_data) {
        a.data.extend_from_slice(&b.data);
    }
    for (a, b) in t.streamline_data.iter_mut().zip(&c.streamline_data) {
        a.data.extend_from_slice(&b.data);
    }
}

/// Streamlines `a..b` of `t` (data arrays only).
fn slice(t: &Tractogram, a: usize, b: usize) -> Tractogram {
    let p0 = t.offsets[a] as usize;
    let p1 = t.offsets[b] as usize;
    let mut s = Tractogram::new();
    s.points = t.points[p0..p1].to_vec();
    s.offsets = t.offsets[a..=b].iter().map(|o| o - p0 as u64).collect();
    s.point_data = t
        .point_data
        .iter()
        .map(|d| DataArray {
            name: d.name.clone(),
            columns: d.columns,
            data: d.data[p0 * d.columns..p1 * d.columns].to_vec(),
        })
        .collect();
    s.streamline_data = t
        .streamline_data
        .iter()
        .map(|d| DataArray {
            name: d.name.clone(),
            columns: d.columns,
            data: d.data[a * d.columns..b * d.columns].to_vec(),
        })
        .collect();
    s
}
