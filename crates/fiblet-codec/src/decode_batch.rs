//! The f32 sequential decoder, batched: `W` blocks decode in lock-step in structure-of-arrays
//! form (one `[f32; W]` per frame element, offset and point component), so that each line of
//! arithmetic is one vector operation over the blocks. Every lane does exactly the float
//! operations of [`crate::decode::decode_block_seq`] followed by `to_mm`, in the same order
//! (no fused multiply-add: Rust does not contract), so the output is bit-identical to the
//! per-block reference; `tests/batch_decode.rs` checks this on random tractograms.
//!
//! Blocks are gathered in windows of [`WINDOW`] (in stream order, checked as they are read),
//! sorted by point count inside the window so that a batch holds blocks of equal or nearly equal
//! length (the shorter lanes of a batch run on with code 0, and their extra points are dropped),
//! decoded into a window buffer and appended to the output: the output is never zero-filled
//! first on one thread.

use crate::decode::{
    check_block, check_table, dequant, parse_block, BlockInfo, DecodeTables, Row, RowLut, GROUP,
};
use crate::{
    check_points_per_fiblet, CodecError, FiberEntry, Mode, StreamHeader, PAPER_FRAME_VECTOR,
};
use rayon::prelude::*;

/// Blocks per batch: one SSE vector (with W = 8 and -C target-cpu=native, LLVM turned the
/// table loads into gathers and ran 3x slower).
pub(crate) const W: usize = 4;

/// Blocks gathered, sorted by count and decoded together.
const WINDOW: usize = 64;

/// Longest block (points) and its number of codes.
const MAX_POINTS: usize = crate::MAX_POINTS_PER_FIBLET as usize;
const MAX_CODES: usize = MAX_POINTS - 2;

#[derive(Clone, Copy)]
struct Job {
    block: usize,
    info: BlockInfo,
    cap: usize,
    step: f32,
    /// First point in the window buffer.
    pos: usize,
}

struct Ctx<'a> {
    h: &'a StreamHeader,
    blocks: &'a [u32],
    fibers: &'a [FiberEntry],
    tables: &'a DecodeTables,
    luts: Vec<&'a RowLut>,
    origin: [f32; 3],
    scale: f32,
}

/// [`crate::decode_sequential`]: checks the stream, then decodes it batched.
pub(crate) fn decode_sequential_batched(
    h: &StreamHeader,
    blocks: &[u32],
    fibers: &[FiberEntry],
) -> Result<(Vec<[f32; 3]>, Vec<u64>), CodecError> {
    check_points_per_fiblet(h.points_per_fiblet)?;
    let tables = DecodeTables::new(h)?;
    let luts: Vec<&RowLut> = tables.rows.iter().map(|r| &**r).collect();
    let offsets = check_table(h, blocks, fibers)?;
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
    if fibers.len() <= GROUP || rayon::current_num_threads() <= 1 {
        // one thread: append window after window (no zero fill)
        let mut points = Vec::with_capacity(total);
        decode_fibers(&ctx, 0, fibers.len(), &mut |s| points.extend_from_slice(s))?;
        return Ok((points, offsets));
    }
    // several threads: one output slice per group of fibers (the split depends on the data only)
    let mut points = vec![[0.0f32; 3]; total];
    let mut parts: Vec<(usize, &mut [[f32; 3]])> = Vec::new();
    let mut rest: &mut [[f32; 3]] = &mut points;
    for g in (0..fibers.len()).step_by(GROUP) {
        let end = (g + GROUP).min(fibers.len());
        let len = (offsets[end] - offsets[g]) as usize;
        let (a, b) = rest.split_at_mut(len);
        parts.push((g, a));
        rest = b;
    }
    parts.into_par_iter().try_for_each(|(g, out)| {
        let end = (g + GROUP).min(fibers.len());
        let mut at = 0usize;
        decode_fibers(&ctx, g, end, &mut |s| {
            out[at..at + s.len()].copy_from_slice(s);
            at += s.len();
        })
    })?;
    Ok((points, offsets))
}

