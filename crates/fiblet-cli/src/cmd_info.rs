//! `fiblet info FILE [--json]`: format, counts, bounding box, segment lengths, turning
//! angles, whether the step is constant, and the header. `.tck` and `.trk` files are measured
//! straight from their memory map on all cores (`fiblet_format::stats::scan_file`); other
//! formats and pipes go through the chunked reader. Memory stays bounded either way. A `.fiblet`
//! also shows its codec header, its size per point and the error its encoder reported.

use crate::cli_error::CliError;
use fiblet_format::stats::{scan_file, ScanOptions, Stats};
use fiblet_format::{FormatError, Meta, TractogramReader};
use serde_json::json;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Tractogram to describe (.tck, .trk, .vtk, .trx, .fft, .fiblet, .fiblet.zst; a .fiblet
    /// also shows its codec settings, size and the encoder's error report).
    pub file: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// A step counts as constant when (max - min) / mean of the segment lengths is below this:
/// float32 rounding of 0.5 mm steps in a 100 mm brain spreads them by ~1e-5 relative.
const CONSTANT_STEP_SPREAD: f64 = 1e-3;

pub fn run(mut args: Args) -> Result<(), CliError> {
    crate::stdio::input(&mut args.file)?;
    let path = &args.file;
    crate::args_check::input(path)?;
    let (s, meta, warnings, groups, codec) = match scan_file(path, &ScanOptions::default()) {
        Ok(Some(scan)) => (
            scan.stats,
            scan.meta,
            scan.warnings.iter().map(|w| w.message.clone()).collect(),
            Vec::new(),
            None,
        ),
        Ok(None) => read_chunks(path)?,
        Err(e) => return Err(input_error(e)),
    };
    let seg_mean = if s.seg_n > 0 {
        s.seg_sum / s.seg_n as f64
    } else {
        0.0
    };
    let spread = if seg_mean > 0.0 {
        (s.seg_max - s.seg_min) / seg_mean
    } else {
        0.0
    };
    let constant = s.seg_n > 0 && spread < CONSTANT_STEP_SPREAD;
    let max_angle = if s.angles > 0 {
        s.min_cos.clamp(-1.0, 1.0).acos().to_degrees()
    } else {
        0.0
    };
    let has_points = s.points > 0;
    let byte_maps = if meta.point_data.iter().any(|(_, c)| *c == 1) {
        point_ranges(path)?
    } else {
        Vec::new()
    };
    if args.json {
        let spatial = meta.spatial.as_ref().map(|sp| {
            json!({
                "vox_to_ras": sp.vox_to_ras,
                "dimensions": sp.dimensions,
                "voxel_sizes": sp.voxel_sizes,
                "voxel_order": sp.voxel_order,
            })
        });
        let v = json!({
            "file": crate::stdio::describe(path.display().to_string()),
            "format": meta.format.name(),
            "streamlines": s.streamlines,
            "points": s.points,
            "empty_streamlines": s.empty,
            "points_per_streamline": if s.streamlines > 0 {
                json!({"min": s.min_pts, "mean": s.points as f64 / s.streamlines as f64, "max": s.max_pts})
            } else { serde_json::Value::Null },
            "bbox_mm": if has_points { json!({"min": s.bbox_min, "max": s.bbox_max}) } else { serde_json::Value::Null },
            "segment_mm": if s.seg_n > 0 {
                json!({"min": s.seg_min, "mean": seg_mean, "max": s.seg_max, "relative_spread": spread})
            } else { serde_json::Value::Null },
            "constant_step": constant,
            "max_turn_deg": max_angle,
            "point_data": meta.point_data.iter().map(|(n, c)| {
                match byte_maps.iter().find(|m| &m.0 == n) {
                    Some((_, lo, hi, err)) => json!({"name": n, "columns": c, "range": [lo, hi], "gpu_colour_map_error": err}),
                    None => json!({"name": n, "columns": c}),
                }
            }).collect::<Vec<_>>(),
            "streamline_data": meta.streamline_data.iter().map(|(n, c)| json!({"name": n, "columns": c})).collect::<Vec<_>>(),
            "groups": groups.iter().map(|(n, v)| json!({"name": n, "streamlines": v})).collect::<Vec<_>>(),
            "spatial": spatial,
            "header": meta.header.iter().map(|(k, v)| json!([k, v])).collect::<Vec<_>>(),
            "fiblet": codec.as_ref().map(|c| c.json()),
            "warnings": warnings,
        });
        let text = serde_json::to_string_pretty(&v).map_err(CliError::environment)?;
        return emit(&format!("{text}\n"));
    }
    let mut o = String::new();
    let mut line = |k: &str, v: String| o.push_str(&format!("{k:<18}{v}\n"));
    line("file", crate::stdio::describe(path.display().to_string()));
    line("format", meta.format.name().to_string());
    line("streamlines", s.streamlines.to_string());
    line("points", s.points.to_string());
    if s.streamlines > 0 {
        line(
            "points/streamline",
            format!(
                "min {}  mean {:.1}  max {}",
                s.min_pts,
                s.points as f64 / s.streamlines as f64,
                s.max_pts
            ),
        );
    }
    if s.empty > 0 {
        line("empty streamlines", s.empty.to_string());
    }
    if has_points {
        line(
            "bbox (mm)",
            format!(
                "[{:.3}, {:.3}, {:.3}] .. [{:.3}, {:.3}, {:.3}]",
                s.bbox_min[0],
                s.bbox_min[1],
                s.bbox_min[2],
                s.bbox_max[0],
                s.bbox_max[1],
                s.bbox_max[2]
            ),
        );
    }
    if s.seg_n > 0 {
        line(
            "segment (mm)",
            format!(
                "min {:.6}  mean {:.6}  max {:.6}",
                s.seg_min, seg_mean, s.seg_max
            ),
        );
        line(
            "step",
            if constant {
                format!("constant ({seg_mean:.6} mm, relative spread {spread:.1e})")
            } else {
                format!("not constant (relative spread {spread:.3})")
            },
        );
        line("max turn", format!("{max_angle:.2} deg"));
    }
    let list = |v: &[(String, usize)]| {
        v.iter()
            .map(|(n, c)| format!("{n} ({c})"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if !meta.point_data.is_empty() {
        line("point data", list(&meta.point_data));
    }
    for (name, lo, hi, err) in &byte_maps {
        line(
            "colour map",
            format!("{name}: one byte a point on the GPU over {lo}..{hi}, error at most {err:.3e}"),
        );
    }
    if !meta.streamline_data.is_empty() {
        line("streamline data", list(&meta.streamline_data));
    }
    if !groups.is_empty() {
        line(
            "groups",
            groups
                .iter()
                .map(|(n, v)| format!("{n} ({v})"))
                .collect::<Vec<_>>()
                .join(", "),
        );
    }
    if let Some(sp) = &meta.spatial {
        line(
            "grid",
            format!(
                "{}x{}x{} voxels of {}x{}x{} mm, order {}",
                sp.dimensions[0],
                sp.dimensions[1],
                sp.dimensions[2],
                sp.voxel_sizes[0],
                sp.voxel_sizes[1],
                sp.voxel_sizes[2],
                sp.voxel_order
            ),
        );
        for (i, row) in sp.vox_to_ras.iter().enumerate() {
            line(
                if i == 0 { "vox_to_ras" } else { "" },
                format!(
                    "{:>10.4} {:>10.4} {:>10.4} {:>10.4}",
                    row[0], row[1], row[2], row[3]
                ),
            );
        }
    }
    if let Some(c) = &codec {
        c.lines(&mut line);
    }
    if !meta.header.is_empty() {
        line("header", String::new());
        for (k, v) in &meta.header {
            for (i, part) in v.split('\n').enumerate() {
                o.push_str(&format!(
                    "  {}{}\n",
                    if i == 0 {
                        format!("{k}: ")
                    } else {
                        " ".repeat(k.len() + 2)
                    },
                    part
                ));
            }
        }
    }
    for w in &warnings {
        o.push_str(&format!("warning: {w}\n"));
    }
    emit(&o)
}

/// What a `.fiblet` holds besides its points: the codec header, sizes and the encoder's report.
struct CodecInfo {
    header: fiblet_codec::StreamHeader,
    report: fiblet_format::fiblet_file::ReportSummary,
    source_format: String,
    container_bytes: u64,
    /// Bytes on disk: the archive's for a `.fiblet.zst`.
    file_bytes: u64,
}

impl CodecInfo {
    fn of(f: &fiblet_format::fiblet_file::FibletFile) -> CodecInfo {
        CodecInfo {
            header: f.header.clone(),
            report: f.report.clone(),
            source_format: f.meta.source_format.clone(),
            container_bytes: f.container_len(),
            file_bytes: std::fs::metadata(f.path()).map_or(0, |m| m.len()),
        }
    }

    fn per_point(&self, bytes: u64) -> f64 {
        bytes as f64 / self.header.point_count.max(1) as f64
    }

    fn step_mm(&self) -> Option<f64> {
        (self.header.step > 0.0)
            .then_some(self.header.step as f64 * self.header.box_transform.scale_mm as f64)
    }

    fn caps(&self) -> (f32, f32) {
        let c = &self.header.caps_deg;
        (
            c.iter().copied().fold(f32::INFINITY, f32::min),
            c.iter().copied().fold(0.0, f32::max),
        )
    }

    fn json(&self) -> serde_json::Value {
        let h = &self.header;
        let (lo, hi) = self.caps();
        json!({
            "mode": h.mode.name(),
            "bitstream_version": h.version,
            "points_per_fiblet": h.points_per_fiblet,
            "blocks": h.block_count,
            "block_bytes": h.block_bytes(),
            "caps_deg": {"count": h.caps_deg.len(), "min": lo, "max": hi},
            "compander_gamma": h.compander_gamma,
            "step_mm": self.step_mm(),
            "box": {"origin_mm": h.box_transform.origin_mm, "scale_mm": h.box_transform.scale_mm},
            "container_bytes": self.container_bytes,
            "file_bytes": self.file_bytes,
            "archive": self.file_bytes != self.container_bytes,
            "bytes_per_point": self.per_point(self.file_bytes),
            "source_format": self.source_format,
            "encoder_report": {
                "mean_error_um": self.report.mean_error_um,
                "p99_error_um": self.report.p99_error_um,
                "max_error_um": self.report.max_error_um,
                "worst_fiber": self.report.worst_fiber,
                "clamped_codes": self.report.clamped_codes,
                "flagged_fibers": self.report.flagged_fibers,
            },
        })
    }

    fn lines(&self, line: &mut impl FnMut(&str, String)) {
        let h = &self.header;
        let (lo, hi) = self.caps();
        line(
            "codec",
            format!(
                "{} mode (bitstream {}), {} points a fiblet, {} blocks of {} bytes",
                h.mode.name(),
                h.version,
                h.points_per_fiblet,
                h.block_count,
                h.block_bytes()
            ),
        );
        line(
            "caps",
            if h.caps_deg.len() == 1 {
                format!("{lo:.2} deg, compander {}", h.compander_gamma)
            } else {
                format!(
                    "{} from {lo:.2} to {hi:.2} deg (one a fiblet), compander {}",
                    h.caps_deg.len(),
                    h.compander_gamma
                )
            },
        );
        line(
            "codec step",
            match self.step_mm() {
                Some(mm) => format!("{mm:.6} mm, every fiber"),
                None => "per fiber".to_string(),
            },
        );
        let size = if self.file_bytes != self.container_bytes {
            format!(
                "{} bytes ({:.3} a point): a zstd archive of the {}-byte .fiblet ({:.3} a point)",
                self.file_bytes,
                self.per_point(self.file_bytes),
                self.container_bytes,
                self.per_point(self.container_bytes)
            )
        } else {
            format!(
                "{} bytes ({:.3} a point)",
                self.file_bytes,
                self.per_point(self.file_bytes)
            )
        };
        line("size", size);
        let r = &self.report;
        line(
            "encoder error",
            format!(
                "mean {:.3}  p99 {:.3}  max {:.3} µm (worst fiber {}), {} codes clamped, {} fibers flagged, from {}",
                r.mean_error_um,
                r.p99_error_um,
                r.max_error_um,
                r.worst_fiber,
                r.clamped_codes,
                r.flagged_fibers,
                self.source_format
            ),
        );
    }
}

/// Statistics through the chunked reader, for what `scan_file` does not map (`.vtk`, `.trx`,
/// `.fiblet`, pipes): (stats, meta, warnings, (group, streamlines), codec of a `.fiblet`).
type ChunkedInfo = (
    Stats,
    Meta,
    Vec<String>,
    Vec<(String, usize)>,
    Option<CodecInfo>,
);

fn read_chunks(path: &Path) -> Result<ChunkedInfo, CliError> {
    let mut r = TractogramReader::open(path).map_err(input_error)?;
    let codec = r.fiblet_file().map(CodecInfo::of);
    let mut s = Stats::new();
    // Reading and statistics run on two threads, so the slower of the two sets the pace.
    let read_result = std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<fiblet_format::Tractogram>(2);
        let reader = scope.spawn(move || -> Result<TractogramReader, FormatError> {
            while let Some(chunk) = r.next_chunk()? {
                if tx.send(chunk).is_err() {
                    break;
                }
            }
            Ok(r)
        });
        for chunk in rx {
            for i in 0..chunk.n_streamlines() {
                s.add(chunk.streamline(i));
            }
        }
        reader.join()
    });
    let r = match read_result {
        Ok(res) => res.map_err(input_error)?,
        Err(_) => {
            return Err(CliError::environment(anyhow::anyhow!(
                "the reader thread panicked"
            )))
        }
    };
    let warnings = r.warnings().iter().map(|w| w.message.clone()).collect();
    let groups = r
        .groups()
        .iter()
        .map(|(n, v)| (n.clone(), v.len()))
        .collect();
    Ok((s, r.meta().clone(), warnings, groups, codec))
}

/// The range of every one-column per-point array and the largest error of its one-byte
/// quantisation for GPU colour maps (fiblet-gpu `colormap::quantise`: half of range / 254),
/// read chunk by chunk.
fn point_ranges(path: &Path) -> Result<Vec<(String, f32, f32, f32)>, CliError> {
    let mut r = TractogramReader::open(path).map_err(input_error)?;
    let mut ranges: Vec<(String, f32, f32)> = Vec::new();
    while let Some(chunk) = r.next_chunk().map_err(input_error)? {
        for d in chunk.point_data.iter().filter(|d| d.columns == 1) {
            let (lo, hi) = d
                .data
                .iter()
                .filter(|v| v.is_finite())
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            match ranges.iter_mut().find(|e| e.0 == d.name) {
                Some(e) => {
                    e.1 = e.1.min(lo);
                    e.2 = e.2.max(hi);
                }
                None => ranges.push((d.name.clone(), lo, hi)),
            }
        }
    }
    Ok(ranges
        .into_iter()
        .filter(|(_, lo, hi)| lo <= hi)
        .map(|(n, lo, hi)| {
            let (_, _, err) = fiblet_gpu::colormap::quantise(&[lo, hi], Some((lo, hi)));
            (n, lo, hi, err)
        })
        .collect())
}

/// Writes to stdout; a closed pipe (`fiblet info x | head`) is not an error.
fn emit(s: &str) -> Result<(), CliError> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(s.as_bytes()).and_then(|_| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(CliError::environment(e)),
        _ => Ok(()),
    }
}

/// Errors reading the input: the caller's argument (exit 1) or the file's fault (exit 2).
pub(crate) fn input_error(e: FormatError) -> CliError {
    match e {
        FormatError::Parameter { .. } => CliError::usage(e.to_string()),
        _ => CliError::bad_input(e),
    }
}
