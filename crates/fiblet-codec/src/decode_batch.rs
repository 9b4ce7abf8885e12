//! The f32 sequential decoder. Each block runs on its own with the frame held as three column
//! vectors (4-float, the fourth lane unused): a step `g · M[code]` is nine vector products of a
//! column by a table splat plus six sums (each table entry is stored as nine splats, so the
//! loads are contiguous: no gathers), then `o += step · g[.][0]` and the point in mm. Two
//! blocks are interleaved in one loop body: two independent dependency chains (three or four
//! spill the 16 SSE registers and ran slower). Every element gets exactly the float operations of
//! [`crate::decode::decode_block_seq`] followed by `to_mm`, in the same order (no fused
//! multiply-add: Rust does not contract), so the output is bit-identical to the per-block
//! reference; `tests/batch_decode.rs` checks this on random tractograms.
//!
//! Blocks are gathered in windows of [`WINDOW`] (in stream order, checked as they are read),
//! sorted by point count inside the window so that a pair holds blocks of equal or nearly equal
//! length (the longer one finishes alone), in batches of [`W`] whose anchor frames are computed
//! together in structure-of-arrays form, and decoded straight into the output; on one thread the
//! output grows window by window (zeroed while the window is in cache, then written once).

use crate::decode::{
    check_block, check_table_range, parse_block, split_per_group, BlockInfo, DecodeTables,
    SplatLut, GROUP, V4,
};
use crate::{
    check_points_per_fiblet, CodecError, FiberEntry, Mode, StreamHeader, ANCHOR_SCALE,
    PAPER_FRAME_VECTOR,
};
use rayon::prelude::*;
use std::ops::Range;

/// Blocks per batch: their anchor frames are one SSE vector; they decode as two pairs.
pub(crate) const W: usize = 4;

/// Blocks gathered, sorted by count and decoded together.
const WINDOW: usize = 64;

/// Longest block (points).
const MAX_POINTS: usize = crate::MAX_POINTS_PER_FIBLET as usize;

#[derive(Clone, Copy)]
struct Job {
    block: usize,
    info: BlockInfo,
    cap: usize,
    step: f32,
    /// First point in the window.
    pos: usize,
}

struct Ctx<'a> {
    h: &'a StreamHeader,
    blocks: &'a [u32],
    fibers: &'a [FiberEntry],
    tables: &'a DecodeTables,
    luts: Vec<&'a SplatLut>,
    origin: [f32; 3],
    scale: f32,
}

/// [`crate::decode_sequential_into`]: checks the fibers of `range`, then decodes them batched
/// into `points` (reusing its allocation) and their offsets into `offsets`.
pub(crate) fn decode_range_into(
    h: &StreamHeader,
    blocks: &[u32],
    fibers: &[FiberEntry],
    range: Range<usize>,
    points: &mut Vec<[f32; 3]>,
    offsets: &mut Vec<u64>,
) -> Result<(), CodecError> {
    check_points_per_fiblet(h.points_per_fiblet)?;
    if range.start > range.end || range.end > fibers.len() {
        return Err(CodecError::Parameter(format!(
            "fiber range {}..{} is not inside the table of {} fibers",
            range.start,
            range.end,
            fibers.len()
        )));
    }
    let tables = DecodeTables::new(h)?;
    let luts: Vec<&SplatLut> = tables.splats.iter().map(|r| &**r).collect();
    check_table_range(h, blocks, fibers, range.clone(), offsets)?;
    let total = offsets[offsets.len() - 1] as usize;
    let ctx = Ctx {
        h,
        blocks,
        fibers,
        tables: &tables,
        luts,
        origin: h.box_transform.origin_mm,
        scale: h.box_transform.scale_mm,
    };
    // a buffer that already holds enough points is overwritten (no zeroing); a new one grows
    // window by window (zeroed while the window is in cache) on one thread
    let reuse = points.len() >= total;
    points.truncate(total);
    if range.len() <= GROUP || rayon::current_num_threads() <= 1 {
        if reuse {
            decode_fibers(&ctx, range.start, range.end, &mut points.as_mut_slice())?;
        } else {
            points.clear();
            decode_fibers(&ctx, range.start, range.end, points)?;
        }
        return Ok(());
    }
    // several threads: one output slice per group of fibers (the split depends on the data only)
    points.resize(total, [0.0; 3]);
    let parts = split_per_group(points, offsets);
    parts.into_par_iter().try_for_each(|(g, out)| {
        let first = range.start + g;
        let end = (first + GROUP).min(range.end);
        decode_fibers(&ctx, first, end, &mut &mut *out)
    })?;
    Ok(())
}

