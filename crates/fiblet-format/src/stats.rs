//! Summary statistics of a whole tractogram, as `fiblet info` prints them: counts, bounding
//! box, segment lengths, the largest turn between consecutive segments.
//!
//! [`Stats::add`] takes one streamline at a time from any reader. [`scan_file`] computes the
//! same numbers for `.tck` and `.trk` straight from the memory-mapped file, with no point
//! copied into a `Tractogram`, in parallel over chunks of the file (rayon): each chunk owns
//! the streamlines that *start* in it and reads each of them to its end, even past the
//! chunk's end, so a streamline is always measured whole by one thread in file order, and
//! the per-chunk results merge in file order.
//!
//! The result equals reading the file with [`crate::TractogramReader`] and calling
//! [`Stats::add`] on every streamline, with two documented exceptions of float rounding:
//! `seg_sum` adds per-chunk subtotals instead of one running total (the per-streamline sums
//! are the same; the total can differ in the last bits when the f64 sum is not exact), and a
//! bounding-box bound that is zero may come back as `-0.0` instead of `0.0` or the reverse
//! when both occur (which `f32::min` leaves unspecified already). Errors and warnings are
//! the reader's, word for word, with the same byte offsets.

#![allow(clippy::needless_range_loop)] // lane code indexes lanes

use crate::error::{FormatError, Location, Warning};
use crate::mmap::{map_file, Mapped};
use crate::space::Mat4;
use crate::tck::DataType;
use crate::trk::{self, TrkHeader, HDR};
use crate::{open_input, Format, Meta};
use rayon::prelude::*;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// What `fiblet info` reports, accumulated over streamlines.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    pub streamlines: u64,
    pub points: u64,
    /// `u64::MAX` until a streamline is added.
    pub min_pts: u64,
    pub max_pts: u64,
    /// Streamlines of no points.
    pub empty: u64,
    pub bbox_min: [f32; 3],
    pub bbox_max: [f32; 3],
    /// Segments (consecutive point pairs).
    pub seg_n: u64,
    pub seg_min: f64,
    pub seg_max: f64,
    pub seg_sum: f64,
    /// The smallest cosine between consecutive non-zero segments: the largest turn.
    pub min_cos: f64,
    /// Turns measured (pairs of consecutive non-zero segments).
    pub angles: u64,
}

impl Default for Stats {
    fn default() -> Self {
        Stats::new()
    }
}

impl Stats {
    pub fn new() -> Stats {
        Stats {
            streamlines: 0,
            points: 0,
            min_pts: u64::MAX,
            max_pts: 0,
            empty: 0,
            bbox_min: [f32::INFINITY; 3],
            bbox_max: [f32::NEG_INFINITY; 3],
            seg_n: 0,
            seg_min: f64::INFINITY,
            seg_max: 0.0,
            seg_sum: 0.0,
            min_cos: 1.0,
            angles: 0,
        }
    }

    /// Adds one streamline: the straightforward computation that [`scan_file`] must match.
    /// Lengths and turns are computed in float32, the points' own precision (lengths to
    /// ~1e-7 relative, turns to ~0.02 degrees); lengths are summed in f64.
    pub fn add(&mut self, pts: &[[f32; 3]]) {
        if pts.is_empty() {
            self.add_measured(0, None);
            return;
        }
        let (mut sum, mut mn, mut mx) = (0f64, f32::INFINITY, 0f32);
        let mut min_cos = 1f32;
        let mut angles = 0u64;
        let mut prev = [0f32; 3];
        let mut prev_len = 0f32;
        let (mut lo, mut hi) = (pts[0], pts[0]);
        for w in pts.windows(2) {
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
        let fiber = Fiber {
            lo,
            hi,
            sum,
            mn,
            mx,
            min_cos,
            angles,
        };
        self.add_measured(pts.len(), Some(fiber));
    }

    /// Folds one non-empty streamline's own numbers in.
    #[inline(always)]
    fn add_fiber(&mut self, n: u64, f: &Fiber) {
        for c in 0..3 {
            self.bbox_min[c] = self.bbox_min[c].min(f.lo[c]);
            self.bbox_max[c] = self.bbox_max[c].max(f.hi[c]);
        }
        if n > 1 {
            self.seg_n += n - 1;
            self.seg_sum += f.sum;
            self.seg_min = self.seg_min.min(f.mn as f64);
            self.seg_max = self.seg_max.max(f.mx as f64);
        }
        self.min_cos = self.min_cos.min(f.min_cos as f64);
        self.angles += f.angles;
    }

    /// Adds the streamlines counted in `o`, which come after those of `self`.
    pub fn merge(&mut self, o: &Stats) {
        self.streamlines += o.streamlines;
        self.points += o.points;
        self.min_pts = self.min_pts.min(o.min_pts);
        self.max_pts = self.max_pts.max(o.max_pts);
        self.empty += o.empty;
        for c in 0..3 {
            self.bbox_min[c] = self.bbox_min[c].min(o.bbox_min[c]);
            self.bbox_max[c] = self.bbox_max[c].max(o.bbox_max[c]);
        }
        self.seg_n += o.seg_n;
        self.seg_sum += o.seg_sum;
        self.seg_min = self.seg_min.min(o.seg_min);
        self.seg_max = self.seg_max.max(o.seg_max);
        self.min_cos = self.min_cos.min(o.min_cos);
        self.angles += o.angles;
    }
}

/// Points per block of the fused pass: one SSE register of f32 per coordinate.
const K: usize = 4;
type V = [f32; K];

#[inline(always)]
fn vsub(a: V, b: V) -> V {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2], a[3] - b[3]]
}
#[inline(always)]
fn vmul(a: V, b: V) -> V {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3]]
}
#[inline(always)]
fn vadd(a: V, b: V) -> V {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]
}
#[inline(always)]
fn vdiv(a: V, b: V) -> V {
    [a[0] / b[0], a[1] / b[1], a[2] / b[2], a[3] / b[3]]
}
#[inline(always)]
fn vsqrt(a: V) -> V {
    [a[0].sqrt(), a[1].sqrt(), a[2].sqrt(), a[3].sqrt()]
}
/// `a` where `a < b`, else `b`: a NaN `a` never wins (MINPS).
#[inline(always)]
fn vmin(a: V, b: V) -> V {
    let m = |x: f32, y: f32| if x < y { x } else { y };
    [m(a[0], b[0]), m(a[1], b[1]), m(a[2], b[2]), m(a[3], b[3])]
}
#[inline(always)]
fn vmax(a: V, b: V) -> V {
    let m = |x: f32, y: f32| if x > y { x } else { y };
    [m(a[0], b[0]), m(a[1], b[1]), m(a[2], b[2]), m(a[3], b[3])]
}
/// `[first, v[0], v[1], v[2]]`: each lane's predecessor.
#[inline(always)]
fn shift_in(first: f32, v: V) -> V {
    [first, v[0], v[1], v[2]]
}

