//! Decoders: sequential (the reference order, also simulated by the encoder), parallel-prefix
//! (the GPU subgroup order) and f64. All check what they read and never panic on bad data.

use crate::{
    check_points_per_fiblet, rotation_table, CodecError, FiberEntry, Mode, StreamHeader,
    ANCHOR_SCALE, PAPER_FRAME_VECTOR,
};
use rayon::prelude::*;
use std::ops::{Add, Mul, Sub};
use std::sync::{Arc, Mutex};

/// The float type a decoder runs in (f32 is the bitstream's arithmetic; f64 the reference).
pub(crate) trait Real:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + PartialOrd + Send + Sync
{
    const ZERO: Self;
    const ONE: Self;
    fn from_f32(v: f32) -> Self;
    fn from_f64(v: f64) -> Self;
    fn sqrt(self) -> Self;
    fn recip(self) -> Self;
}

impl Real for f32 {
    const ZERO: f32 = 0.0;
    const ONE: f32 = 1.0;
    fn from_f32(v: f32) -> f32 {
        v
    }
    fn from_f64(v: f64) -> f32 {
        v as f32
    }
    fn sqrt(self) -> f32 {
        f32::sqrt(self)
    }
    fn recip(self) -> f32 {
        1.0 / self
    }
}

impl Real for f64 {
    const ZERO: f64 = 0.0;
    const ONE: f64 = 1.0;
    fn from_f32(v: f32) -> f64 {
        v as f64
    }
    fn from_f64(v: f64) -> f64 {
        v
    }
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    fn recip(self) -> f64 {
        1.0 / self
    }
}

pub(crate) type Mat<F> = [F; 9];

/// (A·B)[r][c] = (A[r][0]·B[0][c] + A[r][1]·B[1][c]) + A[r][2]·B[2][c], no fused multiply-add.
#[inline(always)]
pub(crate) fn matmul<F: Real>(a: &Mat<F>, b: &Mat<F>) -> Mat<F> {
    let mut c = [F::ZERO; 9];
    for r in 0..3 {
        for k in 0..3 {
            c[3 * r + k] = (a[3 * r] * b[k] + a[3 * r + 1] * b[3 + k]) + a[3 * r + 2] * b[6 + k];
        }
    }
    c
}

/// First column of A·B, bit-identical to `matmul(a, b)` column 0.
#[inline(always)]
pub(crate) fn matmul_col0<F: Real>(a: &Mat<F>, b: &Mat<F>) -> [F; 3] {
    let mut c = [F::ZERO; 3];
    for r in 0..3 {
        c[r] = (a[3 * r] * b[0] + a[3 * r + 1] * b[3]) + a[3 * r + 2] * b[6];
    }
    c
}

#[inline(always)]
fn cross<F: Real>(a: [F; 3], b: [F; 3]) -> [F; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline(always)]
fn dot<F: Real>(a: [F; 3], b: [F; 3]) -> F {
    (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]
}

#[inline(always)]
fn scale3<F: Real>(a: [F; 3], s: F) -> [F; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// The first frame of a block, from its two anchors (box units). See docs/bitstream.md §Frames.
pub(crate) fn anchor_frame<F: Real>(mode: Mode, p0: [F; 3], p1: [F; 3]) -> Mat<F> {
    let d = [p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]];
    let l2 = dot(d, d);
    // anchors lie on the 16-bit grid: l2 is 0 or at least one grid step squared
    let a = if l2 > F::ZERO {
        scale3(d, l2.sqrt().recip())
    } else {
        [F::ONE, F::ZERO, F::ZERO]
    };
    match mode {
        Mode::Paper => {
            let c = PAPER_FRAME_VECTOR.map(F::from_f32);
            let mut b = cross(a, c);
            let mut bl2 = dot(b, b);
            if bl2.partial_cmp(&F::from_f64(1e-12)) != Some(std::cmp::Ordering::Greater) {
                // a ∥ C: the reference divides by zero here; z is far from C
                b = cross(a, [F::ZERO, F::ZERO, F::ONE]);
                bl2 = dot(b, b);
            }
            let b = scale3(b, bl2.sqrt().recip());
            let e = cross(a, b);
            let e = scale3(e, dot(e, e).sqrt().recip());
            [a[0], b[0], e[0], a[1], b[1], e[1], a[2], b[2], e[2]]
        }
        Mode::Best => {
            // the minimal rotation X → a is ill-conditioned for a near −X (1 + a.x cancels):
            // there, take the minimal rotation X → −a and turn it by π about its own x axis
            let neg = a[0] < F::ZERO;
            let b = if neg {
                [F::ZERO - a[0], F::ZERO - a[1], F::ZERO - a[2]]
            } else {
                a
            };
            let h = (F::ONE + b[0]).recip();
            let yz = b[1] * b[2] * h;
            let m = [
                b[0],
                F::ZERO - b[1],
                F::ZERO - b[2],
                b[1],
                F::ONE - b[1] * b[1] * h,
                F::ZERO - yz,
                b[2],
                F::ZERO - yz,
                F::ONE - b[2] * b[2] * h,
            ];
            if neg {
                let z = F::ZERO;
                [
                    z - m[0],
                    z - m[1],
                    m[2],
                    z - m[3],
                    z - m[4],
                    m[5],
                    z - m[6],
                    z - m[7],
                    m[8],
                ]
            } else {
                m
            }
        }
    }
}