/// Where a decode writes its points: `window(start, len)` gives points `start..start + len`
/// (flat), for windows in stream order.
trait Output {
    fn window(&mut self, start: usize, len: usize) -> &mut [f32];
}

impl Output for Vec<[f32; 3]> {
    fn window(&mut self, start: usize, len: usize) -> &mut [f32] {
        self.resize(start + len, [0.0; 3]);
        self[start..].as_flattened_mut()
    }
}

impl Output for &mut [[f32; 3]] {
    fn window(&mut self, start: usize, len: usize) -> &mut [f32] {
        self[start..start + len].as_flattened_mut()
    }
}

/// Decodes fibers `first..end` into `out`, window by window (their points in stream order).
fn decode_fibers(
    ctx: &Ctx,
    first: usize,
    end: usize,
    out: &mut impl Output,
) -> Result<(), CodecError> {
    let n = ctx.h.points_per_fiblet as usize;
    let words = ctx.h.block_words as usize;
    let mut jobs: Vec<Job> = Vec::with_capacity(WINDOW);
    // the window's first point, and the next point in the window
    let mut start = 0usize;
    let mut pos = 0usize;
    for (fi, f) in ctx.fibers.iter().enumerate().take(end).skip(first) {
        let nb = f.block_count(ctx.h.points_per_fiblet);
        for bi in 0..nb {
            let block = f.first_block as usize + bi as usize;
            let info = parse_block(
                &ctx.blocks[block * words..(block + 1) * words],
                ctx.h.points_per_fiblet,
            );
            let expect = (f.point_count as usize - bi as usize * n).min(n);
            let cap = check_block(ctx.tables, &info, fi as u64, bi, nb, expect, block as u64)?;
            jobs.push(Job {
                block,
                info,
                cap,
                step: f.step,
                pos,
            });
            pos += expect;
            if jobs.len() == WINDOW {
                run_window(ctx, &mut jobs, out.window(start, pos));
                jobs.clear();
                start += pos;
                pos = 0;
            }
        }
    }
    run_window(ctx, &mut jobs, out.window(start, pos));
    Ok(())
}

fn run_window(ctx: &Ctx, jobs: &mut [Job], out: &mut [f32]) {
    // longest first: a batch's lanes have (nearly) equal counts. Most blocks are full: one
    // pass moves them to the front, and only the shorter ones are sorted.
    let n = ctx.h.points_per_fiblet as usize;
    let mut full = 0;
    for i in 0..jobs.len() {
        if jobs[i].info.count == n {
            jobs.swap(i, full);
            full += 1;
        }
    }
    jobs[full..].sort_unstable_by_key(|j| std::cmp::Reverse(j.info.count));
    for batch in jobs.chunks(W) {
        run_batch(ctx, batch, out);
    }
}

type V = [f32; W];

#[inline(always)]
fn vmap(f: impl Fn(usize) -> f32) -> V {
    std::array::from_fn(f)
}

/// Three lane vectors, `[f(0), f(1), f(2)]`, always inlined (`array::map` of a closure was
/// not, and its result, stored as scalars and read back as vectors, stalled the loads).
#[inline(always)]
fn v3(f: impl Fn(usize) -> V) -> [V; 3] {
    [f(0), f(1), f(2)]
}

#[inline(always)]
fn vsel(c: &[bool; W], a: &V, b: &V) -> V {
    vmap(|l| if c[l] { a[l] } else { b[l] })
}

