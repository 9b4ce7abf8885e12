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

#[cfg(any(test, not(target_arch = "x86_64")))]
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
#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn vdiv(a: V, b: V) -> V {
    [a[0] / b[0], a[1] / b[1], a[2] / b[2], a[3] / b[3]]
}
#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn vsqrt(a: V) -> V {
    [a[0].sqrt(), a[1].sqrt(), a[2].sqrt(), a[3].sqrt()]
}
/// `a` where `a < b`, else `b`: a NaN `a` never wins (MINPS).
#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn vmin(a: V, b: V) -> V {
    let m = |x: f32, y: f32| if x < y { x } else { y };
    [m(a[0], b[0]), m(a[1], b[1]), m(a[2], b[2]), m(a[3], b[3])]
}
#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn vmax(a: V, b: V) -> V {
    let m = |x: f32, y: f32| if x > y { x } else { y };
    [m(a[0], b[0]), m(a[1], b[1]), m(a[2], b[2]), m(a[3], b[3])]
}
/// `[first, v[0], v[1], v[2]]`: each lane's predecessor.
#[cfg(any(test, not(target_arch = "x86_64")))]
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

/// `.trk` points stored as plain Float32LE triplets whose voxmm → RAS+ affine only flips
/// and shifts each axis (`a[r][r] = ±1`, the other entries of the 3×3 block 0, and shifts
/// that are non-zero floats): for finite coordinates, `space::apply` in f64 rounded to f32 is
/// then `±v + shift` in f32 (`±v + shift` is exact in f64 unless one term is below 2^-28 of
/// the other, where both roundings give the larger; `±v` times 0 adds only a zero, and a
/// zero before the shift is lost in it). Blocks with a coordinate that is not finite (where
/// `0 × v` is NaN) go through the affine.
struct FlipShift<'a> {
    /// The record's points.
    b: LeFloats<'a>,
    /// Per vector of a block of `K` points in the stored layout (lane `k` of vector `v`:
    /// coordinate `(4 v + k) % 3`), the sign and the shift of each lane's axis.
    sign: [V; 3],
    shift: [V; 3],
}

impl FlipShift<'_> {
    /// The parts of `a` this needs, if it is such an affine.
    fn of(a: &Mat4) -> Option<([V; 3], [V; 3])> {
        for r in 0..3 {
            for c in 0..3 {
                let want = if r == c {
                    a[r][r].abs() == 1.0
                } else {
                    a[r][c] == 0.0
                };
                if !want {
                    return None;
                }
            }
            let t = a[r][3];
            if !(t.is_finite() && t != 0.0 && (t as f32) as f64 == t) {
                return None;
            }
        }
        let lanes = |f: &dyn Fn(usize) -> f32| -> [V; 3] {
            std::array::from_fn(|v| std::array::from_fn(|k| f((4 * v + k) % 3)))
        };
        Some((lanes(&|c| a[c][c] as f32), lanes(&|c| a[c][3] as f32)))
    }
}

