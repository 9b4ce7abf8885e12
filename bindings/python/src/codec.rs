//! The codec from Python: `encode` (points + offsets → the bytes of a `.fiblet` container and
//! the encoder's error report, the same report `fiblet convert --report` writes), `decode`
//! (those bytes → a tractogram dict) and `compare` (point error between two tractograms of one
//! topology, as `fiblet compare` measures it). The GIL is released while they run.

use std::path::Path;

use fiblet_codec::{EncodeParams, EncodeReport, Irregular, StreamHeader};
use fiblet_format::fiblet_file::{write_fiblet_at_level, FibletFile, FibletMeta, ReportSummary};
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::convert::{points_slice, to_py};
use crate::errors::{codec_error, format_error, value_error};

/// Codec settings as the command line names them.
pub struct CodecOptions {
    pub mode: String,
    pub params: EncodeParams,
    /// Resample every streamline to this step (mm) before encoding.
    pub resample: Option<f32>,
}

impl CodecOptions {
    /// `mode`: best, best-fast or paper; `irregular`: refuse or encode.
    pub fn parse(
        mode: &str,
        points_per_fiblet: u16,
        beam: Option<u16>,
        irregular: &str,
    ) -> PyResult<CodecOptions> {
        let mut params = match mode {
            "best" => EncodeParams::best(),
            "best-fast" => EncodeParams::best_fast(),
            "paper" => EncodeParams::paper(),
            other => {
                return Err(value_error(format!(
                    "mode {other:?}: expected \"best\", \"best-fast\" or \"paper\""
                )))
            }
        };
        params.points_per_fiblet = points_per_fiblet;
        if let Some(b) = beam {
            params.beam_width = b;
        }
        params.irregular = match irregular {
            "refuse" => Irregular::Refuse,
            "encode" => Irregular::Encode,
            other => {
                return Err(value_error(format!(
                    "irregular {other:?}: expected \"refuse\" or \"encode\""
                )))
            }
        };
        Ok(CodecOptions {
            mode: mode.to_string(),
            params,
            resample: None,
        })
    }
}

/// The encoder's report with the keys of `fiblet convert --report`.
pub fn report_dict<'py>(
    py: Python<'py>,
    r: &EncodeReport,
    opts: &CodecOptions,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("mode", &opts.mode)?;
    d.set_item("points_per_fiblet", opts.params.points_per_fiblet)?;
    d.set_item("fibers", r.fibers)?;
    d.set_item("points", r.points)?;
    d.set_item("blocks", r.blocks)?;
    d.set_item("bytes", r.bytes)?;
    d.set_item("bytes_per_point", r.bytes_per_point())?;
    d.set_item("mean_error_um", r.mean_error_um())?;
    d.set_item("p99_error_um", r.p99_error_um())?;
    d.set_item("max_error_um", r.max_error_um)?;
    d.set_item("worst_streamline", r.worst_fiber)?;
    d.set_item("clamped_codes", r.clamped_codes)?;
    d.set_item("flagged_streamlines", r.flagged_count)?;
    Ok(d)
}

/// What a `.fiblet` holds besides the streamlines: its codec header and the stored report.
pub fn fiblet_info<'py>(
    py: Python<'py>,
    h: &StreamHeader,
    r: &ReportSummary,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("mode", h.mode.name())?;
    d.set_item("points_per_fiblet", h.points_per_fiblet)?;
    d.set_item("blocks", h.block_count)?;
    d.set_item("caps_deg", h.caps_deg.clone())?;
    let rep = PyDict::new(py);
    rep.set_item("fibers", r.fibers)?;
    rep.set_item("points", r.points)?;
    rep.set_item("bytes", r.bytes)?;
    rep.set_item("mean_error_um", r.mean_error_um)?;
    rep.set_item("p99_error_um", r.p99_error_um)?;
    rep.set_item("max_error_um", r.max_error_um)?;
    rep.set_item("worst_streamline", r.worst_fiber)?;
    rep.set_item("clamped_codes", r.clamped_codes)?;
    rep.set_item("flagged_streamlines", r.flagged_fibers)?;
    d.set_item("report", rep)?;
    Ok(d)
}

