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

    /// [`FiberMeasure::spread`] once each segment length may be off by `slack_mm` (the
    /// coordinates' precision): (max − min − 2·slack) / mean, at least 0.
    pub fn spread_beyond(&self, slack_mm: f32) -> f32 {
        let s = self.spread();
        if !s.is_finite() || self.mean_step_mm <= 0.0 {
            return s;
        }
        (s - 2.0 * slack_mm / self.mean_step_mm).max(0.0)
    }
}

/// The slack of a segment length (mm) when each coordinate may be `precision_mm` off and the
/// codec's anchors are on a 16-bit grid over a box of `box_mm`: both end points of a segment
/// may move by √3 times each half-cell.
pub fn step_slack_mm(precision_mm: f32, box_mm: f32) -> f32 {
    let anchor_half_cell = 0.5 * box_mm / 65535.0;
    2.0 * 3f32.sqrt() * (precision_mm.max(0.0) + anchor_half_cell)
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
    /// Largest distance (µm) from an input point to the resampled polyline of its fiber.
    pub max_error_um: f64,
    /// Mean of those distances over every input point.
    pub mean_error_um: f64,
    /// Fiber holding `max_error_um`.
    pub worst_fiber: u64,
    /// Largest relative difference between a fiber's own step and the step asked for
    /// (each fiber is cut into equal chords so that both its end points are kept).
    pub max_step_change: f64,
}

/// Resamples every fiber to a constant chord length close to `step_mm`, keeping both end
/// points: a fiber of chord-walk length L becomes n = max(1, round(L / step)) equal chords
/// whose length (the fiber's own step, within a few per cent of `step_mm` for fibers longer
/// than a few dozen steps) is found by bisection, so that the last new point is the input's last
/// point. Every new point lies on the input polyline. The report gives each input point's
/// distance to the resampled polyline. Fibers keep their ids; a 0- or 1-point fiber, or one
/// whose points all coincide, is kept as it is.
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
    let per: Vec<FiberResampled> = (0..offsets.len() - 1)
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
    for (i, f) in per.into_iter().enumerate() {
        out.extend_from_slice(&f.points);
        offs.push(out.len() as u64);
        sum += f.sum_error_um;
        if f.max_error_um > rep.max_error_um {
            rep.max_error_um = f.max_error_um;
            rep.worst_fiber = i as u64;
        }
        rep.max_step_change = rep.max_step_change.max((f.step / step - 1.0).abs());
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

/// One fiber's resampling.
struct FiberResampled {
    points: Vec<[f32; 3]>,
    /// The fiber's own step (mm); the asked step for a fiber kept as it is.
    step: f64,
    max_error_um: f64,
    sum_error_um: f64,
}

/// A chord walk along `p` at `step`, stopping after `limit` new points: the new points (the
/// first point included) and, for each, the input segment it lies on.
fn chord_walk(p: &[[f64; 3]], step: f64, limit: usize) -> (Vec<[f64; 3]>, Vec<usize>) {
    let mut out = vec![p[0]];
    let mut on_seg = vec![0usize];
    let mut cur = p[0];
    let mut seg = 0usize;
    let mut t0 = 0.0f64;
    while seg + 1 < p.len() && out.len() <= limit {
        let a = p[seg];
        let d = sub(p[seg + 1], a);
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
                on_seg.push(seg);
                t0 = t;
            }
            None => {
                seg += 1;
                t0 = 0.0;
            }
        }
    }
    (out, on_seg)
}

/// Distance from the end of a walk to the polyline's last point.
fn tail(p: &[[f64; 3]], walk: &[[f64; 3]]) -> f64 {
    let last = p[p.len() - 1];
    let end = walk[walk.len() - 1];
    dot(sub(last, end), sub(last, end)).sqrt()
}

fn resample_fiber(p32: &[[f32; 3]], step: f64) -> FiberResampled {
    let p: Vec<[f64; 3]> = p32.iter().map(|&q| widen(q)).collect();
    let kept = |step| FiberResampled {
        points: p32.to_vec(),
        step,
        max_error_um: 0.0,
        sum_error_um: 0.0,
    };
    if p.len() < 2 || p.iter().all(|&q| q == p[0]) {
        return kept(step);
    }
    // n chords: the nominal walk's count, plus one where its tail is longer than half a step
    let (walk, _) = chord_walk(&p, step, usize::MAX);
    let k = walk.len() - 1;
    let n = if tail(&p, &walk) > 0.5 * step || k == 0 {
        k + 1
    } else {
        k
    };
    // bisection on the step: at `lo` the walk makes n chords, at `hi` it does not
    let makes_n = |s: f64| chord_walk(&p, s, n).0.len() > n;
    let (mut lo, mut hi) = (step, step);
    if makes_n(step) {
        while makes_n(hi) {
            hi *= 1.25;
            if !hi.is_finite() {
                return kept(step);
            }
        }
    } else {
        while !makes_n(lo) {
            lo *= 0.8;
            if lo < f64::MIN_POSITIVE {
                return kept(step);
            }
        }
    }
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if makes_n(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let (mut out, mut on_seg) = chord_walk(&p, lo, n);
    out.truncate(n + 1);
    on_seg.truncate(n + 1);
    // the walk ends within rounding of the last point: the last point itself is kept
    let last = out.len() - 1;
    out[last] = p[p.len() - 1];
    on_seg[last] = p.len() - 1;
    // measured on the points as they are returned, in float32
    let out: Vec<[f32; 3]> = out
        .into_iter()
        .map(|v| [v[0] as f32, v[1] as f32, v[2] as f32])
        .collect();
    let out64: Vec<[f64; 3]> = out.iter().map(|&q| widen(q)).collect();
    // error: each input point's distance to the resampled polyline, searched among the chords
    // around the one that brackets it along the input (new point m lies on input segment
    // on_seg[m], so input point i lies between the new points before and from the first m
    // with on_seg[m] >= i)
    let mut maxe = 0.0f64;
    let mut sume = 0.0f64;
    let mut m = 0usize;
    for (i, &q) in p.iter().enumerate() {
        while m < last && on_seg[m] < i {
            m += 1;
        }
        let mut best = f64::INFINITY;
        for s in m.saturating_sub(2)..(m + 2).min(last) {
            best = best.min(point_segment_dist(q, out64[s], out64[s + 1]));
        }
        let e = best * 1000.0;
        maxe = maxe.max(e);
        sume += e;
    }
    FiberResampled {
        points: out,
        step: lo,
        max_error_um: maxe,
        sum_error_um: sume,
    }
}