/// A streamline's points where they lie in the file.
trait Points {
    /// Point `i`, or `None` if its x marks an end (`.tck`: x not finite, in the stored type).
    fn get(&self, i: usize) -> Option<[f32; 3]>;
    /// Points `i..i + K` as x, y and z lanes, or `None` if any of them marks an end.
    #[inline(always)]
    fn get_block(&self, i: usize) -> Option<[V; 3]> {
        let mut out = [[0f32; K]; 3];
        for k in 0..K {
            let q = self.get(i + k)?;
            for c in 0..3 {
                out[c][k] = q[c];
            }
        }
        Some(out)
    }
}

/// One streamline's own numbers, before they are added to a [`Stats`].
struct Fiber {
    lo: [f32; 3],
    hi: [f32; 3],
    sum: f64,
    mn: f32,
    mx: f32,
    min_cos: f32,
    angles: u64,
}

/// A walk along a streamline's segments, for the passes that take some of them one at a
/// time: one place for [`Stats::add`]'s operations in its order, so each length and cosine
/// is its float. (`add` keeps its own copy: it is what the tests check these passes against.)
struct Walk {
    mn: f32,
    mx: f32,
    min_cos: f32,
    angles: u64,
    /// The last segment of non-zero length and its length (0 while there is none).
    prev: [f32; 3],
    prev_len: f32,
}

impl Walk {
    #[inline(always)]
    fn new() -> Walk {
        Walk {
            mn: f32::INFINITY,
            mx: 0.0,
            min_cos: 1.0,
            angles: 0,
            prev: [0.0; 3],
            prev_len: 0.0,
        }
    }

    /// The next segment, `d`, of length `l` ([`length`]): a zero one joins no turn.
    #[inline(always)]
    fn add(&mut self, d: [f32; 3], l: f32) {
        self.mn = self.mn.min(l);
        self.mx = self.mx.max(l);
        if l > 0.0 {
            if self.prev_len > 0.0 {
                let prev = self.prev;
                let c = (d[0] * prev[0] + d[1] * prev[1] + d[2] * prev[2]) / (l * self.prev_len);
                self.min_cos = self.min_cos.min(c);
                self.angles += 1;
            }
            self.prev = d;
            self.prev_len = l;
        }
    }
}