#[inline(always)]
fn vcross(a: &[V; 3], b: &[V; 3]) -> [V; 3] {
    [
        vmap(|l| a[1][l] * b[2][l] - a[2][l] * b[1][l]),
        vmap(|l| a[2][l] * b[0][l] - a[0][l] * b[2][l]),
        vmap(|l| a[0][l] * b[1][l] - a[1][l] * b[0][l]),
    ]
}

#[inline(always)]
fn vdot(a: &[V; 3], b: &[V; 3]) -> V {
    vmap(|l| (a[0][l] * b[0][l] + a[1][l] * b[1][l]) + a[2][l] * b[2][l])
}

/// `1 / sqrt(x)`, as the scalar decoder computes it (two correctly rounded operations).
#[inline(always)]
fn vinvlen(x: &V) -> V {
    vmap(|l| 1.0 / x[l].sqrt())
}

#[inline(always)]
fn vscale(a: &[V; 3], s: &V) -> [V; 3] {
    v3(|k| vmap(|l| a[k][l] * s[l]))
}

/// [`crate::decode::anchor_frame`] on every lane, branches turned into per-lane selects (both
/// sides computed, each with the scalar code's operations).
#[inline(always)]
fn anchor_frames(mode: Mode, p0: &[V; 3], p1: &[V; 3]) -> [V; 9] {
    let d = v3(|k| vmap(|l| p1[k][l] - p0[k][l]));
    let l2 = vdot(&d, &d);
    let pos: [bool; W] = std::array::from_fn(|l| l2[l] > 0.0);
    let ad = vscale(&d, &vinvlen(&l2));
    let a = [
        vsel(&pos, &ad[0], &[1.0; W]),
        vsel(&pos, &ad[1], &[0.0; W]),
        vsel(&pos, &ad[2], &[0.0; W]),
    ];
    match mode {
        Mode::Paper => {
            let c = PAPER_FRAME_VECTOR.map(|v| [v; W]);
            let b1 = vcross(&a, &c);
            let bl1 = vdot(&b1, &b1);
            let z = [[0.0; W], [0.0; W], [1.0; W]];
            let b2 = vcross(&a, &z);
            let bl2 = vdot(&b2, &b2);
            let eps = 1e-12f64 as f32;
            let ok: [bool; W] = std::array::from_fn(|l| bl1[l] > eps);
            let b = v3(|k| vsel(&ok, &b1[k], &b2[k]));
            let bl = vsel(&ok, &bl1, &bl2);
            let b = vscale(&b, &vinvlen(&bl));
            let e = vcross(&a, &b);
            let e = vscale(&e, &vinvlen(&vdot(&e, &e)));
            [a[0], b[0], e[0], a[1], b[1], e[1], a[2], b[2], e[2]]
        }
        Mode::Best => {
            let neg: [bool; W] = std::array::from_fn(|l| a[0][l] < 0.0);
            let b = v3(|k| vsel(&neg, &vmap(|l| 0.0 - a[k][l]), &a[k]));
            let h = vmap(|l| 1.0 / (1.0 + b[0][l]));
            let yz = vmap(|l| b[1][l] * b[2][l] * h[l]);
            let m = [
                b[0],
                vmap(|l| 0.0 - b[1][l]),
                vmap(|l| 0.0 - b[2][l]),
                b[1],
                vmap(|l| 1.0 - b[1][l] * b[1][l] * h[l]),
                vmap(|l| 0.0 - yz[l]),
                b[2],
                vmap(|l| 0.0 - yz[l]),
                vmap(|l| 1.0 - b[2][l] * b[2][l] * h[l]),
            ];
            let flip = |v: &V| vsel(&neg, &vmap(|l| 0.0 - v[l]), v);
            [
                flip(&m[0]),
                flip(&m[1]),
                m[2],
                flip(&m[3]),
                flip(&m[4]),
                m[5],
                flip(&m[6]),
                flip(&m[7]),
                m[8],
            ]
        }
    }
}

impl std::ops::Add for V4 {
    type Output = V4;
    #[inline(always)]
    fn add(self, b: V4) -> V4 {
        V4(std::array::from_fn(|i| self.0[i] + b.0[i]))
    }
}