/// Rotation tables of every cap of a header: `tables[cap][code]`.
#[derive(Clone, Debug)]
pub struct DecodeTables {
    pub(crate) mode: Mode,
    pub(crate) words: usize,
    pub(crate) luts: Vec<Arc<Vec<Mat<f32>>>>,
    /// The same tables as nine splats a code: the sequential decoder's layout.
    pub(crate) splats: Vec<Arc<SplatLut>>,
}

/// Four floats, 16-byte aligned: one SSE register.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(16))]
pub(crate) struct V4(pub [f32; 4]);

/// One cap's rotations by code as splats: `[code][3 * r + c]` holds `M[r][c]` in every lane.
pub(crate) type SplatLut = [[V4; 9]; 256];

fn splat_lut(lut: &[Mat<f32>]) -> Arc<SplatLut> {
    let mut t = [[V4::default(); 9]; 256];
    for (d, m) in t.iter_mut().zip(lut) {
        for (v, &x) in d.iter_mut().zip(m) {
            *v = V4([x; 4]);
        }
    }
    Arc::new(t)
}

/// One cap's tables (256 entries, by code): the bitstream's LUT and its splats.
type CapTables = (Arc<Vec<Mat<f32>>>, Arc<SplatLut>);

/// Mode, cap bits, γ bits.
type TableKey = (Mode, u32, u32);

/// Tables already built in this process, by (mode, cap bits, γ bits). Building the 32 caps of
/// best mode costs about a millisecond (f64 pow, sin, cos per code), as much as decoding
/// 300,000 points; a stream's caps come from a short list, so the cache stays small.
static TABLE_CACHE: Mutex<Vec<(TableKey, CapTables)>> = Mutex::new(Vec::new());
const TABLE_CACHE_MAX: usize = 256;

fn cap_tables(mode: Mode, cap_deg: f32, gamma: f32) -> CapTables {
    let key = (mode, cap_deg.to_bits(), gamma.to_bits());
    // a panic elsewhere while the lock was held leaves the list valid: entries are pushed whole
    let lookup = || {
        let c = TABLE_CACHE.lock().unwrap_or_else(|e| e.into_inner());
        c.iter().find(|e| e.0 == key).map(|e| e.1.clone())
    };
    if let Some(t) = lookup() {
        return t;
    }
    let lut = rotation_table(mode, cap_deg, gamma);
    let splats = splat_lut(&lut);
    let t = (Arc::new(lut), splats);
    let mut c = TABLE_CACHE.lock().unwrap_or_else(|e| e.into_inner());
    if c.len() >= TABLE_CACHE_MAX {
        c.clear();
    }
    if !c.iter().any(|e| e.0 == key) {
        c.push((key, t.clone()));
    }
    t
}

impl DecodeTables {
    /// Builds the tables of `header` (validates it first).
    pub fn new(header: &StreamHeader) -> Result<DecodeTables, CodecError> {
        header.validate()?;
        let (luts, splats) = header
            .caps_deg
            .iter()
            .map(|&c| cap_tables(header.mode, c, header.compander_gamma))
            .unzip();
        Ok(DecodeTables {
            mode: header.mode,
            words: header.block_words as usize,
            luts,
            splats,
        })
    }
}