/// The length of segment `d` as [`Stats::add`] computes it.
#[inline(always)]
fn length(d: [f32; 3]) -> f32 {
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// The fused pass over the points `0..` of `p`, up to the first end mark or `avail`
/// points: how many points there were, and their numbers (`None` for none).
///
/// Every segment length and every cosine is computed with [`Stats::add`]'s operations in
/// its order, so each is the same float. Blocks of `K` segments with no zero-length segment
/// (the usual case) run in lanes, whose minima and maxima are folded at the end; other blocks
/// and the tail run one segment at a time, exactly as `add`. The lengths are summed in `K`
/// lanes of f64 (equal to `add`'s running sum to the rounding of the summation order: exact
/// whenever the f64 sum of the f32 lengths is).
#[inline(always)]
fn fiber<P: Points>(p: &P, avail: usize) -> (usize, Option<Fiber>) {
    if avail == 0 {
        return (0, None);
    }
    let Some(first) = p.get(0) else {
        return (0, None);
    };
    let (mut lo, mut hi) = (first, first);
    let mut w = Walk::new();
    let mut lane_lo = [[f32::INFINITY; K]; 3];
    let mut lane_hi = [[f32::NEG_INFINITY; K]; 3];
    let mut lane_mn = [f32::INFINITY; K];
    let mut lane_mx = [0f32; K];
    let mut lane_cos = [1f32; K];
    let mut lane_sum = [0f64; K];
    let mut tail_sum = 0f64;
    let mut last = first;
    let mut i = 1;
    while i + K <= avail {
        let Some([x, y, z]) = p.get_block(i) else {
            break;
        };
        let dx = vsub(x, shift_in(last[0], x));
        let dy = vsub(y, shift_in(last[1], y));
        let dz = vsub(z, shift_in(last[2], z));
        let len = lengths(dx, dy, dz);
        let all_positive = (len[0] > 0.0) & (len[1] > 0.0) & (len[2] > 0.0) & (len[3] > 0.0);
        if all_positive {
            // Each segment's predecessor is the one before it, the first one's `prev`. With
            // no predecessor yet (`prev_len == 0`, `prev == 0`) its cosine is 0/0 = NaN,
            // which the minimum skips, as `add` skips that turn.
            let qx = shift_in(w.prev[0], dx);
            let qy = shift_in(w.prev[1], dy);
            let qz = shift_in(w.prev[2], dz);
            let qlen = shift_in(w.prev_len, len);
            let dot = vadd(vadd(vmul(dx, qx), vmul(dy, qy)), vmul(dz, qz));
            let c = vdiv(dot, vmul(len, qlen));
            lane_cos = vmin(c, lane_cos);
            lane_mn = vmin(len, lane_mn);
            lane_mx = vmax(len, lane_mx);
            w.angles += if w.prev_len > 0.0 {
                K as u64
            } else {
                K as u64 - 1
            };
            w.prev = [dx[K - 1], dy[K - 1], dz[K - 1]];
            w.prev_len = len[K - 1];
        } else {
            for k in 0..K {
                w.add([dx[k], dy[k], dz[k]], len[k]);
            }
        }
        for k in 0..K {
            lane_sum[k] += len[k] as f64;
        }
        let xyz = [x, y, z];
        for c in 0..3 {
            lane_lo[c] = vmin(xyz[c], lane_lo[c]);
            lane_hi[c] = vmax(xyz[c], lane_hi[c]);
        }
        last = [x[K - 1], y[K - 1], z[K - 1]];
        i += K;
    }
    while i < avail {
        let Some(q) = p.get(i) else {
            break;
        };
        for c in 0..3 {
            lo[c] = if q[c] < lo[c] { q[c] } else { lo[c] };
            hi[c] = if q[c] > hi[c] { q[c] } else { hi[c] };
        }
        let d = [q[0] - last[0], q[1] - last[1], q[2] - last[2]];
        let len = length(d);
        tail_sum += len as f64;
        w.add(d, len);
        last = q;
        i += 1;
    }
    // A NaN first point keeps its coordinate NaN, as in `add` (the comparisons fail).
    for c in 0..3 {
        for k in 0..K {
            lo[c] = if lane_lo[c][k] < lo[c] {
                lane_lo[c][k]
            } else {
                lo[c]
            };
            hi[c] = if lane_hi[c][k] > hi[c] {
                lane_hi[c][k]
            } else {
                hi[c]
            };
        }
    }
    for k in 0..K {
        w.mn = w.mn.min(lane_mn[k]);
        w.mx = w.mx.max(lane_mx[k]);
        w.min_cos = w.min_cos.min(lane_cos[k]);
    }
    let sum = (lane_sum[0] + lane_sum[1]) + (lane_sum[2] + lane_sum[3]) + tail_sum;
    let f = Fiber {
        lo,
        hi,
        sum,
        mn: w.mn,
        mx: w.mx,
        min_cos: w.min_cos,
        angles: w.angles,
    };
    (i, Some(f))
}

/// Segments per window of the Float32LE pass.
const W: usize = 256;

/// Float32LE triplets as stored, read as native floats (a little-endian host) at any
/// alignment, with one bounds check a block.
struct LeFloats<'a>(&'a [u8]);

/// The four floats at byte `at` of a block (an offset known at compile time: no check).
#[inline(always)]
fn v_at<const N: usize>(blk: &[u8; N], at: usize) -> V {
    bytemuck::pod_read_unaligned(&blk[at..at + 16])
}

impl LeFloats<'_> {
    /// The `N` bytes from float `j`: a block read with one bounds check.
    #[inline(always)]
    fn block<const N: usize>(&self, j: usize) -> &[u8; N] {
        match self.0[4 * j..].first_chunk::<N>() {
            Some(b) => b,
            // The callers ask only for blocks inside the streamline.
            None => panic!("block past the end of the points"),
        }
    }
    #[inline(always)]
    fn point(&self, i: usize) -> [f32; 3] {
        bytemuck::pod_read_unaligned(&self.0[12 * i..12 * i + 12])
    }
}

