//! Encoders: a closed loop that runs the sequential decoder's exact f32 arithmetic on every
//! candidate code (greedy in paper mode, a beam search in best mode), in parallel over fibers.

use crate::decode::{
    anchor_frame, block_byte, decode_block_prefix, decode_block_seq, matmul, matmul_col0,
    parse_block, to_mm, BlockInfo, DecodeTables, Mat, PrefixScratch,
};
use crate::input::{measure_fiber, FiberMeasure};
use crate::map::{cap_ratio, paper_uv, sunflower_disk_raw, SunflowerSearch};
use crate::{
    block_words, check_offsets, check_points_per_fiblet, fiber_flags, BoxTransform, CodecError,
    EncodeParams, EncodeReport, Encoded, EncodedChunk, FiberEntry, Irregular, Mode, StepChoice,
    StreamHeader, StreamParams, FIBER_ENTRY_BYTES, FORMAT_VERSION, MAX_CAP_DEG,
    MIN_POINTS_PER_FIBLET,
};
use rayon::prelude::*;

/// The paper's cap: the sharpest turn plus the margin the 16-bit anchors need,
/// atan(2E / (δ − 2E)) with E the grid step in mm (METHOD §7). Clamped to [1°, 150°].
pub fn paper_cap_deg(max_turn_deg: f32, step_mm: f32, scale_mm: f32) -> f32 {
    let e = scale_mm as f64 / 65535.0;
    let d = step_mm as f64;
    let margin = (2.0 * e / (d - 2.0 * e).max(d * 0.5).max(1e-12))
        .atan()
        .to_degrees();
    ((max_turn_deg as f64 + margin) as f32).clamp(1.0, MAX_CAP_DEG)
}

/// Upper bound of the blocks for `points` points in `fibers` fibers at N points per fiblet.
pub fn worst_case_blocks(points: u64, fibers: u64, points_per_fiblet: u16) -> u64 {
    points / points_per_fiblet.max(1) as u64 + fibers
}

/// Upper bound of the encoded bytes (blocks + fiber table, header excluded).
pub fn worst_case_bytes(points: u64, fibers: u64, points_per_fiblet: u16) -> u64 {
    worst_case_blocks(points, fibers, points_per_fiblet) * 4 * block_words(points_per_fiblet) as u64
        + fibers * FIBER_ENTRY_BYTES as u64
}

/// Measures, chooses the box, step and caps, then encodes everything (parallel over fibers;
/// the output does not depend on the number of threads).
pub fn encode(
    points: &[[f32; 3]],
    offsets: &[u64],
    params: &EncodeParams,
) -> Result<Encoded, CodecError> {
    check_offsets(points, offsets)?;
    check_points_per_fiblet(params.points_per_fiblet)?;
    let bx = params
        .box_transform
        .unwrap_or_else(|| BoxTransform::around(points));
    let m = crate::input::measure(points, offsets)?;
    let mut sp = crate::plan::plan_stream(params, &m, bx)?;
    loop {
        let mut enc = Encoder::new(sp.clone())?;
        match enc.encode_fibers_measured(points, offsets, 0, Some(&m.fibers)) {
            Ok(chunk) => {
                return Ok(Encoded {
                    header: enc.header().clone(),
                    blocks: chunk.blocks,
                    fibers: chunk.fibers,
                    report: chunk.report,
                })
            }
            Err(CodecError::MaxError { fiber, .. }) => {
                // the longest shorter fiblet that holds this streamline alone, then the whole
                // stream again at that length (a later streamline may need shorter still)
                let i = fiber as usize;
                let pts = &points[offsets[i] as usize..offsets[i + 1] as usize];
                sp.points_per_fiblet = shorter_fiblets_for(&sp, pts, &m.fibers[i], fiber)?;
            }
            Err(e) => return Err(e),
        }
    }
}

/// The largest N (a multiple of 4 below `sp`'s) at which one streamline holds the bound; the
/// error of the shortest N when none does.
fn shorter_fiblets_for(
    sp: &StreamParams,
    pts: &[[f32; 3]],
    meas: &FiberMeasure,
    fiber: u64,
) -> Result<u16, CodecError> {
    let offsets = [0u64, pts.len() as u64];
    let probe = |n: u16, whole: bool| -> Result<(), CodecError> {
        let mut e = Encoder::new(StreamParams {
            points_per_fiblet: n,
            ..sp.clone()
        })?;
        e.whole_fiber_misses = whole;
        e.encode_fibers_measured(pts, &offsets, 0, Some(std::slice::from_ref(meas)))
            .map(|_| ())
    };
    let mut n = sp.points_per_fiblet;
    while n > MIN_POINTS_PER_FIBLET {
        n -= 4;
        match probe(n, false) {
            Ok(()) => return Ok(n),
            Err(CodecError::MaxError { .. }) => {}
            Err(e) => return Err(e),
        }
    }
    // none holds it: every fiblet at the shortest N, for the bound its worst one reaches
    match probe(MIN_POINTS_PER_FIBLET, true) {
        Ok(()) => Ok(MIN_POINTS_PER_FIBLET),
        Err(CodecError::MaxError {
            bound_um,
            reached_um,
            points_per_fiblet,
            ..
        }) => Err(CodecError::MaxError {
            fiber,
            bound_um,
            reached_um,
            points_per_fiblet,
        }),
        Err(e) => Err(e),
    }
}

/// Bytes of the blocks and fiber table of a stream (header excluded) for these fibers at N
/// points per fiblet: what a stream costs whatever its codes, so that the price of a bound
/// (a shorter N) can be told without encoding again.
pub fn stream_bytes(offsets: &[u64], points_per_fiblet: u16) -> u64 {
    let n = points_per_fiblet.max(1) as u64;
    let blocks: u64 = offsets.windows(2).map(|w| (w[1] - w[0]).div_ceil(n)).sum();
    blocks * 4 * block_words(points_per_fiblet) as u64
        + offsets.len().saturating_sub(1) as u64 * FIBER_ENTRY_BYTES as u64
}

/// How far (mm) a GPU's float32 decode of a block may lie from the CPU's orders that the
/// encoder checks: Vulkan's sqrt and reciprocal are not correctly rounded (a few ulps), which
/// turns the first frame by a few ulps, a displacement of at most that many ulps of the arc
/// (`arc_mm`, the block's points times its step); and the conversion to mm may differ by ulps
/// of the coordinate (`largest_coordinate_mm`, the block's largest |x|, |y| or |z|). 16 ulps of
/// the arc plus 4 of the coordinate: at 100 mm coordinates and a 30 mm fiblet, 0.105 µm, 3.5×
/// the 0.03 µm the GPU tests allow between GPU and CPU decodes (fiblet-gpu tests/render.rs).
pub fn float32_margin_mm(largest_coordinate_mm: f64, arc_mm: f64) -> f64 {
    let eps = f32::EPSILON as f64;
    16.0 * eps * arc_mm.abs() + 4.0 * eps * largest_coordinate_mm.abs()
}

/// Fibers whose report is built in one piece (in fiber and point order); the pieces are then
/// merged in order, so the report does not depend on the thread count.
pub(crate) const REPORT_GROUP_FIBERS: usize = 1024;

/// Streaming encoder: fixed box, step policy and caps; feed chunks of fibers in id order.
#[derive(Clone, Debug)]
pub struct Encoder {
    pub(crate) params: StreamParams,
    pub(crate) tables: DecodeTables,
    pub(crate) header: StreamHeader,
    next_fiber: u64,
    next_block: u64,
    search: Option<&'static SunflowerSearch>,
    /// See [`Ctx::whole_fiber_misses`].
    whole_fiber_misses: bool,
}

pub(crate) struct Ctx<'a> {
    pub(crate) ratios: Vec<f64>,
    pub(crate) search: Option<&'a SunflowerSearch>,
    pub(crate) p: &'a StreamParams,
    pub(crate) t: &'a DecodeTables,
    pub(crate) h: &'a StreamHeader,
    /// With a bound: go on through a fiber after a fiblet misses it, to name the bound its
    /// worst fiblet reaches (else the fiber stops at its first miss).
    pub(crate) whole_fiber_misses: bool,
}