/// [`fiber`] in SSE2 instructions, which every x86_64 has (so the intrinsics are safe to
/// call): the same IEEE operations on the same lanes as [`fiber_portable`], so the same floats
/// (`MINPS a, b` is `a < b ? a : b`, [`vmin`]; `MAXPS` likewise [`vmax`]). `fast`: the points
/// of `p` as stored, for blocks read without `p`'s affine.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn fiber_sse2<P: Points>(p: &P, avail: usize, fast: Option<&FlipShift>) -> (usize, Option<Fiber>) {
    use std::arch::x86_64::*;
    let lane3 = |v: __m128| bytemuck::cast::<__m128, V>(v)[K - 1];
    let m = |v: V| -> __m128 { bytemuck::cast(v) };
    if avail == 0 {
        return (0, None);
    }
    let Some(first) = p.get(0) else {
        return (0, None);
    };
    let (mut lo, mut hi) = (first, first);
    let mut w = Walk::new();
    let (zero, one) = (_mm_setzero_ps(), _mm_set1_ps(1.0));
    let (inf, neg_inf) = (_mm_set1_ps(f32::INFINITY), _mm_set1_ps(f32::NEG_INFINITY));
    let (mut lane_lo, mut lane_hi) = ([inf; 3], [neg_inf; 3]);
    let (mut lane_mn, mut lane_mx, mut lane_cos) = (inf, zero, one);
    let (mut s01, mut s23) = (_mm_setzero_pd(), _mm_setzero_pd());
    let mut tail_sum = 0f64;
    // Lane K - 1 of each: the last point; the last segment of non-zero length and its length
    // (`w.prev`, `w.prev_len`, which are kept here while blocks run in lanes).
    let mut last = first.map(|v| _mm_set1_ps(v));
    let (mut qx, mut qy, mut qz, mut ql) = (zero, zero, zero, zero);
    let mut i = 1;
    while i + K <= avail {
        let block = match fast {
            Some(fs) => {
                let blk = fs.b.block::<{ 12 * K }>(3 * i);
                let raw = [ld(blk, 0), ld(blk, 16), ld(blk, 32)];
                let t: [__m128; 3] = std::array::from_fn(|v| {
                    _mm_add_ps(_mm_mul_ps(raw[v], m(fs.sign[v])), m(fs.shift[v]))
                });
                let e = _mm_add_ps(
                    _mm_add_ps(_mm_mul_ps(t[0], zero), _mm_mul_ps(t[1], zero)),
                    _mm_mul_ps(t[2], zero),
                );
                if _mm_movemask_ps(_mm_cmpunord_ps(e, e)) == 0 {
                    // x0 y0 z0 x1 | y1 z1 x2 y2 | z2 x3 y3 z3 to x, y and z lanes.
                    let [a, b, c] = t;
                    let s = _mm_shuffle_ps::<{ shuf(2, 1, 3, 2) }>(b, c); // x2 y2 x3 y3
                    let u = _mm_shuffle_ps::<{ shuf(1, 0, 2, 1) }>(a, b); // y0 z0 y1 z1
                    let v = _mm_shuffle_ps::<{ shuf(3, 0, 3, 0) }>(c, c); // z2 z3 z2 z3
                    Some([
                        _mm_shuffle_ps::<{ shuf(2, 0, 3, 0) }>(a, s),
                        _mm_shuffle_ps::<{ shuf(3, 1, 2, 0) }>(u, s),
                        _mm_shuffle_ps::<{ shuf(1, 0, 3, 1) }>(u, v),
                    ])
                } else {
                    p.get_block(i).map(|b| b.map(m))
                }
            }
            None => p.get_block(i).map(|b| b.map(m)),
        };
        let Some([x, y, z]) = block else {
            break;
        };
        let dx = _mm_sub_ps(x, shift_sse2(last[0], x));
        let dy = _mm_sub_ps(y, shift_sse2(last[1], y));
        let dz = _mm_sub_ps(z, shift_sse2(last[2], z));
        let len = lengths_sse2(dx, dy, dz);
        if _mm_movemask_ps(_mm_cmpgt_ps(len, zero)) == 0b1111 {
            // As in `fiber`: with no predecessor yet the first cosine is 0/0 = NaN.
            let (px, py, pz) = (shift_sse2(qx, dx), shift_sse2(qy, dy), shift_sse2(qz, dz));
            let dot = _mm_add_ps(
                _mm_add_ps(_mm_mul_ps(dx, px), _mm_mul_ps(dy, py)),
                _mm_mul_ps(dz, pz),
            );
            let c = _mm_div_ps(dot, _mm_mul_ps(len, shift_sse2(ql, len)));
            lane_cos = _mm_min_ps(c, lane_cos);
            lane_mn = _mm_min_ps(len, lane_mn);
            lane_mx = _mm_max_ps(len, lane_mx);
            w.angles += if w.prev_len > 0.0 {
                K as u64
            } else {
                K as u64 - 1
            };
            (qx, qy, qz, ql) = (dx, dy, dz, len);
            w.prev_len = lane3(len);
        } else {
            w.prev = [lane3(qx), lane3(qy), lane3(qz)];
            let d: [V; 3] = [dx, dy, dz].map(bytemuck::cast);
            let l: V = bytemuck::cast(len);
            for k in 0..K {
                w.add([d[0][k], d[1][k], d[2][k]], l[k]);
            }
            let [a, b, c] = w.prev;
            (qx, qy, qz, ql) = (
                _mm_set1_ps(a),
                _mm_set1_ps(b),
                _mm_set1_ps(c),
                _mm_set1_ps(w.prev_len),
            );
        }
        s01 = _mm_add_pd(s01, _mm_cvtps_pd(len));
        s23 = _mm_add_pd(s23, _mm_cvtps_pd(_mm_movehl_ps(len, len)));
        let xyz = [x, y, z];
        for c in 0..3 {
            lane_lo[c] = _mm_min_ps(xyz[c], lane_lo[c]);
            lane_hi[c] = _mm_max_ps(xyz[c], lane_hi[c]);
        }
        last = xyz;
        i += K;
    }
    w.prev = [lane3(qx), lane3(qy), lane3(qz)];
    let mut last = last.map(lane3);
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
    let (lane_lo, lane_hi): ([V; 3], [V; 3]) = (bytemuck::cast(lane_lo), bytemuck::cast(lane_hi));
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
    let (lane_mn, lane_mx, lane_cos): (V, V, V) = (
        bytemuck::cast(lane_mn),
        bytemuck::cast(lane_mx),
        bytemuck::cast(lane_cos),
    );
    for k in 0..K {
        w.mn = w.mn.min(lane_mn[k]);
        w.mx = w.mx.max(lane_mx[k]);
        w.min_cos = w.min_cos.min(lane_cos[k]);
    }
    let (s01, s23): ([f64; 2], [f64; 2]) = (bytemuck::cast(s01), bytemuck::cast(s23));
    let sum = (s01[0] + s01[1]) + (s23[0] + s23[1]) + tail_sum;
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