/// What a block's fixed fields say.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct BlockInfo {
    pub count: usize,
    pub begin: bool,
    pub end: bool,
    pub spare: u8,
    pub fiber: u32,
    pub q0: [u16; 3],
    pub q1: [u16; 3],
}

#[inline(always)]
pub(crate) fn block_byte(words: &[u32], i: usize) -> u8 {
    (words[i / 4] >> (8 * (i % 4))) as u8
}

pub(crate) fn parse_block(words: &[u32], n: u16) -> BlockInfo {
    let meta = block_byte(words, 16);
    let spare = block_byte(words, 17);
    let count = (meta & 63) as usize | (((spare >> 7) as usize) << 6);
    let _ = n;
    BlockInfo {
        count,
        begin: meta & 0x80 != 0,
        end: meta & 0x40 != 0,
        spare,
        fiber: words[3],
        q0: [words[0] as u16, (words[0] >> 16) as u16, words[1] as u16],
        q1: [
            (words[1] >> 16) as u16,
            words[2] as u16,
            (words[2] >> 16) as u16,
        ],
    }
}

pub(crate) fn dequant<F: Real>(q: [u16; 3]) -> [F; 3] {
    // the bitstream's value is the f32 product; f64 widens that exact value
    q.map(|v| F::from_f32(v as f32 * ANCHOR_SCALE))
}

/// Checks one block against the fiber entry that claims it; returns its cap index.
pub(crate) fn check_block(
    t: &DecodeTables,
    info: &BlockInfo,
    fiber: u64,
    index_in_fiber: u32,
    blocks_in_fiber: u32,
    expect_count: usize,
    block_index: u64,
) -> Result<usize, CodecError> {
    let fail = |what: String| {
        Err(CodecError::Format {
            offset: block_index * t.words as u64 * 4,
            what,
        })
    };
    if info.fiber as u64 != fiber {
        return fail(format!(
            "block {block_index} says fiber {} but the table says {fiber}",
            info.fiber
        ));
    }
    if info.count != expect_count {
        return fail(format!(
            "block {block_index} holds {} points, fiber {fiber} needs {expect_count} there",
            info.count
        ));
    }
    if info.begin != (index_in_fiber == 0) || info.end != (index_in_fiber + 1 == blocks_in_fiber) {
        return fail(format!(
            "block {block_index}: begin/end flags disagree with fiber {fiber}"
        ));
    }
    let cap = match t.mode {
        Mode::Paper => 0,
        Mode::Best => (info.spare & 127) as usize,
    };
    if cap >= t.luts.len() {
        return fail(format!(
            "block {block_index}: cap index {cap} beyond {} caps",
            t.luts.len()
        ));
    }
    Ok(cap)
}

/// Sequential decode of one block into `out[..count]` (box units).
pub(crate) fn decode_block_seq<F: Real>(
    mode: Mode,
    lut: &[Mat<F>],
    step: F,
    words: &[u32],
    info: &BlockInfo,
    out: &mut [[F; 3]],
) {
    let p0 = dequant::<F>(info.q0);
    out[0] = p0;
    if info.count < 2 {
        return;
    }
    let p1 = dequant::<F>(info.q1);
    out[1] = p1;
    let mut g = anchor_frame(mode, p0, p1);
    let mut o = [F::ZERO; 3];
    for (j, slot) in out.iter_mut().enumerate().take(info.count).skip(2) {
        let l = &lut[block_byte(words, 16 + j) as usize];
        g = matmul(&g, l);
        o = [o[0] + step * g[0], o[1] + step * g[3], o[2] + step * g[6]];
        *slot = [p1[0] + o[0], p1[1] + o[1], p1[2] + o[2]];
    }
}

const IDENTITY: Mat<f32> = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

/// Buffers of the parallel-prefix emulation, reused from block to block.
#[derive(Default)]
pub(crate) struct PrefixScratch {
    r: Vec<Mat<f32>>,
    t: Vec<Mat<f32>>,
    s: Vec<[f32; 3]>,
    ts: Vec<[f32; 3]>,
}