impl Encoder {
    /// Checks the parameters and prepares the tables.
    pub fn new(params: StreamParams) -> Result<Encoder, CodecError> {
        check_points_per_fiblet(params.points_per_fiblet)?;
        let step_box = match params.step {
            StepChoice::Fixed(s) => {
                if !(s.is_finite() && s > 0.0) {
                    return Err(CodecError::Parameter(format!("step {s} mm: give a positive step")));
                }
                s / params.box_transform.scale_mm
            }
            StepChoice::PerFiber => 0.0,
            StepChoice::Global => {
                return Err(CodecError::Parameter(
                    "a stream cannot measure the global step ahead: give StepChoice::Fixed(mm) or PerFiber"
                        .into(),
                ))
            }
        };
        if params.mode == Mode::Paper && params.caps_deg.len() != 1 {
            return Err(CodecError::Parameter(
                "paper mode takes exactly one cap".into(),
            ));
        }
        if let Some(b) = params.max_error {
            if !(b.is_finite() && b > 0.0) {
                return Err(CodecError::Parameter(format!(
                    "max error {b} µm: give a positive bound"
                )));
            }
        }
        if params.beam_width == 0 || params.beam_width > 64 {
            return Err(CodecError::Parameter(format!(
                "beam width {}: use 1 (greedy) to 64",
                params.beam_width
            )));
        }
        let header = StreamHeader {
            version: FORMAT_VERSION,
            mode: params.mode,
            points_per_fiblet: params.points_per_fiblet,
            block_words: block_words(params.points_per_fiblet),
            box_transform: params.box_transform,
            step: step_box,
            caps_deg: params.caps_deg.clone(),
            compander_gamma: params.compander_gamma,
            fiber_count: 0,
            block_count: 0,
            point_count: 0,
        };
        let tables =
            DecodeTables::new(&header).map_err(|e| CodecError::Parameter(e.to_string()))?;
        let params_mode = params.mode;
        Ok(Encoder {
            params,
            tables,
            header,
            next_fiber: 0,
            next_block: 0,
            search: (params_mode == Mode::Best).then(SunflowerSearch::shared),
            whole_fiber_misses: false,
        })
    }

    /// The header so far (counts cover the chunks encoded until now).
    pub fn header(&self) -> &StreamHeader {
        &self.header
    }

    /// Encodes the next chunk; `first_fiber_id` must continue the previous chunk.
    pub fn encode_fibers(
        &mut self,
        points: &[[f32; 3]],
        offsets: &[u64],
        first_fiber_id: u64,
    ) -> Result<EncodedChunk, CodecError> {
        self.encode_fibers_measured(points, offsets, first_fiber_id, None)
    }

    fn encode_fibers_measured(
        &mut self,
        points: &[[f32; 3]],
        offsets: &[u64],
        first_fiber_id: u64,
        measured: Option<&[FiberMeasure]>,
    ) -> Result<EncodedChunk, CodecError> {
        let owned;
        let meas = match measured {
            Some(m) => {
                self.check_chunk(points, offsets, first_fiber_id, m)?;
                m
            }
            None => {
                owned = self.measure_chunk(points, offsets, first_fiber_id)?;
                &owned[..]
            }
        };
        let nf = offsets.len() - 1;
        let ctx = self.ctx();
        let groups: Vec<usize> = (0..nf).step_by(REPORT_GROUP_FIBERS).collect();
        let parts: Vec<(Vec<u32>, Vec<FiberEntry>, EncodeReport)> = groups
            .into_par_iter()
            .map(|g| {
                let end = (g + REPORT_GROUP_FIBERS).min(nf);
                let mut blocks = Vec::new();
                let mut entries = Vec::with_capacity(end - g);
                let mut report = EncodeReport::default();
                // the bound is checked block by block in `encode_fiber`
                let single =
                    !ctx.p.per_fiblet_caps && ctx.p.beam_width <= 1 && ctx.p.max_error.is_none();
                if single {
                    return Ok(encode_group_greedy(
                        &ctx,
                        points,
                        offsets,
                        g..end,
                        first_fiber_id,
                        meas,
                    ));
                }
                let mut scratch =
                    Scratch::new(ctx.p.points_per_fiblet as usize, ctx.p.beam_width as usize);
                for i in g..end {
                    let pts = &points[offsets[i] as usize..offsets[i + 1] as usize];
                    let e = encode_fiber(
                        &ctx,
                        pts,
                        first_fiber_id + i as u64,
                        &meas[i],
                        &mut blocks,
                        &mut report,
                        &mut scratch,
                    )?;
                    entries.push(e);
                }
                Ok((blocks, entries, report))
            })
            .collect::<Result<_, CodecError>>()?;
        self.assemble(parts, first_fiber_id, points.len())
    }

    pub(crate) fn ctx(&self) -> Ctx<'_> {
        Ctx {
            ratios: self
                .params
                .caps_deg
                .iter()
                .map(|&c| cap_ratio(c as f64))
                .collect(),
            search: self.search,
            p: &self.params,
            t: &self.tables,
            h: &self.header,
            whole_fiber_misses: self.whole_fiber_misses,
        }
    }

    /// Checks a chunk and measures its fibers.
    pub(crate) fn measure_chunk(
        &self,
        points: &[[f32; 3]],
        offsets: &[u64],
        first_fiber_id: u64,
    ) -> Result<Vec<FiberMeasure>, CodecError> {
        check_offsets(points, offsets)?;
        let nf = offsets.len() - 1;
        let meas = (0..nf)
            .into_par_iter()
            .map(|i| measure_fiber(&points[offsets[i] as usize..offsets[i + 1] as usize]))
            .collect::<Vec<_>>();
        self.check_chunk(points, offsets, first_fiber_id, &meas)?;
        Ok(meas)
    }

    /// Refuses a chunk whose steps are not constant (unless the parameters allow it).
    pub(crate) fn check_chunk(
        &self,
        points: &[[f32; 3]],
        offsets: &[u64],
        first_fiber_id: u64,
        meas: &[FiberMeasure],
    ) -> Result<(), CodecError> {
        check_offsets(points, offsets)?;
        if meas.len() + 1 != offsets.len() {
            return Err(CodecError::Parameter(format!(
                "{} fiber measures for {} fibers",
                meas.len(),
                offsets.len() - 1
            )));
        }
        if first_fiber_id != self.next_fiber {
            return Err(CodecError::Parameter(format!(
                "chunk starts at fiber {first_fiber_id} but fiber {} is next: feed chunks in order",
                self.next_fiber
            )));
        }
        let nf = offsets.len() - 1;
        if first_fiber_id + nf as u64 > u32::MAX as u64 + 1 {
            return Err(CodecError::Limit(
                "more than 2³² fibers: split the tractogram".into(),
            ));
        }
        if let Some(i) = (0..nf).find(|&i| offsets[i + 1] - offsets[i] > u32::MAX as u64) {
            return Err(CodecError::Limit(format!(
                "streamline {} has more than 2³² points: split it",
                first_fiber_id + i as u64
            )));
        }
        if self.params.irregular == Irregular::Refuse {
            let mut worst: Option<(usize, f32)> = None;
            for (i, f) in meas.iter().enumerate() {
                if f.spread() > self.params.step_tolerance && worst.is_none_or(|w| f.spread() > w.1)
                {
                    worst = Some((i, f.spread()));
                }
            }
            if let Some((i, spread)) = worst {
                return Err(CodecError::StepNotConstant {
                    fiber: first_fiber_id + i as u64,
                    min_mm: meas[i].min_step_mm,
                    max_mm: meas[i].max_step_mm,
                    spread,
                    tolerance: self.params.step_tolerance,
                });
            }
        }
        Ok(())
    }

    /// Joins the parts of a chunk (blocks, entries with chunk-relative first blocks, reports)
    /// in order, and moves the stream on.
    pub(crate) fn assemble(
        &mut self,
        parts: Vec<(Vec<u32>, Vec<FiberEntry>, EncodeReport)>,
        first_fiber_id: u64,
        point_count: usize,
    ) -> Result<EncodedChunk, CodecError> {
        let nf: usize = parts.iter().map(|p| p.1.len()).sum();
        let words = self.header.block_words as usize;
        let mut blocks = Vec::new();
        let mut fibers = Vec::with_capacity(nf);
        let mut report = EncodeReport::default();
        let mut base = self.next_block;
        for (b, es, r) in parts {
            for mut e in es {
                let first = e.first_block as u64 + base;
                if first + e.block_count(self.params.points_per_fiblet) as u64 > u32::MAX as u64 {
                    return Err(CodecError::Limit(
                        "more than 2³² blocks: split the tractogram into several files".into(),
                    ));
                }
                e.first_block = first as u32;
                fibers.push(e);
            }
            base += (b.len() / words) as u64;
            blocks.extend_from_slice(&b);
            report.merge(&r);
        }
        report.fibers = nf as u64;
        report.bytes = blocks.len() as u64 * 4 + nf as u64 * FIBER_ENTRY_BYTES as u64;
        self.next_fiber += nf as u64;
        self.next_block = base;
        self.header.fiber_count = self.next_fiber;
        self.header.block_count = self.next_block;
        self.header.point_count += point_count as u64;
        Ok(EncodedChunk {
            first_fiber: first_fiber_id,
            blocks,
            fibers,
            report,
        })
    }
}