/// The `N`-byte block's four floats at byte `at`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn ld<const N: usize>(blk: &[u8; N], at: usize) -> std::arch::x86_64::__m128 {
    bytemuck::pod_read_unaligned(&blk[at..at + 16])
}

/// The immediate of `SHUFPS a, b` that gives `[a[w], a[x], b[y], b[z]]` (`_MM_SHUFFLE`).
#[cfg(target_arch = "x86_64")]
const fn shuf(z: i32, y: i32, x: i32, w: i32) -> i32 {
    (z << 6) | (y << 4) | (x << 2) | w
}

/// `[p[3], v[0], v[1], v[2]]`: each lane's predecessor ([`shift_in`] of `p[3]`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
#[inline]
fn shift_sse2(
    p: std::arch::x86_64::__m128,
    v: std::arch::x86_64::__m128,
) -> std::arch::x86_64::__m128 {
    use std::arch::x86_64::*;
    let t = _mm_shuffle_ps::<{ shuf(0, 0, 3, 3) }>(p, v);
    _mm_shuffle_ps::<{ shuf(2, 1, 2, 0) }>(t, v)
}

/// [`lengths`] in SSE2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
#[inline]
fn lengths_sse2(
    dx: std::arch::x86_64::__m128,
    dy: std::arch::x86_64::__m128,
    dz: std::arch::x86_64::__m128,
) -> std::arch::x86_64::__m128 {
    use std::arch::x86_64::*;
    let sq = _mm_add_ps(
        _mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy)),
        _mm_mul_ps(dz, dz),
    );
    _mm_sqrt_ps(sq)
}

/// The fused pass over the points `0..` of `p` ([`fiber_portable`]), in SSE2 where there is.
#[inline(always)]
fn fiber<P: Points>(p: &P, avail: usize, fast: Option<&FlipShift>) -> (usize, Option<Fiber>) {
    #[cfg(target_arch = "x86_64")]
    return sse2_calls::fiber(p, avail, fast);
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = fast;
        fiber_portable(p, avail)
    }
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
#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn fiber_portable<P: Points>(p: &P, avail: usize) -> (usize, Option<Fiber>) {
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

/// One window's lanes of the Float32LE pass: minima and maxima of the lengths, minima of the
/// cosines, and the lengths summed in f64, lane `k` taking the segments `k mod K`.
struct WindowLanes {
    mn: V,
    mx: V,
    cos: V,
    sum: [f64; K],
}

/// The bounding-box lanes of the Float32LE pass: vector `v` of a block of `K` points, lane
/// `k`, holds coordinate `(4 v + k) % 3`, in the stored layout.
struct BoxLanes {
    lo: [V; 3],
    hi: [V; 3],
}