/// The points of `f` (`avail` triplets) before the first whose x is not finite: blocks of
/// `K` points whose twelve coordinates are all finite (`v * 0` is zero for each) are passed
/// over in one test, the others looked at point by point.
#[inline(always)]
fn count_points_f32le(f: &LeFloats, avail: usize) -> usize {
    let z = [0f32; K];
    let mut i = 0;
    loop {
        if i + K <= avail {
            let blk = f.block::<48>(3 * i);
            let t = vadd(
                vadd(vmul(v_at(blk, 0), z), vmul(v_at(blk, 16), z)),
                vmul(v_at(blk, 32), z),
            );
            if (t[0] + t[1]) + (t[2] + t[3]) == 0.0 {
                i += K;
                continue;
            }
        }
        for _ in 0..K.min(avail - i) {
            if !f.point(i)[0].is_finite() {
                return i;
            }
            i += 1;
        }
        if i >= avail {
            return avail;
        }
    }
}

/// [`fiber`] for Float32LE `.tck` triplets (`b`: from the streamline's first point to the
/// end of the data), the common case, as simple loops over the streamline (which the first
/// brings into the cache): its end; its bounding box, in the stored layout (vector `v` of a
/// block of `K` points, lane `k`, holds coordinate `(4 v + k) % 3`); then, window by window,
/// the lengths and cosines of its segments into two small arrays, and their minima, maxima
/// and sums. A window with a segment of zero or non-finite length is done again one segment
/// at a time, exactly as [`Stats::add`]. Lengths and cosines are `add`'s floats; the sum is
/// grouped differently (see [`fiber`]).
#[inline(always)]
fn fiber_f32le(b: &[u8], avail: usize) -> (usize, Option<Fiber>) {
    let n = count_points_f32le(&LeFloats(b), avail);
    if n == 0 {
        return (0, None);
    }
    let f = LeFloats(&b[..12 * n]);
    let first = f.point(0);
    let (mut lo, mut hi) = (first, first);
    let mut w = Walk::new();
    let mut sum = 0f64;
    // The bounding box of points 1..n.
    let mut llo = [[f32::INFINITY; K]; 3];
    let mut lhi = [[f32::NEG_INFINITY; K]; 3];
    let mut i = 1;
    while i + K <= n {
        let blk = f.block::<48>(3 * i);
        for v in 0..3 {
            let x = v_at(blk, 16 * v);
            llo[v] = vmin(x, llo[v]);
            lhi[v] = vmax(x, lhi[v]);
        }
        i += K;
    }
    for i in i..n {
        let q = f.point(i);
        for c in 0..3 {
            lo[c] = if q[c] < lo[c] { q[c] } else { lo[c] };
            hi[c] = if q[c] > hi[c] { q[c] } else { hi[c] };
        }
    }
    // A NaN first point keeps its coordinate NaN, as in `add` (the comparisons fail).
    for v in 0..3 {
        for k in 0..K {
            let c = (4 * v + k) % 3;
            lo[c] = if llo[v][k] < lo[c] { llo[v][k] } else { lo[c] };
            hi[c] = if lhi[v][k] > hi[c] { lhi[v][k] } else { hi[c] };
        }
    }
    // Segment j joins points j and j + 1.
    let segments = n - 1;
    let mut lens = [0f32; W];
    let mut coss = [0f32; W];
    let mut j = 0;
    while segments - j >= K {
        let m = (segments - j).min(W) / K * K;
        // Lengths and cosines, each segment's predecessor taken to be the one before it
        // (the window's first one's: `prev`; with none yet, 0/0 = NaN, which the minimum
        // skips). That holds when no length in the window is zero, which is checked next.
        let (mut px, mut py, mut pz, mut pl) = (w.prev[0], w.prev[1], w.prev[2], w.prev_len);
        for t in (0..m).step_by(K) {
            let s = j + t;
            // Points s..s + K + 1.
            let blk = f.block::<{ 12 * (K + 1) }>(3 * s);
            let [a0, a1, a2] = [v_at(blk, 0), v_at(blk, 16), v_at(blk, 32)];
            let [b0, b1, b2] = [v_at(blk, 12), v_at(blk, 28), v_at(blk, 44)];
            let (da, db, dc) = (vsub(b0, a0), vsub(b1, a1), vsub(b2, a2));
            let dx = [da[0], da[3], db[2], dc[1]];
            let dy = [da[1], db[0], db[3], dc[2]];
            let dz = [da[2], db[1], dc[0], dc[3]];
            let len = lengths(dx, dy, dz);
            let (qx, qy, qz) = (shift_in(px, dx), shift_in(py, dy), shift_in(pz, dz));
            let dot = vadd(vadd(vmul(dx, qx), vmul(dy, qy)), vmul(dz, qz));
            let c = vdiv(dot, vmul(len, shift_in(pl, len)));
            lens[t..t + K].copy_from_slice(&len);
            coss[t..t + K].copy_from_slice(&c);
            (px, py, pz, pl) = (dx[K - 1], dy[K - 1], dz[K - 1], len[K - 1]);
        }
        let (mut wmn, mut wmx, mut bad) = ([f32::INFINITY; K], [0f32; K], [0f32; K]);
        let mut wcos = [1f32; K];
        let mut wsum = [0f64; K];
        for t in (0..m).step_by(K) {
            let l: V = [lens[t], lens[t + 1], lens[t + 2], lens[t + 3]];
            let c: V = [coss[t], coss[t + 1], coss[t + 2], coss[t + 3]];
            wmn = vmin(l, wmn);
            wmx = vmax(l, wmx);
            // l * 0 is NaN exactly when l is not finite.
            bad = vadd(bad, vmul(l, [0.0; K]));
            wcos = vmin(c, wcos);
            for k in 0..K {
                wsum[k] += l[k] as f64;
            }
        }
        let clean = (0..K).all(|k| wmn[k] > 0.0 && bad[k] == 0.0);
        if clean {
            for k in 0..K {
                w.mn = w.mn.min(wmn[k]);
                w.mx = w.mx.max(wmx[k]);
                w.min_cos = w.min_cos.min(wcos[k]);
            }
            sum += (wsum[0] + wsum[1]) + (wsum[2] + wsum[3]);
            w.angles += if w.prev_len > 0.0 { m } else { m - 1 } as u64;
            w.prev = [px, py, pz];
            w.prev_len = pl;
        } else {
            segments_f32le(&f, j..j + m, &mut w, &mut sum);
        }
        j += m;
    }
    segments_f32le(&f, j..segments, &mut w, &mut sum);
    let fiber = Fiber {
        lo,
        hi,
        sum,
        mn: w.mn,
        mx: w.mx,
        min_cos: w.min_cos,
        angles: w.angles,
    };
    (n, Some(fiber))
}