pub(crate) struct Scratch {
    pub(crate) target: Vec<[f64; 3]>,
    pub(crate) decoded: Vec<[f32; 3]>,
    codes: Vec<u8>,
    pub(crate) best_codes: Vec<u8>,
    beams: Vec<Beam>,
    next: Vec<Beam>,
    cands: Vec<Cand>,
    hist: Vec<(u8, u8, bool)>,
    hist_start: Vec<usize>,
    /// Whole-fiber buffers of the greedy path (blocks run in pairs).
    ftarget: Vec<[f64; 3]>,
    fdecoded: Vec<[f32; 3]>,
    fcodes: Vec<u8>,
    fblocks: Vec<GreedyBlock>,
    /// Buffers of the bound's checks (another order's points, the prefix emulation's own).
    check: Vec<[f32; 3]>,
    prefix: PrefixScratch,
}

#[derive(Clone, Copy)]
struct GreedyBlock {
    q0: [u16; 3],
    q1: [u16; 3],
    p0: [f32; 3],
    p1: [f32; 3],
    clamped: u32,
}

#[derive(Clone, Copy)]
struct Beam {
    g: Mat<f32>,
    o: [f32; 3],
    cost: f64,
    max: f64,
}

#[derive(Clone, Copy)]
struct Cand {
    cost: f64,
    max: f64,
    parent: u8,
    code: u8,
    clamped: bool,
    o: [f32; 3],
}

impl Scratch {
    pub(crate) fn new(n: usize, k: usize) -> Scratch {
        Scratch {
            target: vec![[0.0; 3]; n],
            decoded: vec![[0.0; 3]; n],
            codes: vec![0; n],
            best_codes: vec![0; n],
            beams: Vec::with_capacity(k),
            next: Vec::with_capacity(k),
            cands: Vec::with_capacity(9 * k),
            hist: Vec::with_capacity(n * k),
            hist_start: Vec::with_capacity(n),
            ftarget: Vec::new(),
            fdecoded: Vec::new(),
            fcodes: Vec::new(),
            fblocks: Vec::new(),
            check: vec![[0.0; 3]; n],
            prefix: PrefixScratch::default(),
        }
    }
}

fn cand_order(a: &Cand, b: &Cand) -> std::cmp::Ordering {
    a.cost
        .total_cmp(&b.cost)
        .then(a.parent.cmp(&b.parent))
        .then(a.code.cmp(&b.code))
}

pub(crate) fn quantize(p: [f64; 3]) -> ([u16; 3], bool) {
    let mut out = [0u16; 3];
    let mut outside = false;
    for k in 0..3 {
        let v = p[k];
        let c = if v.is_finite() {
            v.clamp(0.0, 1.0)
        } else {
            0.0
        };
        if c != v {
            outside = true;
        }
        out[k] = (c * 65535.0).round() as u16;
    }
    (out, outside)
}

/// The local direction (not normalised) the decoder at frame `g`, point `cur` must take to
/// reach `target`: Gᵀ·(target − cur).
#[inline(always)]
pub(crate) fn local_target(g: &Mat<f32>, cur: [f32; 3], target: [f64; 3]) -> [f64; 3] {
    let t = [
        target[0] - cur[0] as f64,
        target[1] - cur[1] as f64,
        target[2] - cur[2] as f64,
    ];
    let mut l = [0.0f64; 3];
    for c in 0..3 {
        l[c] = g[c] as f64 * t[0] + g[3 + c] as f64 * t[1] + g[6 + c] as f64 * t[2];
    }
    l
}