impl BoxLanes {
    /// The `blocks` blocks of `K` points from point `i`.
    #[inline(always)]
    fn add(&mut self, f: &LeFloats, i: usize, blocks: usize) {
        #[cfg(target_arch = "x86_64")]
        return sse2_calls::box_add(self, f, i, blocks);
        #[cfg(not(target_arch = "x86_64"))]
        self.add_portable(f, i, blocks);
    }

    #[cfg(any(test, not(target_arch = "x86_64")))]
    #[inline(always)]
    fn add_portable(&mut self, f: &LeFloats, i: usize, blocks: usize) {
        for q in 0..blocks {
            let blk = f.block::<48>(3 * (i + K * q));
            for v in 0..3 {
                let p = v_at(blk, 16 * v);
                self.lo[v] = vmin(p, self.lo[v]);
                self.hi[v] = vmax(p, self.hi[v]);
            }
        }
    }

    /// [`BoxLanes::add_portable`] in SSE2 (`MINPS`, `MAXPS`: [`vmin`], [`vmax`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "sse2")]
    fn add_sse2(&mut self, f: &LeFloats, i: usize, blocks: usize) {
        use std::arch::x86_64::*;
        let mut lo: [__m128; 3] = bytemuck::cast(self.lo);
        let mut hi: [__m128; 3] = bytemuck::cast(self.hi);
        for q in 0..blocks {
            let blk = f.block::<48>(3 * (i + K * q));
            for v in 0..3 {
                let p = ld(blk, 16 * v);
                lo[v] = _mm_min_ps(p, lo[v]);
                hi[v] = _mm_max_ps(p, hi[v]);
            }
        }
        self.lo = bytemuck::cast(lo);
        self.hi = bytemuck::cast(hi);
    }
}

/// Blocks of `K` segments from segment `j` (segment `s` joins points `s` and `s + 1`), at
/// most `blocks` of them, while each has only positive finite lengths: their lengths and
/// cosines, each segment's predecessor taken to be the one before it (the first one's:
/// `prev`, `prev_len`; with none yet, 0/0 = NaN, which the minimum skips), into `lanes`.
/// Stops before the first block with a length that is zero or
/// not finite (which the end mark of a streamline makes: its x is not finite), and returns
/// how many blocks were taken and the last segment taken (with its length).
#[inline(always)]
fn window_f32le(
    f: &LeFloats,
    j: usize,
    blocks: usize,
    prev: ([f32; 3], f32),
    lanes: &mut WindowLanes,
) -> (usize, ([f32; 3], f32)) {
    #[cfg(target_arch = "x86_64")]
    return sse2_calls::window_f32le(f, j, blocks, prev, lanes);
    #[cfg(not(target_arch = "x86_64"))]
    return window_f32le_portable(f, j, blocks, prev, lanes);
}