/// The segments `range` of `f` one at a time (segment `s` joins points `s` and `s + 1`),
/// their lengths summed into `sum` in order.
#[inline(always)]
fn segments_f32le(f: &LeFloats, range: std::ops::Range<usize>, w: &mut Walk, sum: &mut f64) {
    for s in range {
        let (a, q) = (f.point(s), f.point(s + 1));
        let d = [q[0] - a[0], q[1] - a[1], q[2] - a[2]];
        let l = length(d);
        *sum += l as f64;
        w.add(d, l);
    }
}

/// Segment lengths as [`Stats::add`] computes them.
#[inline(always)]
fn lengths(dx: V, dy: V, dz: V) -> V {
    vsqrt(vadd(vadd(vmul(dx, dx), vmul(dy, dy)), vmul(dz, dz)))
}

impl Stats {
    /// Counts a streamline of `n` points whose numbers `fiber` measured.
    #[inline(always)]
    fn add_measured(&mut self, n: usize, f: Option<Fiber>) {
        let n = n as u64;
        self.streamlines += 1;
        self.points += n;
        self.min_pts = self.min_pts.min(n);
        self.max_pts = self.max_pts.max(n);
        match f {
            None => self.empty += 1,
            Some(f) => self.add_fiber(n, &f),
        }
    }
}

/// Choices for [`scan_file`].
#[derive(Debug, Clone)]
pub struct ScanOptions {
    /// Bytes of the file per unit of parallel work (rounded to whole triplets for `.tck`,
    /// whole records for `.trk`); any value gives the same result.
    pub chunk_bytes: usize,
}

impl Default for ScanOptions {
    fn default() -> Self {
        ScanOptions {
            chunk_bytes: 8 << 20,
        }
    }
}

/// A file's statistics with what a reader would know of it.
#[derive(Debug, Clone)]
pub struct Scan {
    pub meta: Meta,
    pub stats: Stats,
    /// The warnings [`crate::TractogramReader`] gives for the file, in the same order.
    pub warnings: Vec<Warning>,
}

/// Statistics of a `.tck` or `.trk` file from its memory map, in parallel. `Ok(None)` for
/// other formats and for inputs that are not regular files (pipes): read those with
/// [`crate::TractogramReader`] and [`Stats::add`].
pub fn scan_file(path: &Path, opts: &ScanOptions) -> Result<Option<Scan>, FormatError> {
    let format = match Format::from_path(path) {
        Some(f @ (Format::Tck | Format::Trk)) => f,
        _ => return Ok(None),
    };
    let mut file = open_input(path)?;
    let regular = file
        .metadata()
        .map_err(|e| FormatError::io(path, e))?
        .is_file();
    if !regular {
        return Ok(None);
    }
    let map = map_file(&mut file).map_err(|e| FormatError::io(path, e))?;
    scan_mapped(&map, format, path, opts).map(Some)
}

/// [`scan_file`] on bytes in memory (`name` for messages only), for any `.tck` or `.trk`.
pub fn scan_bytes(
    bytes: Vec<u8>,
    format: Format,
    name: &Path,
    opts: &ScanOptions,
) -> Result<Option<Scan>, FormatError> {
    match format {
        Format::Tck | Format::Trk => {
            scan_mapped(&Mapped::Owned(bytes), format, name, opts).map(Some)
        }
        _ => Ok(None),
    }
}