fn turn_deg(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - b[0], c[1] - b[1], c[2] - b[2]];
    let nu = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let nv = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if nu == 0.0 || nv == 0.0 {
        return 0.0;
    }
    ((u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / (nu * nv))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// What every fiber encoder decides before its first block: its step in box units (the fixed
/// one, or its own mean), the flags its measure raises, where its blocks start and how many.
pub(crate) struct FiberStart {
    pub(crate) step: f32,
    pub(crate) flags: u32,
    pub(crate) first_block: u32,
    pub(crate) blocks: usize,
}

pub(crate) fn fiber_start(
    ctx: &Ctx,
    pts: &[[f32; 3]],
    meas: &FiberMeasure,
    blocks_so_far: usize,
) -> FiberStart {
    let bx = ctx.p.box_transform;
    let step = match ctx.p.step {
        StepChoice::Fixed(mm) => mm / bx.scale_mm,
        _ => (meas.mean_step_mm as f64 / bx.scale_mm as f64) as f32,
    };
    let mut flags = 0u32;
    if meas.spread() > ctx.p.step_tolerance {
        flags |= fiber_flags::IRREGULAR_STEP;
    }
    if pts.len() < 2 || meas.zero_segments > 0 {
        flags |= fiber_flags::DEGENERATE;
    }
    FiberStart {
        step,
        flags,
        first_block: blocks_so_far as u32,
        blocks: pts.len().div_ceil(ctx.p.points_per_fiblet as usize),
    }
}

/// Counts a finished fiber's points, blocks and flags in the report (its errors are recorded
/// apart).
pub(crate) fn count_fiber(
    report: &mut EncodeReport,
    fiber: u64,
    points: usize,
    blocks: usize,
    flags: u32,
) {
    report.points += points as u64;
    report.blocks += blocks as u64;
    report.flag(fiber, flags);
}

/// Records a finished fiber in the report and makes its table entry.
fn fiber_end(
    report: &mut EncodeReport,
    fiber: u64,
    points: usize,
    blocks: usize,
    first_block: u32,
    step: f32,
    flags: u32,
) -> FiberEntry {
    count_fiber(report, fiber, points, blocks, flags);
    FiberEntry {
        first_block,
        point_count: points as u32,
        step,
        flags,
    }
}

#[allow(clippy::too_many_arguments)]
fn encode_fiber(
    ctx: &Ctx,
    pts: &[[f32; 3]],
    fiber: u64,
    meas: &FiberMeasure,
    blocks: &mut Vec<u32>,
    report: &mut EncodeReport,
    s: &mut Scratch,
) -> Result<FiberEntry, CodecError> {
    let n = ctx.p.points_per_fiblet as usize;
    let words = ctx.h.block_words as usize;
    let bx = ctx.p.box_transform;
    let scale = bx.scale_mm as f64;
    let FiberStart {
        step,
        mut flags,
        first_block,
        blocks: nb,
    } = fiber_start(ctx, pts, meas, blocks.len() / words);
    let margin_deg = anchor_margin_deg(step, scale);
    // with a bound: the largest worst error (mm) of the fiblets that miss it
    let mut missed_mm = 0.0f64;
    for bi in 0..nb {
        let start = bi * n;
        let count = (pts.len() - start).min(n);
        for j in 0..count {
            let p = pts[start + j];
            s.target[j] = [
                (p[0] as f64 - bx.origin_mm[0] as f64) / scale,
                (p[1] as f64 - bx.origin_mm[1] as f64) / scale,
                (p[2] as f64 - bx.origin_mm[2] as f64) / scale,
            ];
        }
        let (q0, out0) = quantize(s.target[0]);
        let (q1, out1) = if count >= 2 {
            quantize(s.target[1])
        } else {
            (q0, false)
        };
        if out0
            || out1
            || s.target[..count]
                .iter()
                .any(|t| t.iter().any(|v| !(0.0..=1.0).contains(v)))
        {
            flags |= fiber_flags::OUTSIDE_BOX;
        }
        let cap = initial_cap(ctx, &s.target[..count], margin_deg);
        let p0 = q0.map(|v| v as f32 * crate::ANCHOR_SCALE);
        let p1 = q1.map(|v| v as f32 * crate::ANCHOR_SCALE);
        let mut chosen = cap;
        let mut clamped = 0;
        let mut greedy_decoded = false;
        if count >= 3 {
            let c = choose_codes(ctx, s, cap, step, p0, p1, count);
            chosen = c.cap;
            greedy_decoded = c.greedy_decoded;
            clamped = c.clamped;
        }
        let head = (q0, q1, fiber, (bi, nb), count);
        // the largest block (N = 124) is 35 words: no allocation per block
        let mut words_buf = block_words_of(ctx, &s.best_codes, head, chosen);
        let block_pts = &pts[start..start + count];
        if let Some(bound_um) = ctx.p.max_error {
            let bound_mm = bound_um / 1000.0;
            let coord = block_pts
                .iter()
                .flatten()
                .fold(0.0f64, |a, v| a.max((*v as f64).abs()));
            let margin = float32_margin_mm(coord, count as f64 * step as f64 * scale);
            let info = parse_block(&words_buf[..words], ctx.p.points_per_fiblet);
            let mut worst =
                block_worst_mm(ctx, &words_buf[..words], &info, chosen, step, block_pts, s)
                    + margin;
            // NaN (a non-finite input point) misses the bound too
            if worst.is_nan() || worst > bound_mm {
                match bounded_codes(
                    ctx,
                    s,
                    step,
                    (p0, p1),
                    head,
                    block_pts,
                    bound_mm,
                    margin,
                    chosen,
                ) {
                    Ok(b) => {
                        words_buf = b.words;
                        chosen = b.cap;
                        clamped = b.clamped;
                        worst = b.worst_mm;
                        greedy_decoded = false;
                    }
                    Err(reached_mm) => {
                        // go on through the fiber: the error names the bound its worst
                        // fiblet reaches, not its first
                        missed_mm = missed_mm.max(reached_mm);
                        if !ctx.whole_fiber_misses {
                            break;
                        }
                    }
                }
            }
            report.checked_max_error_um = report.checked_max_error_um.max(worst * 1000.0);
        }
        if clamped > 0 {
            flags |= fiber_flags::CLAMPED;
            report.clamped_codes += clamped as u64;
        }
        let words_out = &words_buf[..words];
        let info = parse_block(words_out, ctx.p.points_per_fiblet);
        let lut = &ctx.t.luts[chosen];
        // the reported error is that of the sequential decoder on the very words written
        if greedy_decoded {
            s.decoded[0] = p0;
            s.decoded[1] = p1;
        } else {
            decode_block_seq(ctx.p.mode, lut, step, words_out, &info, &mut s.decoded);
        }
        for j in 0..count {
            let d = to_mm(ctx.h, s.decoded[j]);
            let p = pts[start + j];
            let e = ((d[0] as f64 - p[0] as f64).powi(2)
                + (d[1] as f64 - p[1] as f64).powi(2)
                + (d[2] as f64 - p[2] as f64).powi(2))
            .sqrt();
            report.record_error(e * 1000.0, fiber);
        }
        blocks.extend_from_slice(words_out);
    }
    if missed_mm > 0.0 {
        return Err(CodecError::MaxError {
            fiber,
            bound_um: ctx.p.max_error.unwrap_or(0.0),
            reached_um: missed_mm * 1000.0,
            points_per_fiblet: ctx.p.points_per_fiblet,
        });
    }
    Ok(fiber_end(
        report,
        fiber,
        pts.len(),
        nb,
        first_block,
        step,
        flags,
    ))
}

/// What a block's header words are made of: anchors, fiber, (index, blocks of the fiber), count.
type BlockHead = ([u16; 3], [u16; 3], u64, (usize, usize), usize);

/// A block's words from its head, codes (`codes[j]` for point j ≥ 2) and cap.
fn block_words_of(ctx: &Ctx, codes: &[u8], head: BlockHead, cap: usize) -> [u32; 35] {
    let (q0, q1, fiber, (bi, nb), count) = head;
    let mut w = [0u32; 35];
    for (j, &code) in codes.iter().enumerate().take(count).skip(2) {
        let b = 16 + j;
        w[b / 4] |= (code as u32) << (8 * (b % 4));
    }
    let low7 = match ctx.p.mode {
        Mode::Paper => (bi & 127) as u32,
        Mode::Best => cap as u32,
    };
    let h = block_head(q0, q1, fiber, (bi, nb), count, low7);
    w[..4].copy_from_slice(&h[..4]);
    w[4] |= h[4];
    w
}

/// The largest distance (mm, in f64) from a block's decoded points to the input points, over
/// every decoder order: sequential f32 (the CPU decoders, the GPU's one fiblet a lane), f64,
/// and the parallel-prefix order at every subgroup width 2, 4, 8, … up to the first that gives
/// each lane one slot (wider ones compute the same). NaN when any point is not finite.
fn block_worst_mm(
    ctx: &Ctx,
    words: &[u32],
    info: &BlockInfo,
    cap: usize,
    step: f32,
    pts: &[[f32; 3]],
    s: &mut Scratch,
) -> f64 {
    let lut = &ctx.t.luts[cap];
    let h = ctx.h;
    let mode = ctx.p.mode;
    let n = ctx.p.points_per_fiblet;
    let count = info.count;
    let dist = |d: [f64; 3], p: [f32; 3]| {
        ((d[0] - p[0] as f64).powi(2) + (d[1] - p[1] as f64).powi(2) + (d[2] - p[2] as f64).powi(2))
            .sqrt()
    };
    let mut worst = 0.0f64;
    let mut take = |e: f64| {
        // NaN is kept: nothing compares below it
        if e.is_nan() || worst.is_nan() {
            worst = f64::NAN;
        } else {
            worst = worst.max(e);
        }
    };
    decode_block_seq(mode, lut, step, words, info, &mut s.check);
    for (d, p) in s.check[..count].iter().zip(pts) {
        take(dist(to_mm(h, *d).map(|v| v as f64), *p));
    }
    // f64: the same codes and table values, every other operation in f64
    {
        let p0 = crate::decode::dequant::<f64>(info.q0);
        take(dist(to_mm(h, p0), pts[0]));
        if count >= 2 {
            let p1 = crate::decode::dequant::<f64>(info.q1);
            take(dist(to_mm(h, p1), pts[1]));
            let mut g = anchor_frame(mode, p0, p1);
            let st = step as f64;
            let mut o = [0.0f64; 3];
            for (j, p) in pts.iter().enumerate().take(count).skip(2) {
                let l = lut[block_byte(words, 16 + j) as usize].map(|v| v as f64);
                g = matmul(&g, &l);
                o = [o[0] + st * g[0], o[1] + st * g[3], o[2] + st * g[6]];
                take(dist(
                    to_mm(h, [p1[0] + o[0], p1[1] + o[1], p1[2] + o[2]]),
                    *p,
                ));
            }
        }
    }
    if count >= 3 {
        let slots = n as usize - 2;
        let mut w = 2usize;
        loop {
            decode_block_prefix(
                mode,
                n,
                lut,
                step,
                words,
                info,
                w,
                &mut s.check,
                &mut s.prefix,
            );
            for (d, p) in s.check[..count].iter().zip(pts).skip(2) {
                take(dist(to_mm(h, *d).map(|v| v as f64), *p));
            }
            if w >= slots {
                break;
            }
            w *= 2;
        }
    }
    worst
}

/// Beam widths of the bounded search, tried in turn until one holds the bound.
const BOUNDED_BEAMS: [usize; 2] = [4, 16];

/// Caps the bounded search tries below and above the block's first cap.
const BOUNDED_CAPS_BELOW: usize = 2;
/// See [`BOUNDED_CAPS_BELOW`].
const BOUNDED_CAPS_ABOVE: usize = 4;

/// A block's choice that holds the bound.
struct Bounded {
    words: [u32; 35],
    cap: usize,
    clamped: u32,
    worst_mm: f64,
}

/// Where the first choice misses the bound: every cap, each with a search that drops any
/// candidate point beyond the bound (less the margin), checked in every order; the lowest
/// score that holds. Else the smallest worst error (mm, margin included) seen.
#[allow(clippy::too_many_arguments)]
fn bounded_codes(
    ctx: &Ctx,
    s: &mut Scratch,
    step: f32,
    (p0, p1): ([f32; 3], [f32; 3]),
    head: BlockHead,
    pts: &[[f32; 3]],
    bound_mm: f64,
    margin_mm: f64,
    first_cap: usize,
) -> Result<Bounded, f64> {
    let count = head.4;
    let words = ctx.h.block_words as usize;
    let scale = ctx.p.box_transform.scale_mm as f64;
    // the search measures in box units against f64 targets; the mm conversion and the other
    // orders are checked after it
    let limit = ((bound_mm - margin_mm) / scale).max(0.0) * (1.0 - 1e-6);
    let limit2 = limit * limit;
    let g1 = anchor_frame(ctx.p.mode, p0, p1);
    let ncaps = if ctx.p.per_fiblet_caps {
        ctx.p.caps_deg.len()
    } else {
        1
    };
    let mut best: Option<(f64, Bounded)> = None;
    let mut reached = f64::INFINITY;
    if count < 3 {
        // only anchors: nothing to choose
        let w = block_words_of(ctx, &s.best_codes, head, 0);
        let info = parse_block(&w[..words], ctx.p.points_per_fiblet);
        let e = block_worst_mm(ctx, &w[..words], &info, 0, step, pts, s) + margin_mm;
        return Err(if e.is_nan() { f64::INFINITY } else { e });
    }
    // wider beams only where the narrower ones found nothing: a path that spreads a sharp
    // turn's error over the points before it
    let caps = if ncaps > 1 {
        first_cap.saturating_sub(BOUNDED_CAPS_BELOW)
            ..(first_cap + BOUNDED_CAPS_ABOVE + 1).min(ncaps)
    } else {
        0..1
    };
    for (round, k) in BOUNDED_BEAMS.into_iter().enumerate() {
        let k = k.max(ctx.p.beam_width as usize);
        for c in caps.clone() {
            let lut = &ctx.t.luts[c];
            // the unconstrained run only tells how close a cap comes: once
            let limits: &[f64] = if round == 0 {
                &[limit2, f64::INFINITY]
            } else {
                &[limit2]
            };
            for &lim in limits {
                let (clamped, score) =
                    beam(ctx, lut, c, step, g1, p1, count, s, f64::INFINITY, lim, k);
                if !score.is_finite() {
                    continue;
                }
                let w = block_words_of(ctx, &s.codes, head, c);
                let info = parse_block(&w[..words], ctx.p.points_per_fiblet);
                let e = block_worst_mm(ctx, &w[..words], &info, c, step, pts, s) + margin_mm;
                if e < reached {
                    reached = e;
                }
                if e <= bound_mm && best.as_ref().is_none_or(|b| score < b.0) {
                    best = Some((
                        score,
                        Bounded {
                            words: w,
                            cap: c,
                            clamped,
                            worst_mm: e,
                        },
                    ));
                }
                // the unconstrained run only tells how close this cap comes
                if lim < f64::INFINITY && best.as_ref().is_some_and(|b| b.1.cap == c) {
                    break;
                }
            }
        }
        if best.is_some() {
            break;
        }
    }
    best.map(|b| b.1).ok_or(reached)
}

/// Words 0–3 of block `bi` of `nb` (anchors, fiber id) and the low 16 bits of word 4: the
/// metadata byte (count, begin and end flags) and the spare byte (`low7`: the block's index in
/// paper mode, its cap in best mode; bit 7 the count's seventh bit).
pub(crate) fn block_head(
    q0: [u16; 3],
    q1: [u16; 3],
    fiber: u64,
    (bi, nb): (usize, usize),
    count: usize,
    low7: u32,
) -> [u32; 5] {
    let meta = (count as u32 & 63) | ((bi == 0) as u32) << 7 | ((bi + 1 == nb) as u32) << 6;
    let spare = low7 | ((count as u32 >> 6) & 1) << 7;
    [
        q0[0] as u32 | (q0[1] as u32) << 16,
        q0[2] as u32 | (q1[0] as u32) << 16,
        q1[1] as u32 | (q1[2] as u32) << 16,
        fiber as u32,
        meta | spare << 8,
    ]
}

/// The turn the 16-bit anchors can add to a fiber's own (degrees), at its step in box units.
pub(crate) fn anchor_margin_deg(step: f32, scale_mm: f64) -> f64 {
    let grid_mm = scale_mm / 65535.0;
    let d = (step as f64 * scale_mm).max(1e-9);
    (2.0 * grid_mm / (d - 2.0 * grid_mm).max(d * 0.5))
        .atan()
        .to_degrees()
}

/// The cap a block starts its search from: with per-fiblet caps the narrowest one above its
/// sharpest turn plus the anchor margin, else the stream's only cap.
pub(crate) fn initial_cap(ctx: &Ctx, target: &[[f64; 3]], margin_deg: f64) -> usize {
    if !ctx.p.per_fiblet_caps {
        return 0;
    }
    let mut need = 0.0f64;
    for j in 2..target.len() {
        need = need.max(turn_deg(target[j - 2], target[j - 1], target[j]));
    }
    let need = need + margin_deg;
    ctx.p
        .caps_deg
        .iter()
        .position(|&c| c as f64 >= need)
        .unwrap_or(ctx.p.caps_deg.len() - 1)
}

/// What [`choose_codes`] decided for a block.
pub(crate) struct Choice {
    /// The cap index written in the block.
    pub(crate) cap: usize,
    /// Codes clamped to that cap.
    pub(crate) clamped: u32,
    /// `s.decoded` holds the decoder's points of the chosen codes (one greedy run).
    pub(crate) greedy_decoded: bool,
}

/// The codes of a block of `count` ≥ 3 points (targets in `s.target`) into `s.best_codes`: one
/// run (greedy or beam) per cap tried, from `cap` down `cap_search` caps, then wider while a
/// code clamps (or `cap_search` more), the best score kept.
pub(crate) fn choose_codes(
    ctx: &Ctx,
    s: &mut Scratch,
    cap: usize,
    step: f32,
    p0: [f32; 3],
    p1: [f32; 3],
    count: usize,
) -> Choice {
    let ncaps = ctx.p.caps_deg.len();
    let g1 = anchor_frame(ctx.p.mode, p0, p1);
    // `bound`: the run may stop as soon as it cannot score below it (it then reports an
    // infinite score, and its clamp count is not used)
    let run = |c: usize, s: &mut Scratch, bound: f64| -> (u32, f64) {
        let lut = &ctx.t.luts[c];
        if ctx.p.beam_width <= 1 {
            greedy(ctx, lut, c, step, g1, p1, count, s, bound)
        } else {
            beam(
                ctx,
                lut,
                c,
                step,
                g1,
                p1,
                count,
                s,
                bound,
                f64::INFINITY,
                ctx.p.beam_width as usize,
            )
        }
    };
    let lo = if ctx.p.per_fiblet_caps {
        cap.saturating_sub(ctx.p.cap_search as usize)
    } else {
        cap
    };
    let mut best: Option<(f64, u32, usize)> = None;
    // a run's clamp count matters only where it decides whether to try a wider cap: after the
    // last run of the first loop when the search does not widen anyway, and after every
    // widened run
    let clamp_unused =
        |c: usize| c < cap || ctx.p.cap_search >= 1 || !ctx.p.per_fiblet_caps || cap + 1 >= ncaps;
    let try_cap =
        |c: usize, s: &mut Scratch, best: &mut Option<(f64, u32, usize)>, may_stop: bool| {
            let bound = match best {
                Some(b) if may_stop => b.0,
                _ => f64::INFINITY,
            };
            let (clamped, score) = run(c, s, bound);
            if best.is_none_or(|b| score < b.0) {
                *best = Some((score, clamped, c));
                s.best_codes[..count].copy_from_slice(&s.codes[..count]);
            }
            clamped
        };
    let mut last_clamped = 0;
    let mut runs = 0;
    for c in lo..=cap {
        runs += 1;
        last_clamped = try_cap(c, s, &mut best, clamp_unused(c));
    }
    // a clamped turn (closed-loop corrections can exceed the input's turns): widen
    let mut c = cap;
    let mut wider = 0;
    while ctx.p.per_fiblet_caps && (last_clamped > 0 || wider < ctx.p.cap_search) && c + 1 < ncaps {
        wider += 1;
        c += 1;
        runs += 1;
        last_clamped = try_cap(c, s, &mut best, false);
    }
    let (_, clamped, cap) = best.unwrap_or((0.0, 0, cap));
    Choice {
        cap,
        clamped,
        // greedy's positions are the decoder's (same operations): no second decode
        greedy_decoded: ctx.p.beam_width <= 1 && runs == 1,
    }
}

/// One greedy chain (a block): frame, offset, and its slices of the fiber's buffers.
struct GreedyLane<'a> {
    g: Mat<f32>,
    o: [f32; 3],
    p1: [f32; 3],
    target: &'a [[f64; 3]],
    codes: &'a mut [u8],
    decoded: &'a mut [[f32; 3]],
    clamped: u32,
}

