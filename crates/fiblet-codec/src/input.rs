//! Input checks (step constancy, turning angles) and arc-length resampling to a constant step.

use crate::{check_offsets, CodecError};
use rayon::prelude::*;

/// Step and turn statistics of one fiber.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FiberMeasure {
    pub segments: u32,
    /// Segments of zero length (repeated points).
    pub zero_segments: u32,
    pub min_step_mm: f32,
    pub max_step_mm: f32,
    /// Mean segment length (averaged over segments, not points: METHOD §7).
    pub mean_step_mm: f32,
    pub max_turn_deg: f32,
}

impl FiberMeasure {
    /// (max − min) / mean of the segment lengths; 0 for fewer than 2 segments.
    pub fn spread(&self) -> f32 {
        if self.segments < 2 || self.mean_step_mm <= 0.0 {
            if self.zero_segments > 0 && self.max_step_mm > 0.0 {
                return f32::INFINITY;
            }
            return 0.0;
        }
        (self.max_step_mm - self.min_step_mm) / self.mean_step_mm
    }
}

/// Statistics of a whole tractogram.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct InputMeasure {
    pub fibers: Vec<FiberMeasure>,
    /// Total length / total segments.
    pub mean_step_mm: f32,
    pub max_turn_deg: f32,
    /// Fiber with the sharpest turn.
    pub worst_turn_fiber: u64,
    /// Fiber with the largest step spread, and that spread.
    pub worst_spread: Option<(u64, f32)>,
}

pub(crate) fn measure_fiber(p: &[[f32; 3]]) -> FiberMeasure {
    let mut m = FiberMeasure {
        min_step_mm: f32::INFINITY,
        ..Default::default()
    };
    let mut sum = 0.0f64;
    let mut prev: Option<[f64; 3]> = None;
    let mut min_cos = 1.0f64;
    for w in p.windows(2) {
        let s = [
            w[1][0] as f64 - w[0][0] as f64,
            w[1][1] as f64 - w[0][1] as f64,
            w[1][2] as f64 - w[0][2] as f64,
        ];
        let l = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        m.segments += 1;
        if l == 0.0 || !l.is_finite() {
            m.zero_segments += 1;
            m.min_step_mm = 0.0;
            continue;
        }
        sum += l;
        m.min_step_mm = m.min_step_mm.min(l as f32);
        m.max_step_mm = m.max_step_mm.max(l as f32);
        let u = [s[0] / l, s[1] / l, s[2] / l];
        if let Some(q) = prev {
            min_cos = min_cos.min(q[0] * u[0] + q[1] * u[1] + q[2] * u[2]);
        }
        prev = Some(u);
    }
    let nonzero = m.segments - m.zero_segments;
    m.mean_step_mm = if nonzero > 0 {
        (sum / nonzero as f64) as f32
    } else {
        0.0
    };
    if m.segments == 0 {
        m.min_step_mm = 0.0;
    }
    m.max_turn_deg = min_cos.clamp(-1.0, 1.0).acos().to_degrees() as f32;
    m
}

/// Measures every fiber (parallel, deterministic).
pub fn measure(points: &[[f32; 3]], offsets: &[u64]) -> Result<InputMeasure, CodecError> {
    check_offsets(points, offsets)?;
    let fibers: Vec<FiberMeasure> = (0..offsets.len() - 1)
        .into_par_iter()
        .map(|i| measure_fiber(&points[offsets[i] as usize..offsets[i + 1] as usize]))
        .collect();
    Ok(summarise(fibers))
}

/// The whole-input fields of an [`InputMeasure`] from its per-fiber measures (fibers in id order).
pub(crate) fn summarise(fibers: Vec<FiberMeasure>) -> InputMeasure {
    let mut out = InputMeasure::default();
    let mut len = 0.0f64;
    let mut segs = 0u64;
    for (i, f) in fibers.iter().enumerate() {
        let nz = (f.segments - f.zero_segments) as u64;
        len += f.mean_step_mm as f64 * nz as f64;
        segs += nz;
        if f.max_turn_deg > out.max_turn_deg {
            out.max_turn_deg = f.max_turn_deg;
            out.worst_turn_fiber = i as u64;
        }
        let s = f.spread();
        if s > 0.0 && out.worst_spread.is_none_or(|w| s > w.1) {
            out.worst_spread = Some((i as u64, s));
        }
    }
    out.mean_step_mm = if segs > 0 {
        (len / segs as f64) as f32
    } else {
        0.0
    };
    out.fibers = fibers;
    out
}

/// Resampled points, offsets and what resampling changed.
pub type Resampled = (Vec<[f32; 3]>, Vec<u64>, ResampleReport);

/// What resampling changed.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ResampleReport {
    pub points_in: u64,
    pub points_out: u64,
    /// Largest distance (µm) from an input point to the resampled polyline.
    pub max_error_um: f64,
    pub mean_error_um: f64,
    /// Fiber holding `max_error_um`.
    pub worst_fiber: u64,
    /// Each fiber's tail shorter than one step is dropped (its end point is not kept).
    pub dropped_tail_mm_max: f64,
}