/// [`window_f32le_portable`] in SSE2 instructions, which every x86_64 has (so the intrinsics
/// are safe to call): the same IEEE operations on the same lanes, so the same floats
/// (`MINPS a, b` is `a < b ? a : b`, [`vmin`]; `MAXPS` likewise [`vmax`]). The compiler does
/// not find this form itself from the portable code: it builds the lanes one float at a time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn window_f32le_sse2(
    f: &LeFloats,
    j: usize,
    blocks: usize,
    prev: ([f32; 3], f32),
    lanes: &mut WindowLanes,
) -> (usize, ([f32; 3], f32)) {
    use std::arch::x86_64::*;
    let shift = |p, v| shift_sse2(p, v);
    let lane3 = |v: __m128| bytemuck::cast::<__m128, V>(v)[K - 1];
    let ([x, y, z], l) = prev;
    let (mut px, mut py, mut pz, mut pl) = (
        _mm_set1_ps(x),
        _mm_set1_ps(y),
        _mm_set1_ps(z),
        _mm_set1_ps(l),
    );
    let mut mn: __m128 = bytemuck::cast(lanes.mn);
    let mut mx: __m128 = bytemuck::cast(lanes.mx);
    let mut cs: __m128 = bytemuck::cast(lanes.cos);
    let mut s01: __m128d = bytemuck::cast([lanes.sum[0], lanes.sum[1]]);
    let mut s23: __m128d = bytemuck::cast([lanes.sum[2], lanes.sum[3]]);
    let (zero, inf) = (_mm_setzero_ps(), _mm_set1_ps(f32::INFINITY));
    let mut taken = blocks;
    for q in 0..blocks {
        let s = j + K * q;
        // Points s..s + K + 1: `a` from point s, `b` (the block's end points) from s + 1.
        let blk = f.block::<{ 12 * (K + 1) }>(3 * s);
        let [a0, a1, a2] = [ld(blk, 0), ld(blk, 16), ld(blk, 32)];
        let [b0, b1, b2] = [ld(blk, 12), ld(blk, 28), ld(blk, 44)];
        // da = [x0 y0 z0 x1], db = [y1 z1 x2 y2], dc = [z2 x3 y3 z3] to x, y and z lanes.
        let (da, db, dc) = (_mm_sub_ps(b0, a0), _mm_sub_ps(b1, a1), _mm_sub_ps(b2, a2));
        let t = _mm_shuffle_ps::<{ shuf(2, 1, 3, 2) }>(db, dc); // x2 y2 x3 y3
        let u = _mm_shuffle_ps::<{ shuf(1, 0, 2, 1) }>(da, db); // y0 z0 y1 z1
        let v = _mm_shuffle_ps::<{ shuf(3, 0, 3, 0) }>(dc, dc); // z2 z3 z2 z3
        let dx = _mm_shuffle_ps::<{ shuf(2, 0, 3, 0) }>(da, t);
        let dy = _mm_shuffle_ps::<{ shuf(3, 1, 2, 0) }>(u, t);
        let dz = _mm_shuffle_ps::<{ shuf(1, 0, 3, 1) }>(u, v);
        let sq = _mm_add_ps(
            _mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy)),
            _mm_mul_ps(dz, dz),
        );
        let len = _mm_sqrt_ps(sq);
        let good = _mm_and_ps(_mm_cmpgt_ps(len, zero), _mm_cmplt_ps(len, inf));
        if _mm_movemask_ps(good) != 0b1111 {
            taken = q;
            break;
        }
        let (qx, qy, qz, ql) = (shift(px, dx), shift(py, dy), shift(pz, dz), shift(pl, len));
        let dot = _mm_add_ps(
            _mm_add_ps(_mm_mul_ps(dx, qx), _mm_mul_ps(dy, qy)),
            _mm_mul_ps(dz, qz),
        );
        let c = _mm_div_ps(dot, _mm_mul_ps(len, ql));
        mn = _mm_min_ps(len, mn);
        mx = _mm_max_ps(len, mx);
        cs = _mm_min_ps(c, cs);
        s01 = _mm_add_pd(s01, _mm_cvtps_pd(len));
        s23 = _mm_add_pd(s23, _mm_cvtps_pd(_mm_movehl_ps(len, len)));
        (px, py, pz, pl) = (dx, dy, dz, len);
    }
    lanes.mn = bytemuck::cast(mn);
    lanes.mx = bytemuck::cast(mx);
    lanes.cos = bytemuck::cast(cs);
    let (s01, s23): ([f64; 2], [f64; 2]) = (bytemuck::cast(s01), bytemuck::cast(s23));
    lanes.sum = [s01[0], s01[1], s23[0], s23[1]];
    (taken, ([lane3(px), lane3(py), lane3(pz)], lane3(pl)))
}

/// [`window_f32le`] as written for any target: the definition the SSE2 one is tested against.
#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn window_f32le_portable(
    f: &LeFloats,
    j: usize,
    blocks: usize,
    prev: ([f32; 3], f32),
    lanes: &mut WindowLanes,
) -> (usize, ([f32; 3], f32)) {
    let ([mut px, mut py, mut pz], mut pl) = prev;
    for q in 0..blocks {
        let s = j + K * q;
        // Points s..s + K + 1.
        let blk = f.block::<{ 12 * (K + 1) }>(3 * s);
        let [a0, a1, a2] = [v_at(blk, 0), v_at(blk, 16), v_at(blk, 32)];
        let [b0, b1, b2] = [v_at(blk, 12), v_at(blk, 28), v_at(blk, 44)];
        let (da, db, dc) = (vsub(b0, a0), vsub(b1, a1), vsub(b2, a2));
        let dx = [da[0], da[3], db[2], dc[1]];
        let dy = [da[1], db[0], db[3], dc[2]];
        let dz = [da[2], db[1], dc[0], dc[3]];
        let len = lengths(dx, dy, dz);
        let mut good = true;
        for k in 0..K {
            good &= (len[k] > 0.0) & (len[k] < f32::INFINITY);
        }
        if !good {
            return (q, ([px, py, pz], pl));
        }
        let (qx, qy, qz) = (shift_in(px, dx), shift_in(py, dy), shift_in(pz, dz));
        let dot = vadd(vadd(vmul(dx, qx), vmul(dy, qy)), vmul(dz, qz));
        let c = vdiv(dot, vmul(len, shift_in(pl, len)));
        lanes.mn = vmin(len, lanes.mn);
        lanes.mx = vmax(len, lanes.mx);
        lanes.cos = vmin(c, lanes.cos);
        for k in 0..K {
            lanes.sum[k] += len[k] as f64;
        }
        (px, py, pz, pl) = (dx[K - 1], dy[K - 1], dz[K - 1], len[K - 1]);
    }
    (blocks, ([px, py, pz], pl))
}