/// Parallel-prefix decode of one block (f32), emulating a subgroup of `width` lanes; see
/// docs/bitstream.md §Parallel-prefix order.
#[allow(clippy::too_many_arguments)]
pub(crate) fn decode_block_prefix(
    mode: Mode,
    n: u16,
    lut: &[Mat<f32>],
    step: f32,
    words: &[u32],
    info: &BlockInfo,
    width: usize,
    out: &mut [[f32; 3]],
    sc: &mut PrefixScratch,
) {
    let p0 = dequant::<f32>(info.q0);
    out[0] = p0;
    if info.count < 2 {
        return;
    }
    let p1 = dequant::<f32>(info.q1);
    out[1] = p1;
    if info.count < 3 {
        return;
    }
    let m = info.count - 2;
    let slots = n as usize - 2;
    let k = slots.div_ceil(width);
    let total = k * width;
    let g1 = anchor_frame(mode, p0, p1);
    let r = &mut sc.r;
    r.clear();
    r.resize(total, IDENTITY);
    for l in 0..width {
        for i in 0..k {
            let e = l * k + i;
            let le = if e < m {
                &lut[block_byte(words, 18 + e) as usize]
            } else {
                &IDENTITY
            };
            r[e] = if i > 0 {
                matmul(&r[e - 1], le)
            } else if l == 0 {
                matmul(&g1, le)
            } else {
                *le
            };
        }
    }
    let t = &mut sc.t;
    t.clear();
    t.extend((0..width).map(|l| r[l * k + k - 1]));
    let mut off = 1;
    while off < width {
        // lanes l ≥ off read lane l − off's old value: going down, it is not yet overwritten
        for l in (off..width).rev() {
            t[l] = matmul(&t[l - off], &t[l]);
        }
        off *= 2;
    }
    let s = &mut sc.s;
    s.clear();
    s.resize(total, [0.0f32; 3]);
    for l in 0..width {
        for i in 0..k {
            let e = l * k + i;
            let g = if l == 0 {
                [r[e][0], r[e][3], r[e][6]]
            } else {
                matmul_col0(&t[l - 1], &r[e])
            };
            let u = [step * g[0], step * g[1], step * g[2]];
            s[e] = if i == 0 {
                u
            } else {
                [s[e - 1][0] + u[0], s[e - 1][1] + u[1], s[e - 1][2] + u[2]]
            };
        }
    }
    let ts = &mut sc.ts;
    ts.clear();
    ts.extend((0..width).map(|l| s[l * k + k - 1]));
    let mut off = 1;
    while off < width {
        for l in (off..width).rev() {
            ts[l] = [
                ts[l - off][0] + ts[l][0],
                ts[l - off][1] + ts[l][1],
                ts[l - off][2] + ts[l][2],
            ];
        }
        off *= 2;
    }
    for e in 0..m {
        let l = e / k;
        let o = if l == 0 {
            s[e]
        } else {
            [
                ts[l - 1][0] + s[e][0],
                ts[l - 1][1] + s[e][1],
                ts[l - 1][2] + s[e][2],
            ]
        };
        out[e + 2] = [p1[0] + o[0], p1[1] + o[1], p1[2] + o[2]];
    }
}

#[inline(always)]
pub(crate) fn to_mm<F: Real>(h: &StreamHeader, p: [F; 3]) -> [F; 3] {
    box_to_mm(&h.box_transform, p)
}

#[inline(always)]
pub(crate) fn box_to_mm<F: Real>(bx: &crate::BoxTransform, p: [F; 3]) -> [F; 3] {
    let s = F::from_f32(bx.scale_mm);
    let o = bx.origin_mm;
    [
        F::from_f32(o[0]) + s * p[0],
        F::from_f32(o[1]) + s * p[1],
        F::from_f32(o[2]) + s * p[2],
    ]
}

/// Which per-block decoder to run.
#[derive(Clone, Copy)]
enum Order {
    Sequential,
    Prefix(usize),
}

/// Validates the table against the block array; returns point offsets.
pub(crate) fn check_table(
    h: &StreamHeader,
    blocks: &[u32],
    fibers: &[FiberEntry],
) -> Result<Vec<u64>, CodecError> {
    let mut offsets = Vec::new();
    check_table_range(h, blocks, fibers, 0..fibers.len(), &mut offsets)?;
    Ok(offsets)
}