/// Encodes streamlines into the bytes of a `.fiblet` container (a `.fiblet.zst` archive when
/// `zstd_level` is given) and returns them with the encoder's error report.
#[pyfunction]
#[pyo3(signature = (points, offsets, mode="best", points_per_fiblet=60, beam=None,
    irregular="refuse", resample=None, zstd_level=None))]
#[allow(clippy::too_many_arguments)]
pub fn encode<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    offsets: PyReadonlyArray1<'py, u64>,
    mode: &str,
    points_per_fiblet: u16,
    beam: Option<u16>,
    irregular: &str,
    resample: Option<f32>,
    zstd_level: Option<i32>,
) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyDict>)> {
    let mut opts = CodecOptions::parse(mode, points_per_fiblet, beam, irregular)?;
    opts.resample = resample;
    let pts = points_slice(&points)?;
    let offs = offsets
        .as_slice()
        .map_err(|_| value_error("offsets must be a contiguous uint64 array"))?;
    let (bytes, report) = py.allow_threads(|| encode_bytes(pts, offs, &opts, zstd_level))?;
    Ok((PyBytes::new(py, &bytes), report_dict(py, &report, &opts)?))
}

fn encode_bytes(
    points: &[[f32; 3]],
    offsets: &[u64],
    opts: &CodecOptions,
    zstd_level: Option<i32>,
) -> PyResult<(Vec<u8>, EncodeReport)> {
    let what = Path::new("<points>");
    let resampled;
    let (points, offsets) = match opts.resample {
        Some(step) => {
            let (p, o, _) =
                fiblet_codec::resample(points, offsets, step).map_err(|e| codec_error(what, e))?;
            resampled = (p, o);
            (&resampled.0[..], &resampled.1[..])
        }
        None => (points, offsets),
    };
    let enc =
        fiblet_codec::encode(points, offsets, &opts.params).map_err(|e| codec_error(what, e))?;
    // the container is written by the one writer of fiblet-format, into a private folder
    let dir = tempfile::tempdir().map_err(pyo3::PyErr::from)?;
    let name = if zstd_level.is_some() {
        "encoded.fiblet.zst"
    } else {
        "encoded.fiblet"
    };
    let path = dir.path().join(name);
    let meta = FibletMeta {
        source_format: "python".to_string(),
        ..Default::default()
    };
    write_fiblet_at_level(&path, &enc, meta, &[], &[], zstd_level).map_err(format_error)?;
    let bytes = std::fs::read(&path).map_err(pyo3::PyErr::from)?;
    Ok((bytes, enc.report))
}

/// Decodes the bytes of a `.fiblet` container (or its `.fiblet.zst` archive) to a tractogram
/// dict, with `fiblet` (the codec header and the stored report).
#[pyfunction]
#[pyo3(signature = (data, name="<bytes>"))]
pub fn decode<'py>(py: Python<'py>, data: Vec<u8>, name: &str) -> PyResult<Bound<'py, PyDict>> {
    let name = Path::new(name).to_path_buf();
    let (t, header, report) = py
        .allow_threads(|| {
            let f = FibletFile::from_bytes(data, &name)?;
            let t = f.to_tractogram()?;
            Ok((t, f.header.clone(), f.report.clone()))
        })
        .map_err(format_error)?;
    let d = to_py(py, t, Some(fiblet_format::Format::Fiblet))?;
    d.set_item("fiblet", fiblet_info(py, &header, &report)?)?;
    d.set_item("warnings", Vec::<String>::new())?;
    Ok(d)
}