/// [`fiber`] for Float32LE `.tck` triplets (`b`: from the streamline's first point to the
/// end of the data, `avail` triplets), the common case, in one pass over the streamline that
/// finds its end on the way.
///
/// It computes what the pass over a streamline of known length `n` would: its bounding box
/// (points `1..` in blocks of `K` into [`BoxLanes`], the last `(n - 1) % K` and the first one
/// by one); its segments in windows of `W` from segment 0 (the last window: the whole blocks
/// left), each window's lanes ([`window_f32le`]) taken when all its lengths are positive and
/// finite, the window otherwise done again one segment at a time exactly as [`Stats::add`];
/// the last `(n - 1) % K` segments one at a time. Lengths and cosines are `add`'s floats; the
/// sum is grouped by window and lane (see [`fiber`]). `n` is found where a block with a zero
/// or non-finite length stops a window (the end mark gives its segment a non-finite length):
/// the points before it are finite, so from there on `n` is known and bounds the windows.
#[inline(always)]
fn fiber_f32le(b: &[u8], avail: usize) -> (usize, Option<Fiber>) {
    if avail == 0 {
        return (0, None);
    }
    let f = LeFloats(&b[..12 * avail]);
    let first = f.point(0);
    if !first[0].is_finite() {
        return (0, None);
    }
    let (mut lo, mut hi) = (first, first);
    let mut w = Walk::new();
    let mut sum = 0f64;
    let mut bbox = BoxLanes {
        lo: [[f32::INFINITY; K]; 3],
        hi: [[f32::NEG_INFINITY; K]; 3],
    };
    // Points known to be in the streamline: `avail` until its end is found.
    let mut n: Option<usize> = None;
    let mut j = 0;
    loop {
        let points = n.unwrap_or(avail);
        let mut m = (points - 1 - j).min(W) / K * K;
        if m == 0 {
            break;
        }
        let mut lanes = WindowLanes {
            mn: [f32::INFINITY; K],
            mx: [0f32; K],
            cos: [1f32; K],
            sum: [0f64; K],
        };
        let (done, last) = window_f32le(&f, j, m / K, (w.prev, w.prev_len), &mut lanes);
        if n.is_none() && done * K < m {
            // Points up to j + K * done have finite coordinates; the end is after them.
            let p = j + K * done + 1;
            let end = p + count_points_f32le(&LeFloats(&b[12 * p..12 * avail]), avail - p);
            n = Some(end);
            m = (end - 1 - j).min(W) / K * K;
        }
        if done * K == m {
            if m > 0 {
                for k in 0..K {
                    w.mn = w.mn.min(lanes.mn[k]);
                    w.mx = w.mx.max(lanes.mx[k]);
                    w.min_cos = w.min_cos.min(lanes.cos[k]);
                }
                sum += (lanes.sum[0] + lanes.sum[1]) + (lanes.sum[2] + lanes.sum[3]);
                w.angles += if w.prev_len > 0.0 { m } else { m - 1 } as u64;
                (w.prev, w.prev_len) = last;
            }
        } else {
            // A zero or non-finite length in the window: its segments one at a time.
            segments_f32le(&f, j..j + m, &mut w, &mut sum);
        }
        // The segments' end points, j + 1..j + m + 1, into the bounding box by block.
        bbox.add(&f, j + 1, m / K);
        j += m;
    }
    let n = match n {
        Some(n) => n,
        None => j + 1 + count_points_f32le(&LeFloats(&b[12 * (j + 1)..12 * avail]), avail - j - 1),
    };
    // Segments j.. and their end points: fewer than K.
    segments_f32le(&f, j..n - 1, &mut w, &mut sum);
    for i in j + 1..n {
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
            let (l, h) = (bbox.lo[v][k], bbox.hi[v][k]);
            lo[c] = if l < lo[c] { l } else { lo[c] };
            hi[c] = if h > hi[c] { h } else { hi[c] };
        }
    }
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
#[cfg(any(test, not(target_arch = "x86_64")))]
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
            DataType::F32Le => fiber(&F32Le(rest), avail, None),
            DataType::F32Be => fiber(&F32Be(rest), avail, None),
            DataType::F64Le => fiber(&F64Le(rest), avail, None),
            DataType::F64Be => fiber(&F64Be(rest), avail, None),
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
    // Plain little-endian triplets under a flip-and-shift affine: most blocks read directly.
    let flip_shift = if cfg!(target_endian = "little") && !h.be && stride == 12 {
        FlipShift::of(&h.to_rasmm)
    } else {
        None
    };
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
        let fast = flip_shift.map(|(sign, shift)| FlipShift {
            b: LeFloats(body),
            sign,
            shift,
        });
        let (got, f) = fiber(&p, m, fast.as_ref());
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

