//! `fiblet info FILE [--json]`: format, counts, bounding box, segment lengths, turning
//! angles, whether the step is constant, and the header. Reads in chunks, so memory stays
//! bounded whatever the file size.

use crate::cli_error::CliError;
use fiblet_format::{FormatError, TractogramReader};
use serde_json::json;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Tractogram to describe (.tck, .trk, .vtk, .trx).
    pub file: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// A step counts as constant when (max - min) / mean of the segment lengths is below this:
/// float32 rounding of 0.5 mm steps in a 100 mm brain spreads them by ~1e-5 relative.
const CONSTANT_STEP_SPREAD: f64 = 1e-3;

#[derive(Default)]
struct Stats {
    streamlines: u64,
    points: u64,
    min_pts: u64,
    max_pts: u64,
    empty: u64,
    bbox_min: [f32; 3],
    bbox_max: [f32; 3],
    seg_n: u64,
    seg_min: f64,
    seg_max: f64,
    seg_sum: f64,
    /// The smallest cosine between consecutive segments: the largest turn.
    min_cos: f64,
    angles: u64,
}

impl Stats {
    fn new() -> Stats {
        Stats {
            min_pts: u64::MAX,
            bbox_min: [f32::INFINITY; 3],
            bbox_max: [f32::NEG_INFINITY; 3],
            seg_min: f64::INFINITY,
            seg_max: 0.0,
            min_cos: 1.0,
            ..Default::default()
        }
    }

    /// Segment lengths and turns of one streamline, in float32 (the points' own precision:
    /// lengths to ~1e-7 relative, turns to ~0.02 degrees) to keep up with the reader.
    fn add(&mut self, pts: &[[f32; 3]]) {
        let n = pts.len() as u64;
        self.streamlines += 1;
        self.points += n;
        self.min_pts = self.min_pts.min(n);
        self.max_pts = self.max_pts.max(n);
        if n == 0 {
            self.empty += 1;
            return;
        }
        let (mut sum, mut mn, mut mx) = (0f64, f32::INFINITY, 0f32);
        let mut min_cos = 1f32;
        let mut angles = 0u64;
        let mut prev = [0f32; 3];
        let mut prev_len = 0f32;
        let (mut lo, mut hi) = (pts[0], pts[0]);
        for w in pts.windows(2) {
            // The bounding box rides along while the point is in registers.
            for c in 0..3 {
                lo[c] = if w[1][c] < lo[c] { w[1][c] } else { lo[c] };
                hi[c] = if w[1][c] > hi[c] { w[1][c] } else { hi[c] };
            }
            let d = [w[1][0] - w[0][0], w[1][1] - w[0][1], w[1][2] - w[0][2]];
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            sum += len as f64;
            mn = mn.min(len);
            mx = mx.max(len);
            if len > 0.0 {
                if prev_len > 0.0 {
                    let c = (d[0] * prev[0] + d[1] * prev[1] + d[2] * prev[2]) / (len * prev_len);
                    min_cos = min_cos.min(c);
                    angles += 1;
                }
                prev = d;
                prev_len = len;
            }
        }
        for c in 0..3 {
            self.bbox_min[c] = self.bbox_min[c].min(lo[c]);
            self.bbox_max[c] = self.bbox_max[c].max(hi[c]);
        }
        if n > 1 {
            self.seg_n += n - 1;
            self.seg_sum += sum;
            self.seg_min = self.seg_min.min(mn as f64);
            self.seg_max = self.seg_max.max(mx as f64);
        }
        self.min_cos = self.min_cos.min(min_cos as f64);
        self.angles += angles;
    }
}

pub fn run(args: Args) -> Result<(), CliError> {
    let path = &args.file;
    let mut r = TractogramReader::open(path).map_err(input_error)?;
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
    let meta = r.meta().clone();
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
    let warnings: Vec<String> = r.warnings().iter().map(|w| w.message.clone()).collect();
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
            "file": path.display().to_string(),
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
            "point_data": meta.point_data.iter().map(|(n, c)| json!({"name": n, "columns": c})).collect::<Vec<_>>(),
            "streamline_data": meta.streamline_data.iter().map(|(n, c)| json!({"name": n, "columns": c})).collect::<Vec<_>>(),
            "groups": r.groups().iter().map(|(n, v)| json!({"name": n, "streamlines": v.len()})).collect::<Vec<_>>(),
            "spatial": spatial,
            "header": meta.header.iter().map(|(k, v)| json!([k, v])).collect::<Vec<_>>(),
            "warnings": warnings,
        });
        let text = serde_json::to_string_pretty(&v).map_err(CliError::environment)?;
        return emit(&format!("{text}\n"));
    }
    let mut o = String::new();
    let mut line = |k: &str, v: String| o.push_str(&format!("{k:<18}{v}\n"));
    line("file", path.display().to_string());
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
    if !meta.streamline_data.is_empty() {
        line("streamline data", list(&meta.streamline_data));
    }
    if !r.groups().is_empty() {
        line(
            "groups",
            r.groups()
                .iter()
                .map(|(n, v)| format!("{n} ({})", v.len()))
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