impl GreedyLane<'_> {
    /// Point j of the block: exactly the operations of [`greedy`].
    #[inline(always)]
    fn step(&mut self, ctx: &Ctx, lut: &[Mat<f32>], step: f32, j: usize) {
        let o = self.o;
        let p1 = self.p1;
        let cur = [p1[0] + o[0], p1[1] + o[1], p1[2] + o[2]];
        let (code, c) = nearest_code(ctx, 0, &self.g, cur, self.target[j]);
        self.clamped += c as u32;
        self.codes[j] = code;
        self.g = matmul(&self.g, &lut[code as usize]);
        let g = &self.g;
        self.o = [o[0] + step * g[0], o[1] + step * g[3], o[2] + step * g[6]];
        self.decoded[j] = [p1[0] + self.o[0], p1[1] + self.o[1], p1[2] + self.o[2]];
    }
}

/// A block's lane: anchors written, frame from them.
#[allow(clippy::too_many_arguments)]
fn greedy_lane<'a>(
    mode: Mode,
    n: usize,
    total: usize,
    bi: usize,
    b: GreedyBlock,
    target: &'a [[f64; 3]],
    codes: &'a mut [u8],
    decoded: &'a mut [[f32; 3]],
) -> (usize, GreedyLane<'a>) {
    let start = bi * n;
    let count = (total - start).min(n);
    let (codes, decoded) = (&mut codes[..count], &mut decoded[..count]);
    decoded[0] = b.p0;
    if count >= 2 {
        decoded[1] = b.p1;
    }
    (
        count,
        GreedyLane {
            g: anchor_frame(mode, b.p0, b.p1),
            o: [0.0; 3],
            p1: b.p1,
            target: &target[start..start + count],
            codes,
            decoded,
            clamped: 0,
        },
    )
}