impl std::ops::Mul for V4 {
    type Output = V4;
    #[inline(always)]
    fn mul(self, b: V4) -> V4 {
        V4(std::array::from_fn(|i| self.0[i] * b.0[i]))
    }
}

/// One block's decoder state: the frame as three column vectors (the fourth lane is unused),
/// the running offset, and the block's step.
#[derive(Clone, Copy, Default)]
struct Chain {
    g: [V4; 3],
    o: V4,
    st: V4,
}

/// Bytes 16.. of each lane's block: `codes[l][j + 2]` is the code of step j.
type Codes = [[u8; MAX_POINTS + 4]; W];

/// One step of one block: `g = g · M[code]` column by column, in [`crate::decode::matmul`]'s
/// order, `o += step · g[.][0]`; returns `o` (the point in mm, `origin + scale · (p1 + o)`,
/// is made by [`to_mm_pass`] once the block's steps are done: the loop then holds fewer
/// registers and runs fewer operations a point).
#[inline(always)]
fn step(ch: &mut Chain, m: &[V4; 9]) -> V4 {
    let [g0, g1, g2] = ch.g;
    ch.g = [
        (g0 * m[0] + g1 * m[3]) + g2 * m[6],
        (g0 * m[1] + g1 * m[4]) + g2 * m[7],
        (g0 * m[2] + g1 * m[5]) + g2 * m[8],
    ];
    ch.o = ch.o + ch.st * ch.g[0];
    ch.o
}

/// A block's offsets `o` (flat, three floats a point) turned into points in mm in place:
/// `origin + scale · (p1 + o)` per component, the decoder's operations in its order. The
/// pattern of `p1` and `origin` repeats every 12 floats (4 points), which vectorises.
#[inline(always)]
fn to_mm_pass(out: &mut [f32], p1: [f32; 3], origin: [f32; 3], scale: f32) {
    let p12: [f32; 12] = std::array::from_fn(|i| p1[i % 3]);
    let o12: [f32; 12] = std::array::from_fn(|i| origin[i % 3]);
    let mut chunks = out.chunks_exact_mut(12);
    for c in &mut chunks {
        for i in 0..12 {
            c[i] = o12[i] + scale * (p12[i] + c[i]);
        }
    }
    for (i, v) in chunks.into_remainder().iter_mut().enumerate() {
        *v = o12[i] + scale * (p12[i] + *v);
    }
}

/// Steps `from..to` of the blocks of `lanes`, interleaved (independent dependency chains in one
/// loop body), each point stored as four floats: the fourth lands on the block's next point, so
/// `to` is before each block's last step.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn advance<const K: usize>(
    lanes: [usize; K],
    c: &mut [Chain; W],
    luts: &[&SplatLut; W],
    codes: &Codes,
    dst: &mut [&mut [f32]; W],
    from: usize,
    to: usize,
) {
    if from >= to {
        return;
    }
    let mut ch: [Chain; K] = lanes.map(|l| c[l]);
    let lut: [&SplatLut; K] = lanes.map(|l| luts[l]);
    let mut d: [&mut [f32]; K] = lanes.map(|_| Default::default());
    for (dk, &l) in d.iter_mut().zip(&lanes) {
        *dk = std::mem::take(&mut dst[l]);
    }
    // (the bound, clamped to the arrays, lets the compiler drop the index checks)
    for j in from + 2..(to + 2).min(MAX_POINTS + 4) {
        for k in 0..K {
            let p = step(&mut ch[k], &lut[k][codes[lanes[k]][j] as usize]);
            let o = std::mem::take(&mut d[k]);
            o[..4].copy_from_slice(&p.0);
            d[k] = &mut o[3..];
        }
    }
    for ((chk, dk), &l) in ch.into_iter().zip(d).zip(&lanes) {
        c[l] = chk;
        dst[l] = dk;
    }
}