/// This crate's only `unsafe` besides the memory map: the calls of the SSE2 kernels above.
/// They are `#[target_feature(enable = "sse2")]` functions, so that the intrinsics in them are
/// safe to call, and Rust lets only `unsafe` code call such a function from one without the
/// attribute, even though every x86_64 processor has SSE2.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod sse2_calls {
    use super::*;

    #[inline(always)]
    pub(super) fn fiber<P: Points>(
        p: &P,
        avail: usize,
        fast: Option<&FlipShift>,
    ) -> (usize, Option<Fiber>) {
        // SAFETY: SSE2 is part of x86_64 itself: every x86_64 processor has it.
        unsafe { fiber_sse2(p, avail, fast) }
    }

    #[inline(always)]
    pub(super) fn box_add(b: &mut BoxLanes, f: &LeFloats, i: usize, blocks: usize) {
        // SAFETY: as in `fiber`.
        unsafe { b.add_sse2(f, i, blocks) }
    }

    #[inline(always)]
    pub(super) fn window_f32le(
        f: &LeFloats,
        j: usize,
        blocks: usize,
        prev: ([f32; 3], f32),
        lanes: &mut WindowLanes,
    ) -> (usize, ([f32; 3], f32)) {
        // SAFETY: as in `fiber`.
        unsafe { window_f32le_sse2(f, j, blocks, prev, lanes) }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    //! The SSE2 passes against the portable ones they transcribe, float for float (the file
    //! tests in `tests/stats.rs` check both against the reader).
    use super::*;

    fn rnd(s: &mut u64) -> u64 {
        *s ^= *s << 13;
        *s ^= *s >> 7;
        *s ^= *s << 17;
        *s
    }

    /// Points of a walk with repeated points, zeros of both signs, NaN and infinite
    /// coordinates, and values far above and below the shifts, each as 12 bytes.
    fn triplets(s: &mut u64, n: usize) -> Vec<u8> {
        let mut p = [1.5f32, -2.25, 3.0];
        let mut out = Vec::new();
        for _ in 0..n {
            match rnd(s) % 64 {
                0 => {}
                1 => p = [0.0, -0.0, 0.0],
                2 => p[(rnd(s) % 3) as usize] = f32::NAN,
                3 => p[(rnd(s) % 3) as usize] = f32::INFINITY,
                4 => p = [1e-30, -3e-38, 7e30],
                5 => p = [32.5, 24.5, 20.5],
                _ => {
                    for c in &mut p {
                        if !c.is_finite() {
                            *c = 0.0;
                        }
                        *c += ((rnd(s) % 2001) as f32 - 1000.0) / 1000.0;
                    }
                }
            }
            for c in p {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out
    }

    /// Bits of a float, every NaN as one (the sign of a NaN is not kept by the arithmetic).
    fn b32(x: f32) -> u64 {
        if x.is_nan() {
            u64::MAX
        } else {
            x.to_bits() as u64
        }
    }
    fn b64(x: f64) -> u64 {
        if x.is_nan() {
            u64::MAX
        } else {
            x.to_bits()
        }
    }

    fn bits(r: (usize, Option<Fiber>)) -> (usize, Option<Vec<u64>>) {
        let f = r.1.map(|f| {
            let mut v: Vec<u64> = f.lo.iter().chain(&f.hi).map(|&x| b32(x)).collect();
            v.extend([b64(f.sum), b32(f.mn), b32(f.mx)]);
            // min_cos may be either zero where both occur (`f32::min` leaves it open).
            v.extend([b32(f.min_cos + 0.0), f.angles]);
            v
        });
        (r.0, f)
    }

    #[test]
    fn sse2_fiber_is_the_portable_one() {
        let mut s = 0x2545_F491_4F6C_DD1Du64;
        let affines: [Mat4; 3] = [
            [
                [1.0, 0.0, 0.0, -32.5],
                [0.0, -1.0, 0.0, 24.5],
                [0.0, 0.0, 1.0, -20.5],
                [0.0, 0.0, 0.0, 1.0],
            ],
            [
                [0.5, 0.1, 0.0, 3.0],
                [0.0, 2.0, 0.0, -1.0],
                [0.2, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
            crate::space::IDENTITY,
        ];
        for round in 0..3000 {
            let n = (rnd(&mut s) % 70) as usize;
            let b = triplets(&mut s, n);
            let a = &affines[round % 3];
            let p = TrkPoints {
                b: &b,
                stride: 12,
                be: false,
                a,
            };
            let want = bits(fiber_portable(&p, n));
            assert_eq!(bits(fiber(&p, n, None)), want, "round {round}");
            if let Some((sign, shift)) = FlipShift::of(a) {
                let fs = FlipShift {
                    b: LeFloats(&b),
                    sign,
                    shift,
                };
                assert_eq!(
                    bits(fiber(&p, n, Some(&fs))),
                    want,
                    "round {round} (flip-shift)"
                );
            }
            let be: Vec<u8> = b
                .chunks_exact(4)
                .flat_map(|c| [c[3], c[2], c[1], c[0]])
                .collect();
            let want = bits(fiber_portable(&F32Be(&be), n));
            assert_eq!(
                bits(fiber(&F32Be(&be), n, None)),
                want,
                "round {round} (Float32BE)"
            );
        }
        assert!(FlipShift::of(&affines[0]).is_some());
        assert!(FlipShift::of(&affines[1]).is_none() && FlipShift::of(&affines[2]).is_none());
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn sse2_window_is_the_portable_one() {
        let mut s = 0x9E37_79B9_7F4A_7C15u64;
        for round in 0..3000 {
            let n = 1 + (rnd(&mut s) % 300) as usize;
            let b = triplets(&mut s, n);
            let f = LeFloats(&b);
            let j = (rnd(&mut s) % 8) as usize;
            let blocks = (n.saturating_sub(j + 1)) / K;
            let prev = ([0.25, -0.5, 0.0], if round % 2 == 0 { 0.0 } else { 0.56 });
            let run = |sse: bool| {
                let mut lanes = WindowLanes {
                    mn: [f32::INFINITY; K],
                    mx: [0.0; K],
                    cos: [1.0; K],
                    sum: [0.0; K],
                };
                let mut bbox = BoxLanes {
                    lo: [[f32::INFINITY; K]; 3],
                    hi: [[f32::NEG_INFINITY; K]; 3],
                };
                let r = if sse {
                    bbox.add(&f, j + 1, blocks);
                    window_f32le(&f, j, blocks, prev, &mut lanes)
                } else {
                    bbox.add_portable(&f, j + 1, blocks);
                    window_f32le_portable(&f, j, blocks, prev, &mut lanes)
                };
                let mut v: Vec<u64> = [lanes.mn, lanes.mx, lanes.cos]
                    .concat()
                    .into_iter()
                    .map(b32)
                    .collect();
                v.extend(
                    bbox.lo
                        .concat()
                        .into_iter()
                        .chain(bbox.hi.concat())
                        .map(b32),
                );
                v.extend(r.1 .0.into_iter().chain([r.1 .1]).map(b32));
                (r.0, v, lanes.sum.map(b64))
            };
            assert_eq!(run(true), run(false), "round {round}");
        }
    }
}