/// [`encode_fiber`] for one cap and no beam (paper mode, or best mode with one cap and beam 1):
/// the same codes, words and report, with two blocks' greedy chains interleaved. Blocks are
/// independent (each re-anchors), and two chains of divisions and square roots keep the core
/// busier than one.
#[allow(clippy::too_many_arguments)]
fn encode_fiber_greedy(
    ctx: &Ctx,
    pts: &[[f32; 3]],
    fiber: u64,
    meas: &FiberMeasure,
    blocks: &mut Vec<u32>,
    sink: &mut Deferred,
    s: &mut Scratch,
) -> FiberEntry {
    let n = ctx.p.points_per_fiblet as usize;
    let words = ctx.h.block_words as usize;
    let bx = ctx.p.box_transform;
    let scale = bx.scale_mm as f64;
    let FiberStart {
        step,
        mut flags,
        first_block,
        blocks: nb,
    } = fiber_start(ctx, pts, meas, blocks.len() / words);
    box_targets(&mut s.ftarget, pts, bx.origin_mm, scale);
    // every code and position a block reads is written first: grow the buffers, never clear
    grow(&mut s.fdecoded, pts.len());
    grow(&mut s.fcodes, pts.len());
    s.fblocks.clear();
    for bi in 0..nb {
        let start = bi * n;
        let count = (pts.len() - start).min(n);
        let t = &s.ftarget[start..start + count];
        let (q0, out0) = quantize(t[0]);
        let (q1, out1) = if count >= 2 {
            quantize(t[1])
        } else {
            (q0, false)
        };
        // no early exit: the comparisons run side by side
        let outside = t
            .as_flattened()
            .iter()
            .fold(false, |a, v| a | !(0.0..=1.0).contains(v));
        if out0 || out1 || outside {
            flags |= fiber_flags::OUTSIDE_BOX;
        }
        let p0 = q0.map(|v| v as f32 * crate::ANCHOR_SCALE);
        let p1 = q1.map(|v| v as f32 * crate::ANCHOR_SCALE);
        s.fblocks.push(GreedyBlock {
            q0,
            q1,
            p0,
            p1,
            clamped: 0,
        });
    }
    let lut = &ctx.t.luts[0][..];
    let mode = ctx.p.mode;
    let total = pts.len();
    let lane = |bi, b, t, c, d| greedy_lane(mode, n, total, bi, b, t, c, d);
    let mut bi = 0;
    let mut codes: &mut [u8] = &mut s.fcodes;
    let mut decoded: &mut [[f32; 3]] = &mut s.fdecoded;
    while bi < nb {
        let len_a = (pts.len() - bi * n).min(n);
        if bi + 1 < nb {
            let len_b = (pts.len() - (bi + 1) * n).min(n);
            let (ca, rest_c) = std::mem::take(&mut codes).split_at_mut(len_a);
            let (cb, rest_c) = rest_c.split_at_mut(len_b);
            let (da, rest_d) = std::mem::take(&mut decoded).split_at_mut(len_a);
            let (db, rest_d) = rest_d.split_at_mut(len_b);
            codes = rest_c;
            decoded = rest_d;
            let (na, mut a) = lane(bi, s.fblocks[bi], &s.ftarget, ca, da);
            let (nb_, mut b) = lane(bi + 1, s.fblocks[bi + 1], &s.ftarget, cb, db);
            // the first block is full (only the last may be short)
            let both = na.min(nb_);
            for j in 2..both {
                a.step(ctx, lut, step, j);
                b.step(ctx, lut, step, j);
            }
            for j in both.max(2)..na {
                a.step(ctx, lut, step, j);
            }
            for j in both.max(2)..nb_ {
                b.step(ctx, lut, step, j);
            }
            let (ka, kb) = (a.clamped, b.clamped);
            s.fblocks[bi].clamped = ka;
            s.fblocks[bi + 1].clamped = kb;
            bi += 2;
        } else {
            let (ca, rest_c) = std::mem::take(&mut codes).split_at_mut(len_a);
            let (da, rest_d) = std::mem::take(&mut decoded).split_at_mut(len_a);
            codes = rest_c;
            decoded = rest_d;
            let (na, mut a) = lane(bi, s.fblocks[bi], &s.ftarget, ca, da);
            for j in 2..na {
                a.step(ctx, lut, step, j);
            }
            s.fblocks[bi].clamped = a.clamped;
            bi += 1;
        }
    }
    for (bi, b) in s.fblocks.iter().enumerate() {
        let start = bi * n;
        let count = (pts.len() - start).min(n);
        let mut words_out = [0u32; 35];
        let words_out = &mut words_out[..words];
        if count >= 3 && b.clamped > 0 {
            flags |= fiber_flags::CLAMPED;
            sink.clamped += b.clamped as u64;
        }
        for j in 2..count {
            let k = 16 + j;
            words_out[k / 4] |= (s.fcodes[start + j] as u32) << (8 * (k % 4));
        }
        let low7 = match ctx.p.mode {
            Mode::Paper => (bi & 127) as u32,
            Mode::Best => 0,
        };
        let head = block_head(b.q0, b.q1, fiber, (bi, nb), count, low7);
        words_out[..4].copy_from_slice(&head[..4]);
        words_out[4] |= head[4];
        // the greedy chain's positions are the sequential decoder's (same operations)
        sink.block_errors(
            ctx.h,
            &s.fdecoded[start..start + count],
            &pts[start..start + count],
        );
        blocks.extend_from_slice(words_out);
    }
    FiberEntry {
        first_block,
        point_count: pts.len() as u32,
        step,
        flags,
    }
}