fn scan_mapped(
    map: &Mapped,
    format: Format,
    path: &Path,
    opts: &ScanOptions,
) -> Result<Scan, FormatError> {
    let mut warnings = Vec::new();
    let (meta, stats) = match format {
        Format::Tck => {
            let (h, meta) = crate::tck::open_header(map, path, &mut warnings)?;
            let stats = scan_tck(
                map,
                h.data_offset as usize,
                h.dtype,
                path,
                opts,
                &mut warnings,
            )?;
            (meta, stats)
        }
        _ => {
            let h = trk::parse_header(&map[..map.len().min(HDR)], path, &mut warnings)?;
            let stats = scan_trk(map, &h, path, opts, &mut warnings)?;
            (h.meta(), stats)
        }
    };
    Ok(Scan {
        meta,
        stats,
        warnings,
    })
}

// ---------------------------------------------------------------------------------------
// .tck: triplets from the data offset; a NaN x ends a streamline, an infinite x the file.

/// Whole triplets of one data type.
#[derive(Clone, Copy)]
struct Triplets<'a> {
    b: &'a [u8],
    dtype: DataType,
}

/// What a triplet whose x is not finite marks.
#[derive(PartialEq)]
enum Mark {
    EndOfStreamline,
    EndOfFile,
}

impl Triplets<'_> {
    fn len(&self) -> usize {
        self.b.len() / self.dtype.size()
    }

    /// The index and class of the first triplet in `from..to` that is not a point.
    #[inline(always)]
    fn next_mark(&self, from: usize, to: usize) -> Option<(usize, Mark)> {
        let ts = self.dtype.size();
        let b = &self.b[from * ts..to * ts];
        macro_rules! find {
            ($conv:expr) => {{
                for (j, c) in b.chunks_exact(ts).enumerate() {
                    let x = $conv(c);
                    if !x.is_finite() {
                        let mark = if x.is_nan() {
                            Mark::EndOfStreamline
                        } else {
                            Mark::EndOfFile
                        };
                        return Some((from + j, mark));
                    }
                }
                None
            }};
        }
        match self.dtype {
            DataType::F32Le => find!(|c: &[u8]| f32::from_le_bytes(a4(c))),
            DataType::F32Be => find!(|c: &[u8]| f32::from_be_bytes(a4(c))),
            DataType::F64Le => find!(|c: &[u8]| f64::from_le_bytes(a8(c))),
            DataType::F64Be => find!(|c: &[u8]| f64::from_be_bytes(a8(c))),
        }
    }
}

/// The triplets from one streamline's start to the end of the data, read as the reader
/// reads them (converted to f64 where stored so, then rounded to f32).
macro_rules! tck_points {
    ($name:ident, $n:expr, $conv:expr) => {
        struct $name<'a>(&'a [u8]);
        impl Points for $name<'_> {
            #[inline(always)]
            fn get(&self, i: usize) -> Option<[f32; 3]> {
                let c = &self.0[i * 3 * $n..(i + 1) * 3 * $n];
                let x = $conv(&c[0..$n]);
                if !x.is_finite() {
                    return None;
                }
                Some([
                    x as f32,
                    $conv(&c[$n..2 * $n]) as f32,
                    $conv(&c[2 * $n..3 * $n]) as f32,
                ])
            }
        }
    };
}
fn a4(b: &[u8]) -> [u8; 4] {
    [b[0], b[1], b[2], b[3]]
}
fn a8(b: &[u8]) -> [u8; 8] {
    [b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]
}
tck_points!(F32Be, 4, |b: &[u8]| f32::from_be_bytes(a4(b)));
tck_points!(F64Le, 8, |b: &[u8]| f64::from_le_bytes(a8(b)));
tck_points!(F64Be, 8, |b: &[u8]| f64::from_be_bytes(a8(b)));

/// Float32LE through the generic pass, on big-endian hosts (little-endian ones take
/// [`fiber_f32le`]).
#[cfg(not(target_endian = "little"))]
struct F32Le<'a>(&'a [u8]);

#[cfg(not(target_endian = "little"))]
impl Points for F32Le<'_> {
    #[inline(always)]
    fn get(&self, i: usize) -> Option<[f32; 3]> {
        let c = &self.0[i * 12..i * 12 + 12];
        let x = f32::from_le_bytes(a4(&c[0..4]));
        if !x.is_finite() {
            return None;
        }
        Some([
            x,
            f32::from_le_bytes(a4(&c[4..8])),
            f32::from_le_bytes(a4(&c[8..12])),
        ])
    }

    #[inline(always)]
    fn get_block(&self, i: usize) -> Option<[V; 3]> {
        let b = &self.0[i * 12..i * 12 + 12 * K];
        let w: [f32; 3 * K] = std::array::from_fn(|j| f32::from_le_bytes(a4(&b[4 * j..])));
        let x = [w[0], w[3], w[6], w[9]];
        let finite = x.iter().fold(true, |a, v| a & v.is_finite());
        finite.then(|| [x, [w[1], w[4], w[7], w[10]], [w[2], w[5], w[8], w[11]]])
    }
}