/// [`check_table`] for the fibers of `range` only (a chunk of a larger stream): their blocks
/// are consecutive and inside the array (from block 0 when the range starts at fiber 0), their
/// steps valid; `offsets` gets their point offsets, from 0.
pub(crate) fn check_table_range(
    h: &StreamHeader,
    blocks: &[u32],
    fibers: &[FiberEntry],
    range: std::ops::Range<usize>,
    offsets: &mut Vec<u64>,
) -> Result<(), CodecError> {
    h.validate()?;
    let words = h.block_words as usize;
    if !blocks.len().is_multiple_of(words) {
        return Err(CodecError::Format {
            offset: blocks.len() as u64 * 4,
            what: format!(
                "block array of {} words is not a multiple of {words}",
                blocks.len()
            ),
        });
    }
    let nblocks = (blocks.len() / words) as u64;
    offsets.clear();
    offsets.reserve(range.len() + 1);
    offsets.push(0u64);
    // where the next fiber's blocks must start (unknown before a chunk's first fiber with blocks)
    let mut next_block = (range.start == 0).then_some(0u64);
    for i in range {
        let f = &fibers[i];
        let nb = f.block_count(h.points_per_fiblet) as u64;
        let first = f.first_block as u64;
        if nb > 0 {
            if let Some(next) = next_block.filter(|&n| n != first) {
                return Err(CodecError::Format {
                    offset: 0,
                    what: format!(
                        "fiber {i} starts at block {first} but block {next} is next; blocks must be in fiber order"
                    ),
                });
            }
            if first + nb > nblocks {
                return Err(CodecError::Format {
                    offset: 0,
                    what: format!(
                        "fiber {i} needs blocks up to {}, the array holds {nblocks}",
                        first + nb
                    ),
                });
            }
            next_block = Some(first + nb);
        }
        if !(f.step.is_finite() && f.step >= 0.0) {
            return Err(CodecError::Format {
                offset: 0,
                what: format!("fiber {i} step {} invalid", f.step),
            });
        }
        let last = offsets[offsets.len() - 1];
        offsets.push(last + f.point_count as u64);
    }
    Ok(())
}

pub(crate) const GROUP: usize = 2048;

/// The output points split per group of `GROUP` fibers (first fiber, its slice), so that the
/// parallel work is fixed by the data alone.
pub(crate) fn split_per_group<'a, T>(
    points: &'a mut [T],
    offsets: &[u64],
) -> Vec<(usize, &'a mut [T])> {
    let fibers = offsets.len() - 1;
    let mut parts = Vec::new();
    let mut rest = points;
    for g in (0..fibers).step_by(GROUP) {
        let end = (g + GROUP).min(fibers);
        let (a, b) = rest.split_at_mut((offsets[end] - offsets[g]) as usize);
        parts.push((g, a));
        rest = b;
    }
    parts
}

/// Blocks decoded in lockstep by the sequential decoder: independent dependency chains keep
/// the core's floating-point units busy (each block's arithmetic is unchanged).
const LANES: usize = 4;

#[derive(Clone, Copy)]
pub(crate) struct Job {
    block: usize,
    info: BlockInfo,
    cap: usize,
    step: f32,
    pos: usize,
}

fn decode_seq_lanes<F: Real>(
    h: &StreamHeader,
    luts: &[Vec<Mat<F>>],
    blocks: &[u32],
    words: usize,
    jobs: &[Job],
    out: &mut [[F; 3]],
) {
    let mut g = [[F::ZERO; 9]; LANES];
    let mut o = [[F::ZERO; 3]; LANES];
    let mut p1 = [[F::ZERO; 3]; LANES];
    let mut cnt = [0usize; LANES];
    let mut st = [F::ZERO; LANES];
    let mut maxc = 0;
    for (l, jb) in jobs.iter().enumerate() {
        let p0 = dequant::<F>(jb.info.q0);
        out[jb.pos] = p0;
        cnt[l] = jb.info.count;
        maxc = maxc.max(cnt[l]);
        st[l] = F::from_f32(jb.step);
        if cnt[l] >= 2 {
            p1[l] = dequant::<F>(jb.info.q1);
            out[jb.pos + 1] = p1[l];
            g[l] = anchor_frame(h.mode, p0, p1[l]);
        }
    }
    for j in 2..maxc {
        for (l, jb) in jobs.iter().enumerate() {
            if j < cnt[l] {
                let code = block_byte(&blocks[jb.block * words..(jb.block + 1) * words], 16 + j);
                g[l] = matmul(&g[l], &luts[jb.cap][code as usize]);
                let s = st[l];
                o[l] = [
                    o[l][0] + s * g[l][0],
                    o[l][1] + s * g[l][3],
                    o[l][2] + s * g[l][6],
                ];
                out[jb.pos + j] = [p1[l][0] + o[l][0], p1[l][1] + o[l][1], p1[l][2] + o[l][2]];
            }
        }
    }
    for (l, jb) in jobs.iter().enumerate() {
        for p in &mut out[jb.pos..jb.pos + cnt[l]] {
            *p = to_mm(h, *p);
        }
    }
}