/// Resamples every fiber to a constant chord length `step_mm`: each new point is the first point
/// further along the input polyline at exactly `step_mm` from the previous new point. The first
/// point is kept; a tail shorter than one step is dropped. Fibers keep their ids (a fiber shorter
/// than one step keeps its first point only).
pub fn resample(
    points: &[[f32; 3]],
    offsets: &[u64],
    step_mm: f32,
) -> Result<Resampled, CodecError> {
    check_offsets(points, offsets)?;
    if !(step_mm.is_finite() && step_mm > 0.0) {
        return Err(CodecError::Parameter(format!(
            "resample step {step_mm} mm: give a positive step"
        )));
    }
    let step = step_mm as f64;
    let per: Vec<(Vec<[f32; 3]>, f64, f64, f64)> = (0..offsets.len() - 1)
        .into_par_iter()
        .map(|i| resample_fiber(&points[offsets[i] as usize..offsets[i + 1] as usize], step))
        .collect();
    let mut out = Vec::new();
    let mut offs = vec![0u64];
    let mut rep = ResampleReport {
        points_in: points.len() as u64,
        ..Default::default()
    };
    let mut sum = 0.0;
    for (i, (p, maxe, sume, tail)) in per.into_iter().enumerate() {
        out.extend_from_slice(&p);
        offs.push(out.len() as u64);
        sum += sume;
        if maxe > rep.max_error_um {
            rep.max_error_um = maxe;
            rep.worst_fiber = i as u64;
        }
        rep.dropped_tail_mm_max = rep.dropped_tail_mm_max.max(tail);
    }
    rep.points_out = out.len() as u64;
    rep.mean_error_um = if points.is_empty() {
        0.0
    } else {
        sum / points.len() as f64
    };
    Ok((out, offs, rep))
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn widen(p: [f32; 3]) -> [f64; 3] {
    [p[0] as f64, p[1] as f64, p[2] as f64]
}

fn point_segment_dist(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let t = if l2 > 0.0 {
        (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]];
    dot(sub(p, q), sub(p, q)).sqrt()
}

/// Returns (points, max error µm, summed error µm, dropped tail mm).
fn resample_fiber(p: &[[f32; 3]], step: f64) -> (Vec<[f32; 3]>, f64, f64, f64) {
    if p.is_empty() {
        return (Vec::new(), 0.0, 0.0, 0.0);
    }
    let mut out = vec![widen(p[0])];
    let mut cur = widen(p[0]);
    // position along the input: segment index and parameter
    let mut seg = 0usize;
    let mut t0 = 0.0f64;
    let mut covered = 0usize;
    while seg + 1 < p.len() {
        let a = widen(p[seg]);
        let b = widen(p[seg + 1]);
        let d = sub(b, a);
        // solve |a + t d − cur| = step for the largest t in [t0, 1]
        let f = sub(a, cur);
        let qa = dot(d, d);
        let qb = 2.0 * dot(f, d);
        let qc = dot(f, f) - step * step;
        let mut found = None;
        if qa > 0.0 {
            let disc = qb * qb - 4.0 * qa * qc;
            if disc >= 0.0 {
                let t = (-qb + disc.sqrt()) / (2.0 * qa);
                if t >= t0 && t <= 1.0 {
                    found = Some(t);
                }
            }
        }
        match found {
            Some(t) => {
                cur = [a[0] + t * d[0], a[1] + t * d[1], a[2] + t * d[2]];
                out.push(cur);
                t0 = t;
                covered = seg;
            }
            None => {
                seg += 1;
                t0 = 0.0;
            }
        }
    }
    let last = widen(p[p.len() - 1]);
    let tail = dot(sub(last, cur), sub(last, cur)).sqrt();
    // error: each input point's distance to the resampled polyline, searched near its position
    let mut maxe = 0.0f64;
    let mut sume = 0.0f64;
    let mut j = 0usize;
    // input points past the last kept point are the dropped tail, reported on its own
    for q in p[..=covered].iter().map(|&q| widen(q)) {
        let mut best = f64::INFINITY;
        let lo = j.saturating_sub(2);
        let hi = (j + 4).min(out.len().saturating_sub(1));
        let mut best_j = j;
        for s in lo..hi.max(lo + 1) {
            let dist = if s + 1 < out.len() {
                point_segment_dist(q, out[s], out[s + 1])
            } else {
                dot(
                    sub(q, out[s.min(out.len() - 1)]),
                    sub(q, out[s.min(out.len() - 1)]),
                )
                .sqrt()
            };
            if dist < best {
                best = dist;
                best_j = s;
            }
        }
        j = best_j;
        // the dropped tail's points are measured to the last kept point (not hidden)
        let e = best * 1000.0;
        maxe = maxe.max(e);
        sume += e;
    }
    (
        out.into_iter()
            .map(|v| [v[0] as f32, v[1] as f32, v[2] as f32])
            .collect(),
        maxe,
        sume,
        tail,
    )
}