#[derive(Default)]
struct TckChunk {
    stats: Stats,
    /// An infinite x was met: nothing after it counts.
    end_of_file: bool,
    /// The last streamline this chunk owns runs into the end of the data unterminated.
    open_at_end: bool,
    /// Points between the last NaN and the infinite x: no streamline's, dropped.
    dropped_before_end: usize,
}

fn tck_chunk(t: Triplets, a: usize, b: usize) -> TckChunk {
    let mut out = TckChunk {
        stats: Stats::new(),
        ..Default::default()
    };
    let n = t.len();
    // The chunk owns the streamlines that start in a..b; one that starts before `a` belongs
    // to an earlier chunk, so skip to the first delimiter at or after a - 1.
    let mut start = if a == 0 {
        0
    } else {
        match t.next_mark(a - 1, b) {
            None => return out,
            Some((_, Mark::EndOfFile)) => {
                out.end_of_file = true;
                return out;
            }
            Some((j, _)) => j + 1,
        }
    };
    let ts = t.dtype.size();
    while start < b {
        let rest = &t.b[start * ts..];
        let avail = n - start;
        let (m, f) = match t.dtype {
            #[cfg(target_endian = "little")]
            DataType::F32Le => fiber_f32le(rest, avail),
            #[cfg(not(target_endian = "little"))]
            DataType::F32Le => fiber(&F32Le(rest), avail),
            DataType::F32Be => fiber(&F32Be(rest), avail),
            DataType::F64Le => fiber(&F64Le(rest), avail),
            DataType::F64Be => fiber(&F64Be(rest), avail),
        };
        let end = start + m;
        match t.next_mark(end, (end + 1).min(n)) {
            None => {
                out.open_at_end = true;
                break;
            }
            Some((_, Mark::EndOfFile)) => {
                // Points before an infinite x without a NaN are not a streamline (MRtrix).
                out.end_of_file = true;
                out.dropped_before_end = m;
                break;
            }
            Some(_) => out.stats.add_measured(m, f),
        }
        start = end + 1;
    }
    out
}

fn scan_tck(
    map: &Mapped,
    data_offset: usize,
    dtype: DataType,
    path: &Path,
    opts: &ScanOptions,
    warnings: &mut Vec<Warning>,
) -> Result<Stats, FormatError> {
    let ts = dtype.size();
    let body = &map[data_offset..];
    let whole = body.len() / ts;
    let partial = body.len() - whole * ts;
    let t = Triplets {
        b: &body[..whole * ts],
        dtype,
    };
    let per_chunk = (opts.chunk_bytes / ts).max(1);
    let n_chunks = whole.div_ceil(per_chunk);
    let chunks: Vec<TckChunk> = (0..n_chunks)
        .into_par_iter()
        .map(|k| {
            let a = k * per_chunk;
            let b = (a + per_chunk).min(whole);
            let (lo, hi) = (data_offset + a * ts, data_offset + b * ts);
            map.populate(lo, hi);
            let c = tck_chunk(t, a, b);
            map.release(lo, hi);
            c
        })
        .collect();
    let mut stats = Stats::new();
    let mut end_of_file = false;
    let mut open_at_end = false;
    for c in &chunks {
        stats.merge(&c.stats);
        open_at_end |= c.open_at_end;
        if c.end_of_file {
            end_of_file = true;
            if c.dropped_before_end > 0 {
                warnings.push(crate::tck::dropped_before_end(path, c.dropped_before_end));
            }
            break;
        }
    }
    if !end_of_file {
        let at = (data_offset + whole * ts) as u64;
        let streamline = stats.streamlines;
        if partial != 0 {
            return Err(FormatError::format(
                path,
                Location::Byte(at),
                format!(
                    "file ends inside a point triplet ({partial} of {ts} bytes) in streamline {streamline}: truncated"
                ),
            ));
        }
        if open_at_end {
            return Err(FormatError::format(
                path,
                Location::Streamline {
                    index: streamline,
                    byte: Some(at),
                },
                "file ends inside a streamline (no NaN or Inf terminator): truncated",
            ));
        }
        warnings.push(Warning::new(
            path,
            "no Inf end-of-file marker after the last streamline",
        ));
    }
    if stats.empty > 0 {
        warnings.push(Warning::new(
            path,
            format!(
                "{} empty streamline(s) (NaN right after NaN) kept as 0-point streamlines",
                stats.empty
            ),
        ));
    }
    Ok(stats)
}

// ---------------------------------------------------------------------------------------
// .trk: records of an int32 point count, points (xyz + scalars) and properties.

/// One record's points, mapped from voxmm to RAS+ mm exactly as the reader maps them.
struct TrkPoints<'a> {
    b: &'a [u8],
    stride: usize,
    be: bool,
    a: &'a Mat4,
}