/// Point error in µm between two tractograms of one topology (same streamline count and
/// points per streamline): mean, exact p99, max, the worst streamline and point.
#[pyfunction]
pub fn compare<'py>(
    py: Python<'py>,
    points_a: PyReadonlyArray2<'py, f32>,
    offsets_a: PyReadonlyArray1<'py, u64>,
    points_b: PyReadonlyArray2<'py, f32>,
    offsets_b: PyReadonlyArray1<'py, u64>,
) -> PyResult<Bound<'py, PyDict>> {
    let pa = points_slice(&points_a)?;
    let pb = points_slice(&points_b)?;
    let oa = offsets_a.as_array();
    let ob = offsets_b.as_array();
    let oa = oa
        .as_slice()
        .ok_or_else(|| value_error("offsets_a not contiguous"))?;
    let ob = ob
        .as_slice()
        .ok_or_else(|| value_error("offsets_b not contiguous"))?;
    let c = py.allow_threads(|| compare_slices(pa, oa, pb, ob))?;
    let d = PyDict::new(py);
    d.set_item("streamlines", c.streamlines)?;
    d.set_item("points", c.points)?;
    d.set_item("mean_um", c.mean_um)?;
    d.set_item("p99_um", c.p99_um)?;
    d.set_item("max_um", c.max_um)?;
    d.set_item("worst_streamline", c.worst.map(|w| w.0))?;
    d.set_item("worst_point", c.worst.map(|w| w.1))?;
    Ok(d)
}

/// What [`compare_slices`] measures.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub streamlines: u64,
    pub points: u64,
    pub mean_um: f64,
    pub p99_um: f64,
    pub max_um: f64,
    /// (streamline, point within it) of the largest error.
    pub worst: Option<(u64, u64)>,
}

fn check_offsets(o: &[u64], n_points: usize, which: &str) -> PyResult<()> {
    if o.first() != Some(&0)
        || o.last() != Some(&(n_points as u64))
        || o.windows(2).any(|w| w[0] > w[1])
    {
        return Err(value_error(format!(
            "offsets of {which} must start at 0, not decrease and end at its {n_points} points"
        )));
    }
    Ok(())
}

/// Errors in f64 (µm) as `fiblet compare` computes them; a NaN point counts as infinite.
pub fn compare_slices(
    pa: &[[f32; 3]],
    oa: &[u64],
    pb: &[[f32; 3]],
    ob: &[u64],
) -> PyResult<Comparison> {
    check_offsets(oa, pa.len(), "a")?;
    check_offsets(ob, pb.len(), "b")?;
    if oa.len() != ob.len() {
        return Err(value_error(format!(
            "a has {} streamlines, b has {}: compare needs the same topology",
            oa.len() - 1,
            ob.len() - 1
        )));
    }
    let mut errors = Vec::with_capacity(pa.len());
    let mut sum = 0f64;
    let mut max = -1f64;
    let mut worst = None;
    for (i, (wa, wb)) in oa.windows(2).zip(ob.windows(2)).enumerate() {
        if wa[1] - wa[0] != wb[1] - wb[0] {
            return Err(value_error(format!(
                "streamline {i} has {} points in a and {} in b: compare needs the same topology",
                wa[1] - wa[0],
                wb[1] - wb[0]
            )));
        }
        let sa = &pa[wa[0] as usize..wa[1] as usize];
        let sb = &pb[wb[0] as usize..wb[1] as usize];
        for (j, (p, q)) in sa.iter().zip(sb).enumerate() {
            let e = (0..3)
                .map(|k| (p[k] as f64 - q[k] as f64).powi(2))
                .sum::<f64>()
                .sqrt()
                * 1000.0;
            let e = if e.is_nan() { f64::INFINITY } else { e };
            sum += e;
            if e > max {
                max = e;
                worst = Some((i as u64, j as u64));
            }
            errors.push(e);
        }
    }
    let n = errors.len();
    let p99 = if n == 0 {
        0.0
    } else {
        let k = ((n as f64 * 0.99).ceil() as usize).clamp(1, n) - 1;
        let (_, v, _) = errors.select_nth_unstable_by(k, f64::total_cmp);
        *v
    };
    Ok(Comparison {
        streamlines: (oa.len() - 1) as u64,
        points: n as u64,
        mean_um: if n == 0 { 0.0 } else { sum / n as f64 },
        p99_um: p99,
        max_um: max.max(0.0),
        worst,
    })
}