/// Decodes fibers `first..end`, handing the points to `sink` in stream order.
fn decode_fibers(
    ctx: &Ctx,
    first: usize,
    end: usize,
    sink: &mut dyn FnMut(&[[f32; 3]]),
) -> Result<(), CodecError> {
    let n = ctx.h.points_per_fiblet as usize;
    let words = ctx.h.block_words as usize;
    let mut win = vec![[0.0f32; 3]; WINDOW * n];
    let mut jobs: Vec<Job> = Vec::with_capacity(WINDOW);
    let mut wpos = 0usize;
    let mut sc = Scratch::new();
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
                pos: wpos,
            });
            wpos += expect;
            if jobs.len() == WINDOW {
                run_window(ctx, &mut jobs, &mut win, &mut sc);
                sink(&win[..wpos]);
                jobs.clear();
                wpos = 0;
            }
        }
    }
    if !jobs.is_empty() {
        run_window(ctx, &mut jobs, &mut win, &mut sc);
        sink(&win[..wpos]);
    }
    Ok(())
}

fn run_window(ctx: &Ctx, jobs: &mut [Job], win: &mut [[f32; 3]], sc: &mut Scratch) {
    // longest first: a batch's lanes have (nearly) equal counts
    jobs.sort_unstable_by_key(|j| std::cmp::Reverse(j.info.count));
    for batch in jobs.chunks(W) {
        run_batch(ctx, batch, win, sc);
    }
}

type V = [f32; W];

#[inline(always)]
fn vmap(f: impl Fn(usize) -> f32) -> V {
    std::array::from_fn(f)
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
    [0, 1, 2].map(|k| vmap(|l| a[k][l] * s[l]))
}