impl TrkPoints<'_> {
    #[inline(always)]
    fn raw(&self, i: usize) -> [f64; 3] {
        let c = &self.b[i * self.stride..i * self.stride + 12];
        let f = |o: usize| {
            let v = a4(&c[o..o + 4]);
            (if self.be {
                f32::from_be_bytes(v)
            } else {
                f32::from_le_bytes(v)
            }) as f64
        };
        [f(0), f(4), f(8)]
    }
}

impl Points for TrkPoints<'_> {
    #[inline(always)]
    fn get(&self, i: usize) -> Option<[f32; 3]> {
        let r = crate::space::apply(self.a, self.raw(i));
        Some([r[0] as f32, r[1] as f32, r[2] as f32])
    }

    /// `space::apply` on four points at once, one lane each (the same operations per point).
    #[inline(always)]
    fn get_block(&self, i: usize) -> Option<[V; 3]> {
        let p: [[f64; 3]; K] = std::array::from_fn(|k| self.raw(i + k));
        let a = self.a;
        let mut out = [[0f32; K]; 3];
        for (r, row) in out.iter_mut().enumerate() {
            let m = a[r];
            let v: [f64; K] =
                std::array::from_fn(|k| m[0] * p[k][0] + m[1] * p[k][1] + m[2] * p[k][2] + m[3]);
            *row = v.map(|v| v as f32);
        }
        Some(out)
    }
}

/// Records `first..first + count` starting at byte `at`, already checked by the scan.
fn trk_chunk(map: &[u8], h: &TrkHeader, at: usize, count: u64) -> Stats {
    let mut s = Stats::new();
    let stride = 4 * (3 + h.n_scalars);
    let props = 4 * h.n_properties;
    let mut pos = at;
    for _ in 0..count {
        let c = [map[pos], map[pos + 1], map[pos + 2], map[pos + 3]];
        let m = if h.be {
            i32::from_be_bytes(c)
        } else {
            i32::from_le_bytes(c)
        } as usize;
        let body = &map[pos + 4..pos + 4 + m * stride];
        let p = TrkPoints {
            b: body,
            stride,
            be: h.be,
            a: &h.to_rasmm,
        };
        let (got, f) = fiber(&p, m);
        debug_assert_eq!(got, m, "trk points have no end marks");
        s.add_measured(m, f);
        pos += 4 + m * stride + props;
    }
    s
}

fn scan_trk(
    map: &Mapped,
    h: &TrkHeader,
    path: &Path,
    opts: &ScanOptions,
    warnings: &mut Vec<Warning>,
) -> Result<Stats, FormatError> {
    let len = map.len() as u64;
    let bytes: &[u8] = map;
    let done: Mutex<Vec<(u64, Stats)>> = Mutex::new(Vec::new());
    let in_flight = AtomicUsize::new(0);
    let limit = 2 * rayon::current_num_threads();
    // The scan walks the point counts (one word a record) on this thread and hands each
    // chunk of whole records to the pool as soon as it is delimited.
    let run = |at: u64, first: u64, end: u64, count: u64| {
        map.populate(at as usize, end as usize);
        let s = trk_chunk(bytes, h, at as usize, count);
        map.release(at as usize, end as usize);
        if let Ok(mut d) = done.lock() {
            d.push((first, s));
        }
    };
    let scanned = rayon::scope(|sc| -> Result<(), FormatError> {
        let mut pos = HDR as u64;
        let mut read = 0u64;
        let (mut chunk_at, mut chunk_first) = (pos, 0u64);
        // The scan maps every page it reads a count from; so that it does not run ahead of
        // the pool (and keep the whole file resident), it measures a chunk itself whenever
        // `limit` chunks are waiting.
        let (run, in_flight) = (&run, &in_flight);
        let spawn = |at: u64, first: u64, end: u64, count: u64| {
            if in_flight.load(Ordering::Acquire) >= limit {
                run(at, first, end, count);
                return;
            }
            in_flight.fetch_add(1, Ordering::AcqRel);
            sc.spawn(move |_| {
                run(at, first, end, count);
                in_flight.fetch_sub(1, Ordering::AcqRel);
            });
        };
        loop {
            let remaining = len.saturating_sub(pos);
            if trk::body_ends(h, path, read, remaining, warnings) {
                break;
            }
            let p = pos as usize;
            let count = &bytes[p..p + 4.min(remaining as usize)];
            let (_, need) = trk::record_size(h, path, read, pos, remaining, count)?;
            pos += 4 + need;
            read += 1;
            if pos - chunk_at >= opts.chunk_bytes as u64 {
                spawn(chunk_at, chunk_first, pos, read - chunk_first);
                (chunk_at, chunk_first) = (pos, read);
            }
        }
        if read > chunk_first {
            spawn(chunk_at, chunk_first, pos, read - chunk_first);
        }
        Ok(())
    });
    scanned?;
    let mut done = done.into_inner().unwrap_or_else(|e| e.into_inner());
    done.sort_by_key(|d| d.0);
    let mut stats = Stats::new();
    for (_, s) in &done {
        stats.merge(s);
    }
    Ok(stats)
}