fn decode_all<F: Real>(
    h: &StreamHeader,
    blocks: &[u32],
    fibers: &[FiberEntry],
    order: Order,
) -> Result<(Vec<[F; 3]>, Vec<u64>), CodecError> {
    check_points_per_fiblet(h.points_per_fiblet)?;
    let tables = DecodeTables::new(h)?;
    // the f32 sequential decoder reads the broadcast tables; the others these
    let luts: Vec<Vec<Mat<F>>> = tables
        .luts
        .iter()
        .map(|l| l.iter().map(|m| m.map(F::from_f32)).collect())
        .collect();
    let offsets = check_table(h, blocks, fibers)?;
    let total = offsets[offsets.len() - 1] as usize;
    let mut points = vec![[F::ZERO; 3]; total];
    let parts = split_per_group(&mut points, &offsets);
    let n = h.points_per_fiblet as usize;
    let words = h.block_words as usize;
    parts
        .into_par_iter()
        .try_for_each(|(g, out)| -> Result<(), CodecError> {
            let end = (g + GROUP).min(fibers.len());
            let mut pos = 0usize;
            let mut scratch = vec![[0.0f32; 3]; n];
            let mut prefix = PrefixScratch::default();
            let mut pending: Vec<Job> = Vec::with_capacity(LANES);
            for (fi, f) in fibers.iter().enumerate().take(end).skip(g) {
                let nb = f.block_count(h.points_per_fiblet);
                let step = f.step;
                for bi in 0..nb {
                    let block_index = f.first_block as u64 + bi as u64;
                    let w =
                        &blocks[block_index as usize * words..(block_index as usize + 1) * words];
                    let info = parse_block(w, h.points_per_fiblet);
                    let expect = (f.point_count as usize - bi as usize * n).min(n);
                    let cap = check_block(&tables, &info, fi as u64, bi, nb, expect, block_index)?;
                    if let Order::Sequential = order {
                        pending.push(Job {
                            block: block_index as usize,
                            info,
                            cap,
                            step,
                            pos,
                        });
                        if pending.len() == LANES {
                            decode_seq_lanes(h, &luts, blocks, words, &pending, out);
                            pending.clear();
                        }
                        pos += expect;
                        continue;
                    }
                    let dst = &mut out[pos..pos + expect];
                    match order {
                        Order::Sequential => {}
                        Order::Prefix(width) => {
                            decode_block_prefix(
                                h.mode,
                                h.points_per_fiblet,
                                &tables.luts[cap],
                                step,
                                w,
                                &info,
                                width,
                                &mut scratch,
                                &mut prefix,
                            );
                            for (d, s) in dst.iter_mut().zip(&scratch) {
                                *d = [F::from_f32(s[0]), F::from_f32(s[1]), F::from_f32(s[2])];
                            }
                        }
                    }
                    for p in dst.iter_mut() {
                        *p = to_mm(h, *p);
                    }
                    pos += expect;
                }
            }
            decode_seq_lanes(h, &luts, blocks, words, &pending, out);
            Ok(())
        })?;
    Ok((points, offsets))
}

/// Decodes the whole stream in the sequential order: points in mm and offsets (fibers + 1).
pub fn decode_sequential(
    header: &StreamHeader,
    blocks: &[u32],
    fibers: &[FiberEntry],
) -> Result<(Vec<[f32; 3]>, Vec<u64>), CodecError> {
    let (mut points, mut offsets) = (Vec::new(), Vec::new());
    decode_sequential_into(
        header,
        blocks,
        fibers,
        0..fibers.len(),
        &mut points,
        &mut offsets,
    )?;
    Ok((points, offsets))
}