/// Fibers [`encode_group_greedy`] hands to one task: small, so that two threads share even
/// a group of a few thousand fibers evenly.
const GREEDY_TASK_FIBERS: usize = 64;

/// What [`encode_fiber_greedy`] leaves for the group's report: every point's error (µm), in
/// point order, and the clamped codes.
struct Deferred {
    errors: Vec<f64>,
    clamped: u64,
}

impl Deferred {
    /// The errors of a block's points, as [`EncodeReport::record_error`] would get them.
    fn block_errors(&mut self, h: &StreamHeader, decoded: &[[f32; 3]], pts: &[[f32; 3]]) {
        let from = self.errors.len();
        self.errors.extend(decoded.iter().zip(pts).map(|(d, p)| {
            let d = to_mm(h, *d);
            (d[0] as f64 - p[0] as f64).powi(2)
                + (d[1] as f64 - p[1] as f64).powi(2)
                + (d[2] as f64 - p[2] as f64).powi(2)
        }));
        for e in &mut self.errors[from..] {
            *e = e.sqrt() * 1000.0;
        }
    }
}

/// A group of fibers through [`encode_fiber_greedy`], in tasks of [`GREEDY_TASK_FIBERS`] run
/// in parallel; the group's report is then built in fiber and point order, exactly as the
/// fibers one after the other would have built it (the same sums, in the same order).
fn encode_group_greedy(
    ctx: &Ctx,
    points: &[[f32; 3]],
    offsets: &[u64],
    range: std::ops::Range<usize>,
    first_fiber_id: u64,
    meas: &[FiberMeasure],
) -> (Vec<u32>, Vec<FiberEntry>, EncodeReport) {
    let n = ctx.p.points_per_fiblet;
    let words = ctx.h.block_words as usize;
    let tasks: Vec<usize> = range.clone().step_by(GREEDY_TASK_FIBERS).collect();
    let parts: Vec<(Vec<u32>, Vec<FiberEntry>, Deferred)> = tasks
        .into_par_iter()
        .map(|c| {
            let end = (c + GREEDY_TASK_FIBERS).min(range.end);
            let mut blocks = Vec::new();
            let mut entries = Vec::with_capacity(end - c);
            let mut d = Deferred {
                errors: Vec::with_capacity((offsets[end] - offsets[c]) as usize),
                clamped: 0,
            };
            let mut scratch = Scratch::new(n as usize, 1);
            for i in c..end {
                let pts = &points[offsets[i] as usize..offsets[i + 1] as usize];
                entries.push(encode_fiber_greedy(
                    ctx,
                    pts,
                    first_fiber_id + i as u64,
                    &meas[i],
                    &mut blocks,
                    &mut d,
                    &mut scratch,
                ));
            }
            (blocks, entries, d)
        })
        .collect();
    let mut blocks = Vec::new();
    let mut entries = Vec::with_capacity(range.len());
    let mut report = EncodeReport::default();
    for (b, es, d) in parts {
        let base = (blocks.len() / words) as u32;
        let mut pos = 0;
        for mut e in es {
            let fiber = first_fiber_id + (range.start + entries.len()) as u64;
            let pc = e.point_count as usize;
            record_errors(&mut report, &d.errors[pos..pos + pc], fiber);
            pos += pc;
            count_fiber(&mut report, fiber, pc, e.block_count(n) as usize, e.flags);
            e.first_block += base;
            entries.push(e);
        }
        report.clamped_codes += d.clamped;
        blocks.extend_from_slice(&b);
    }
    (blocks, entries, report)
}

/// [`EncodeReport::record_error`] for each error in order (the same sum, maximum and
/// histogram), with the bin divisions done first, side by side.
pub(crate) fn record_errors(report: &mut EncodeReport, errors: &[f64], fiber: u64) {
    let mut errors = errors;
    if report.error_histogram.is_empty() {
        // the first error sizes the histogram
        let Some((&first, rest)) = errors.split_first() else {
            return;
        };
        report.record_error(first, fiber);
        errors = rest;
    }
    let last = report.error_histogram.len() - 1;
    const CHUNK: usize = 64;
    for e in errors.chunks(CHUNK) {
        let mut q = [0.0f64; CHUNK];
        for (q, e) in q.iter_mut().zip(e) {
            *q = *e / crate::ERROR_BIN_UM;
        }
        for (&e, &q) in e.iter().zip(&q) {
            report.sum_error_um += e;
            if e > report.max_error_um {
                report.max_error_um = e;
                report.worst_fiber = fiber;
            }
            report.error_histogram[(q as usize).min(last)] += 1;
        }
    }
}

/// Makes `v` at least `n` long (what lies there is left as it is).
fn grow<T: Copy + Default>(v: &mut Vec<T>, n: usize) {
    if v.len() < n {
        v.resize(n, T::default());
    }
}

/// The points in box units, (p − origin) / scale in f64, two points (six values) at a time so
/// that the divisions pair up.
fn box_targets(out: &mut Vec<[f64; 3]>, pts: &[[f32; 3]], origin: [f32; 3], scale: f64) {
    let o = origin.map(|v| v as f64);
    let o6 = [o[0], o[1], o[2], o[0], o[1], o[2]];
    grow(out, pts.len());
    let (pairs, rest) = pts.as_chunks::<2>();
    let (opairs, orest) = out[..pts.len()].as_chunks_mut::<2>();
    for (t, p) in opairs.iter_mut().zip(pairs) {
        let p = p.as_flattened();
        let mut v = [0.0f64; 6];
        for k in 0..6 {
            v[k] = (p[k] as f64 - o6[k]) / scale;
        }
        *t = [[v[0], v[1], v[2]], [v[3], v[4], v[5]]];
    }
    for (t, p) in orest.iter_mut().zip(rest) {
        *t = [
            (p[0] as f64 - o[0]) / scale,
            (p[1] as f64 - o[1]) / scale,
            (p[2] as f64 - o[2]) / scale,
        ];
    }
}