/// Decodes up to `W` blocks (sorted by count, longest first) into `out`.
fn run_batch(ctx: &Ctx, batch: &[Job], out: &mut [f32]) {
    let words = ctx.h.block_words as usize;
    // the anchors dequantised as `dequant` does, in lanes (absent lanes at 0), built in
    // registers: vectors loaded from scalar stores stall
    let q = |l: usize, k: usize, second: bool| {
        batch
            .get(l)
            .map_or(0, |j| if second { j.info.q1[k] } else { j.info.q0[k] }) as f32
    };
    let p0 = v3(|k| vmap(|l| q(l, k, false) * ANCHOR_SCALE));
    let p1 = v3(|k| vmap(|l| q(l, k, true) * ANCHOR_SCALE));
    let mut steps = [0usize; W];
    let mm = |p: [f32; 3]| {
        [
            ctx.origin[0] + ctx.scale * p[0],
            ctx.origin[1] + ctx.scale * p[1],
            ctx.origin[2] + ctx.scale * p[2],
        ]
    };
    for (l, jb) in batch.iter().enumerate() {
        let a = [p0[0][l], p0[1][l], p0[2][l]];
        let b = [p1[0][l], p1[1][l], p1[2][l]];
        steps[l] = jb.info.count.saturating_sub(2);
        let at = 3 * jb.pos;
        out[at..at + 3].copy_from_slice(&mm(a));
        if jb.info.count >= 2 {
            out[at + 3..at + 6].copy_from_slice(&mm(b));
        }
    }
    if steps[0] == 0 {
        return;
    }
    let g = anchor_frames(ctx.h.mode, &p0, &p1);
    let mut c: [Chain; W] = std::array::from_fn(|l| Chain {
        g: [
            V4([g[0][l], g[3][l], g[6][l], 0.0]),
            V4([g[1][l], g[4][l], g[7][l], 0.0]),
            V4([g[2][l], g[5][l], g[8][l], 0.0]),
        ],
        o: V4([0.0; 4]),
        st: V4([batch.get(l).map_or(0.0, |j| j.step); 4]),
    });
    let luts: [&SplatLut; W] = std::array::from_fn(|l| ctx.luts[batch.get(l).map_or(0, |j| j.cap)]);
    let mut codes: Codes = [[0u8; MAX_POINTS + 4]; W];
    for (cd, jb) in codes.iter_mut().zip(batch) {
        let w = &ctx.blocks[jb.block * words + 4..(jb.block + 1) * words];
        for (d, s) in cd.chunks_exact_mut(4).zip(w) {
            d.copy_from_slice(&s.to_le_bytes());
        }
    }
    // each block's points after the anchors, as disjoint slices (taken in stream order)
    let mut dst: [&mut [f32]; W] = Default::default();
    let mut order: [usize; W] = std::array::from_fn(|l| l);
    order[..batch.len()].sort_unstable_by_key(|&l| batch[l].pos);
    let mut rest = &mut *out;
    let mut base = 0usize;
    for &l in &order[..batch.len()] {
        let start = 3 * (batch[l].pos + 2);
        let len = 3 * steps[l];
        if len == 0 {
            continue;
        }
        let (_, r) = std::mem::take(&mut rest).split_at_mut(start - base);
        let (a, r) = r.split_at_mut(len);
        dst[l] = a;
        rest = r;
        base = start + len;
    }
    // lanes in pairs (sorted: 0 and 1 are the longer), each pair to its shorter block's last
    // step, then the longer goes on alone; each block's last step stores three floats
    let last = steps.map(|s| s.saturating_sub(1));
    let (c, dst) = (&mut c, &mut dst);
    for (a, b) in [(0, 1), (2, 3)] {
        advance([a, b], c, &luts, &codes, dst, 0, last[b]);
        advance([a], c, &luts, &codes, dst, last[b], last[a]);
    }
    for l in 0..W {
        if steps[l] > 0 {
            let m = &luts[l][codes[l][last[l] + 2] as usize];
            let p = step(&mut c[l], m);
            dst[l][..3].copy_from_slice(&p.0[..3]);
        }
    }
    for (l, jb) in batch.iter().enumerate() {
        if steps[l] == 0 {
            continue;
        }
        let start = 3 * (jb.pos + 2);
        let p1 = [p1[0][l], p1[1][l], p1[2][l]];
        to_mm_pass(
            &mut out[start..start + 3 * steps[l]],
            p1,
            ctx.origin,
            ctx.scale,
        );
    }
}