/// [`decode_sequential`] of the fibers in `range` (a chunk of a stream larger than memory,
/// or a selection), into buffers the caller reuses: `points` gets exactly their points in mm
/// (its allocation is kept; a buffer that already holds as many points is overwritten
/// without being cleared first), `offsets` their offsets from 0 (`range.len() + 1`). Only the
/// fibers of `range` and their blocks are checked, so decoding a stream chunk by chunk costs
/// no more than decoding it whole. `blocks` and `fibers` are the whole stream's.
pub fn decode_sequential_into(
    header: &StreamHeader,
    blocks: &[u32],
    fibers: &[FiberEntry],
    range: std::ops::Range<usize>,
    points: &mut Vec<[f32; 3]>,
    offsets: &mut Vec<u64>,
) -> Result<(), CodecError> {
    crate::decode_batch::decode_range_into(header, blocks, fibers, range, points, offsets)
}

/// Decodes in the parallel-prefix order of a GPU subgroup of `subgroup_width` lanes
/// (a power of two from 1 to 128; 8 on lavapipe, 32 on NVIDIA).
pub fn decode_parallel_prefix(
    header: &StreamHeader,
    blocks: &[u32],
    fibers: &[FiberEntry],
    subgroup_width: u32,
) -> Result<(Vec<[f32; 3]>, Vec<u64>), CodecError> {
    if !subgroup_width.is_power_of_two() || subgroup_width > 128 {
        return Err(CodecError::Parameter(format!(
            "subgroup width {subgroup_width}: use a power of two up to 128 (8 or 32 in practice)"
        )));
    }
    decode_all::<f32>(
        header,
        blocks,
        fibers,
        Order::Prefix(subgroup_width as usize),
    )
}

/// Reference decode: the same codes and tables, every other operation in f64.
pub fn decode_f64(
    header: &StreamHeader,
    blocks: &[u32],
    fibers: &[FiberEntry],
) -> Result<(Vec<[f64; 3]>, Vec<u64>), CodecError> {
    decode_all::<f64>(header, blocks, fibers, Order::Sequential)
}

/// The bounding box, in mm, of every block's first anchor (`header.block_words` words a
/// block; a partial block at the end is ignored): what a viewer frames a stream on without
/// decoding it. `None` for an empty stream.
pub fn anchor_bounds_mm(header: &StreamHeader, blocks: &[u32]) -> Option<([f32; 3], [f32; 3])> {
    let words = header.block_words as usize;
    if words < 5 {
        return None;
    }
    let t = &header.box_transform;
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for b in blocks.chunks_exact(words) {
        let q0 = parse_block(b, header.points_per_fiblet).q0;
        for k in 0..3 {
            let mm = t.origin_mm[k] + t.scale_mm * (f32::from(q0[k]) * crate::ANCHOR_SCALE);
            lo[k] = lo[k].min(mm);
            hi[k] = hi[k].max(mm);
        }
    }
    (lo[0] <= hi[0]).then_some((lo, hi))
}

/// Decodes one block (`block_words` = exactly `header.block_words` words) of the fiber
/// described by `fiber_entry`: the block's points in mm, sequential order.
pub fn decode_block(
    header: &StreamHeader,
    block_words: &[u32],
    fiber_entry: &FiberEntry,
) -> Result<Vec<[f32; 3]>, CodecError> {
    let tables = DecodeTables::new(header)?;
    if block_words.len() != tables.words {
        return Err(CodecError::Parameter(format!(
            "a block is {} words, got {}",
            tables.words,
            block_words.len()
        )));
    }
    let info = parse_block(block_words, header.points_per_fiblet);
    if info.count == 0 || info.count > header.points_per_fiblet as usize {
        return Err(CodecError::Format {
            offset: 16,
            what: format!(
                "block holds {} points (1..={} allowed)",
                info.count, header.points_per_fiblet
            ),
        });
    }
    let cap = match header.mode {
        Mode::Paper => 0,
        Mode::Best => (info.spare & 127) as usize,
    };
    let lut = tables.luts.get(cap).ok_or_else(|| CodecError::Format {
        offset: 17,
        what: format!("cap index {cap} beyond {} caps", tables.luts.len()),
    })?;
    let mut out = vec![[0.0f32; 3]; info.count];
    decode_block_seq(
        header.mode,
        lut,
        fiber_entry.step,
        block_words,
        &info,
        &mut out,
    );
    Ok(out.into_iter().map(|p| to_mm(header, p)).collect())
}

/// One frame update of the decoder, `frame · local` (row-major 3×3, f32, the bitstream's exact
/// product order). Exposed so that GPU tests can compare single products.
pub fn propagate_frame(frame: &[f32; 9], local: &[f32; 9]) -> [f32; 9] {
    matmul(frame, local)
}