/// [`crate::decode::anchor_frame`] on every lane, branches turned into per-lane selects (both
/// sides computed, each with the scalar code's operations).
#[inline(always)]
fn anchor_frames(mode: Mode, p0: &[V; 3], p1: &[V; 3]) -> [V; 9] {
    let d = [0, 1, 2].map(|k| vmap(|l| p1[k][l] - p0[k][l]));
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
            let b = [0, 1, 2].map(|k| vsel(&ok, &b1[k], &b2[k]));
            let bl = vsel(&ok, &bl1, &bl2);
            let b = vscale(&b, &vinvlen(&bl));
            let e = vcross(&a, &b);
            let e = vscale(&e, &vinvlen(&vdot(&e, &e)));
            [a[0], b[0], e[0], a[1], b[1], e[1], a[2], b[2], e[2]]
        }
        Mode::Best => {
            let neg: [bool; W] = std::array::from_fn(|l| a[0][l] < 0.0);
            let b = [0, 1, 2].map(|k| vsel(&neg, &vmap(|l| 0.0 - a[k][l]), &a[k]));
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

/// Per-batch buffers, reused: each step's points, `[step][component][lane]`.
pub(crate) struct Scratch {
    res: Box<[[V; 3]; MAX_CODES]>,
}

impl Scratch {
    fn new() -> Scratch {
        Scratch {
            res: Box::new([[[0.0; W]; 3]; MAX_CODES]),
        }
    }
}

/// Transposes four lanes' 4-float parts into four vectors `[element][lane]`, staged as
/// unpack-low/high and move-low/high shuffles.
#[inline(always)]
fn transpose4(a: [f32; 4], b: [f32; 4], c: [f32; 4], d: [f32; 4]) -> [[f32; 4]; 4] {
    let t0 = [a[0], b[0], a[1], b[1]];
    let t1 = [c[0], d[0], c[1], d[1]];
    let t2 = [a[2], b[2], a[3], b[3]];
    let t3 = [c[2], d[2], c[3], d[3]];
    [
        [t0[0], t0[1], t1[0], t1[1]],
        [t0[2], t0[3], t1[2], t1[3]],
        [t2[0], t2[1], t3[0], t3[1]],
        [t2[2], t2[3], t3[2], t3[3]],
    ]
}

/// Decodes up to `W` blocks (sorted by count, longest first) into `win`.
fn run_batch(ctx: &Ctx, batch: &[Job], win: &mut [[f32; 3]], sc: &mut Scratch) {
    let words = ctx.h.block_words as usize;
    let mut p0 = [[0.0f32; W]; 3];
    let mut p1 = [[0.0f32; W]; 3];
    let mut st = [0.0f32; W];
    let mut luts: [&RowLut; W] = [ctx.luts[0]; W];
    // block bytes 16.. of each lane: codes are bytes 18.. (16, 17 are meta and spare); lanes
    // past a block's count read zeros (code 0, a valid entry) and their points are dropped
    let mut bytes = [[0u8; MAX_POINTS + 4]; W];
    let mut maxc = 0usize;
    for (l, jb) in batch.iter().enumerate() {
        let a = dequant::<f32>(jb.info.q0);
        let b = dequant::<f32>(jb.info.q1);
        for k in 0..3 {
            p0[k][l] = a[k];
            p1[k][l] = b[k];
        }
        st[l] = jb.step;
        luts[l] = ctx.luts[jb.cap];
        maxc = maxc.max(jb.info.count);
        let w = &ctx.blocks[jb.block * words + 4..(jb.block + 1) * words];
        for (d, s) in bytes[l].chunks_exact_mut(4).zip(w) {
            d.copy_from_slice(&s.to_le_bytes());
        }
        // bytes of the block past its count are not codes of this block
        for b in bytes[l].iter_mut().skip(jb.info.count) {
            *b = 0;
        }
    }
    let (origin, scale) = (ctx.origin, ctx.scale);
    let mm = |p: [f32; 3]| {
        [
            origin[0] + scale * p[0],
            origin[1] + scale * p[1],
            origin[2] + scale * p[2],
        ]
    };
    for (l, jb) in batch.iter().enumerate() {
        win[jb.pos] = mm([p0[0][l], p0[1][l], p0[2][l]]);
        if jb.info.count >= 2 {
            win[jb.pos + 1] = mm([p1[0][l], p1[1][l], p1[2][l]]);
        }
    }
    let steps = maxc.saturating_sub(2);
    if steps == 0 {
        return;
    }
    let mut g = anchor_frames(ctx.h.mode, &p0, &p1);
    let mut o = [[0.0f32; W]; 3];
    for (j, r) in sc.res.iter_mut().enumerate().take(steps) {
        let mut m = [[0.0f32; W]; 9];
        for q in 0..W / 4 {
            let e: [&[Row; 3]; 4] =
                std::array::from_fn(|i| &luts[4 * q + i][bytes[4 * q + i][j + 2] as usize]);
            for part in 0..2 {
                let t = transpose4(e[0][part].0, e[1][part].0, e[2][part].0, e[3][part].0);
                for (k, v) in t.iter().enumerate() {
                    m[4 * part + k][4 * q..4 * q + 4].copy_from_slice(v);
                }
            }
            let last = [e[0][2].0[0], e[1][2].0[0], e[2][2].0[0], e[3][2].0[0]];
            m[8][4 * q..4 * q + 4].copy_from_slice(&last);
        }
        g = step(&g, &m);
        for i in 0..3 {
            for l in 0..W {
                o[i][l] += st[l] * g[3 * i][l];
            }
        }
        for i in 0..3 {
            for l in 0..W {
                r[i][l] = origin[i] + scale * (p1[i][l] + o[i][l]);
            }
        }
    }
    for (l, jb) in batch.iter().enumerate() {
        let n = jb.info.count;
        if n < 3 {
            continue;
        }
        for (d, r) in win[jb.pos + 2..jb.pos + n].iter_mut().zip(sc.res.iter()) {
            *d = [r[0][l], r[1][l], r[2][l]];
        }
    }
}

/// `g · m` per lane, [`crate::decode::matmul`]'s order.
#[inline(always)]
fn step(g: &[V; 9], m: &[V; 9]) -> [V; 9] {
    let mut n = [[0.0f32; W]; 9];
    for r in 0..3 {
        for c in 0..3 {
            for l in 0..W {
                n[3 * r + c][l] = (g[3 * r][l] * m[c][l] + g[3 * r + 1][l] * m[3 + c][l])
                    + g[3 * r + 2][l] * m[6 + c][l];
            }
        }
    }
    n
}