/// Candidate codes for the step from `cur` towards `target`, best guess first; returns how many
/// and whether the wanted direction lay beyond the cap.
#[inline(always)]
fn candidates(
    ctx: &Ctx,
    cap: usize,
    g: &Mat<f32>,
    cur: [f32; 3],
    target: [f64; 3],
    out: &mut [u8; 9],
) -> (usize, bool) {
    match &ctx.search {
        None => {
            let l = local_target(g, cur, target);
            let (u, w, clamped) = paper_uv(l, ctx.ratios[cap], ctx.p.compander_gamma as f64);
            out[0] = u + 16 * w;
            let mut n = 1;
            for (du, dw) in [
                (-1i32, 0i32),
                (1, 0),
                (0, -1),
                (0, 1),
                (-1, -1),
                (1, 1),
                (-1, 1),
                (1, -1),
            ] {
                let uu = u as i32 + du;
                let ww = w as i32 + dw;
                if (0..16).contains(&uu) && (0..16).contains(&ww) {
                    out[n] = (uu + 16 * ww) as u8;
                    n += 1;
                }
            }
            (n, clamped)
        }
        Some(search) => {
            let l = local_target(g, cur, target);
            let (x, y, clamped) =
                sunflower_disk_raw(l, ctx.ratios[cap], ctx.p.compander_gamma as f64);
            let n = search.nearest(x, y, &mut out[..BEST_CANDIDATES]);
            (n, clamped)
        }
    }
}

/// The first (best-guess) code of [`candidates`], without the neighbours greedy does not use.
#[inline(always)]
pub(crate) fn nearest_code(
    ctx: &Ctx,
    cap: usize,
    g: &Mat<f32>,
    cur: [f32; 3],
    target: [f64; 3],
) -> (u8, bool) {
    match &ctx.search {
        None => {
            let l = local_target(g, cur, target);
            let (u, w, clamped) = paper_uv(l, ctx.ratios[cap], ctx.p.compander_gamma as f64);
            (u + 16 * w, clamped)
        }
        Some(search) => {
            let l = local_target(g, cur, target);
            let (x, y, clamped) =
                sunflower_disk_raw(l, ctx.ratios[cap], ctx.p.compander_gamma as f64);
            let mut out = [0u8; 1];
            search.nearest(x, y, &mut out);
            (out[0], clamped)
        }
    }
}

/// Codes a best-mode beam extends each partial sequence with (the nearest in the disk).
pub(crate) const BEST_CANDIDATES: usize = 7;

#[allow(clippy::too_many_arguments)]
fn greedy(
    ctx: &Ctx,
    lut: &[Mat<f32>],
    cap: usize,
    step: f32,
    mut g: Mat<f32>,
    p1: [f32; 3],
    count: usize,
    s: &mut Scratch,
    bound: f64,
) -> (u32, f64) {
    let mut o = [0.0f32; 3];
    let mut clamped = 0;
    let mut sum = 0.0f64;
    let mut max = 0.0f64;
    for j in 2..count {
        let cur = [p1[0] + o[0], p1[1] + o[1], p1[2] + o[2]];
        let (code, c) = nearest_code(ctx, cap, &g, cur, s.target[j]);
        clamped += c as u32;
        s.codes[j] = code;
        g = matmul(&g, &lut[code as usize]);
        o = [o[0] + step * g[0], o[1] + step * g[3], o[2] + step * g[6]];
        s.decoded[j] = [p1[0] + o[0], p1[1] + o[1], p1[2] + o[2]];
        let t = s.target[j];
        let e2 = (p1[0] + o[0]) as f64 - t[0];
        let e2 = e2 * e2
            + ((p1[1] + o[1]) as f64 - t[1]).powi(2)
            + ((p1[2] + o[2]) as f64 - t[2]).powi(2);
        sum += e2;
        max = max.max(e2);
        // sum and max only grow (adding e2 ≥ 0 never rounds down), so the final score is at
        // least this one
        if bound < f64::INFINITY && score(sum, max, count) >= bound {
            return (clamped, f64::INFINITY);
        }
    }
    (clamped, score(sum, max, count))
}

/// How a block's code sequence is ranked across caps: mean square plus max square error.
fn score(sum: f64, max: f64, count: usize) -> f64 {
    sum / count.max(1) as f64 + max
}

#[allow(clippy::too_many_arguments)]
fn beam(
    ctx: &Ctx,
    lut: &[Mat<f32>],
    cap: usize,
    step: f32,
    g1: Mat<f32>,
    p1: [f32; 3],
    count: usize,
    s: &mut Scratch,
    bound: f64,
    limit2: f64,
    k: usize,
) -> (u32, f64) {
    s.beams.clear();
    s.beams.push(Beam {
        g: g1,
        o: [0.0; 3],
        cost: 0.0,
        max: 0.0,
    });
    s.hist.clear();
    s.hist_start.clear();
    for j in 2..count {
        s.cands.clear();
        let target = s.target[j];
        for (bi, b) in s.beams.iter().enumerate() {
            let cur = [p1[0] + b.o[0], p1[1] + b.o[1], p1[2] + b.o[2]];
            let mut cand = [0u8; 9];
            let (nc, clamped) = candidates(ctx, cap, &b.g, cur, target, &mut cand);
            {
                for &code in &cand[..nc] {
                    let col = matmul_col0(&b.g, &lut[code as usize]);
                    let o = [
                        b.o[0] + step * col[0],
                        b.o[1] + step * col[1],
                        b.o[2] + step * col[2],
                    ];
                    let p = [p1[0] + o[0], p1[1] + o[1], p1[2] + o[2]];
                    let e2 = (p[0] as f64 - target[0]).powi(2)
                        + (p[1] as f64 - target[1]).powi(2)
                        + (p[2] as f64 - target[2]).powi(2);
                    // a bound's search: no point beyond it (never true without one)
                    if e2 > limit2 {
                        continue;
                    }
                    let c = Cand {
                        cost: b.cost + e2,
                        max: b.max.max(e2),
                        parent: bi as u8,
                        code,
                        clamped,
                        o,
                    };
                    // keep the k best, sorted: the order is total (a parent's codes differ),
                    // so this is exactly the first k of a full sort
                    let len = s.cands.len();
                    if len == k {
                        if cand_order(&c, &s.cands[k - 1]).is_ge() {
                            continue;
                        }
                        s.cands.pop();
                    }
                    let mut i = s.cands.len();
                    while i > 0 && cand_order(&c, &s.cands[i - 1]).is_lt() {
                        i -= 1;
                    }
                    s.cands.insert(i, c);
                }
            }
        }
        if s.cands.is_empty() {
            // every candidate lay beyond the bound's limit
            return (0, f64::INFINITY);
        }
        s.next.clear();
        s.hist_start.push(s.hist.len());
        for c in &s.cands {
            let pb = &s.beams[c.parent as usize];
            let g = matmul(&pb.g, &lut[c.code as usize]);
            s.next.push(Beam {
                g,
                o: c.o,
                cost: c.cost,
                max: c.max,
            });
            s.hist.push((c.parent, c.code, c.clamped));
        }
        std::mem::swap(&mut s.beams, &mut s.next);
        // every final sequence extends one of these beams, and costs only grow: the best
        // final score is at least the smallest score now
        if bound < f64::INFINITY && s.beams.iter().all(|b| score(b.cost, b.max, count) >= bound) {
            return (0, f64::INFINITY);
        }
    }
    // backtrack from the best final beam (index 0 after sorting)
    let mut idx = 0usize;
    let mut clamped = 0;
    for j in (2..count).rev() {
        let (parent, code, c) = s.hist[s.hist_start[j - 2] + idx];
        s.codes[j] = code;
        clamped += c as u32;
        idx = parent as usize;
    }
    let b0 = s.beams[0];
    (clamped, score(b0.cost, b0.max, count))
}
