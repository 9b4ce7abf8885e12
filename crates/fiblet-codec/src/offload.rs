//! Encoding with the code search run by another processor (the GPU: `fiblet-gpu`'s `encode`
//! module). Each block re-anchors, so blocks are independent: the codec measures the fibers and
//! writes every block's anchors, metadata, first frame and first cap
//! ([`Encoder::prepare_offload`]), the other processor searches each block's codes, one block
//! a thread (paper mode's greedy loop, or best mode's caps and beam search; [`OffloadTables`]
//! holds what it needs, [`Encoder::run_offload_on_cpu`] is the same search in Rust), and the
//! codec checks what came back and builds the chunk and its report ([`Encoder::finish_offload`]).
//!
//! The search is [`crate::encode`]'s, operation for operation: the sequential decoder's f32
//! arithmetic (no fused multiply-add) and the code choice in f64 from additions,
//! multiplications, divisions, square roots, truncations and tables only (best mode's compander
//! power included, `map::pow_unit`). A processor that rounds those correctly produces the CPU
//! encoder's bytes and report exactly; the reported error is that of the codes chosen in any
//! case, since the f32 chain is the decoder's.

use crate::decode::{anchor_frame, box_to_mm, decode_block_seq, parse_block, Mat};
use crate::encode::{
    anchor_margin_deg, block_head, choose_codes, count_fiber, fiber_start, initial_cap, quantize,
    record_errors, FiberStart, Scratch, BEST_CANDIDATES, REPORT_GROUP_FIBERS,
};
use crate::input::FiberMeasure;
use crate::{
    fiber_flags, CodecError, EncodeReport, EncodedChunk, Encoder, FiberEntry, Mode, ANCHOR_SCALE,
};
use rayon::prelude::*;

/// One block of an offloaded chunk: what the closed loop starts from.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BlockJob {
    /// Words 0–3 of the block (anchors, fiber id) and the low 16 bits of word 4 (metadata and
    /// spare bytes); the codes go after them, byte 18 onwards.
    pub head: [u32; 5],
    /// The block's first point, an index into the chunk's points.
    pub first_point: u32,
    /// Points of the block (1 to N).
    pub count: u32,
    /// δ in box units.
    pub step: f32,
    /// The dequantised anchors (box units).
    pub p0: [f32; 3],
    pub p1: [f32; 3],
    /// The first frame, row-major (columns: direction, then the two normals).
    pub frame: [f32; 9],
    /// The cap the search starts from (best mode: the narrowest above the block's sharpest
    /// turn plus the anchor margin; paper mode: 0).
    pub cap: u32,
}

impl BlockJob {
    /// 32-bit words of [`BlockJob::to_words`].
    pub const WORDS: usize = 24;

    /// The job as the GPU reads it: head, first point, count, step, p0, p1, frame, cap.
    pub fn to_words(&self) -> [u32; Self::WORDS] {
        let mut w = [0u32; Self::WORDS];
        w[..5].copy_from_slice(&self.head);
        w[5] = self.first_point;
        w[6] = self.count;
        w[7] = self.step.to_bits();
        for k in 0..3 {
            w[8 + k] = self.p0[k].to_bits();
            w[11 + k] = self.p1[k].to_bits();
        }
        for k in 0..9 {
            w[14 + k] = self.frame[k].to_bits();
        }
        w[23] = self.cap;
        w
    }
}

/// Widest beam an offloaded search takes (the GPU keeps the beams in registers and local memory).
pub const OFFLOAD_MAX_BEAM: u16 = 8;

/// What the offloaded search needs besides the jobs and the points.
#[derive(Clone, Debug, PartialEq)]
pub struct OffloadTables {
    pub mode: Mode,
    /// Code → local rotation (row-major f32) of every cap, 256 entries a cap, cap after cap:
    /// the bitstream's tables.
    pub luts: Vec<[f32; 9]>,
    /// 1 − cos(cap) of every cap, the code choice's cap ratios.
    pub ratios: Vec<f64>,
    /// Best mode: the disk radius is t^disk_exponent (0.5 / γ; 0.5, no compander, is √t).
    pub disk_exponent: f64,
    /// Best mode's search: partial sequences kept (1 = greedy), caps tried below the first one,
    /// whether each block picks its cap.
    pub beam_width: u16,
    pub cap_search: u8,
    pub per_fiblet_caps: bool,
    /// Best mode's code search grid (32 × 32 cells over [−1, 1]²): each cell's 16 candidate
    /// codes, sorted, and their disk points.
    pub search_codes: Vec<[u8; 16]>,
    pub search_x: Vec<[f64; 16]>,
    pub search_y: Vec<[f64; 16]>,
    /// Nearest codes a beam extends each sequence with.
    pub candidates: u32,
    /// The portable power's table (`map::PowTable`: 1/cⱼ, ln cⱼ, 2^(j/64), the two series,
    /// ln 2 / 64 and 64 / ln 2), as `map::pow_unit` reads it.
    pub power_constants: Vec<f64>,
    /// Box: mm = origin + scale · unit (targets are (p − origin) / scale in f64).
    pub origin_mm: [f32; 3],
    pub scale_mm: f32,
    /// Points per fiblet and 32-bit words per block.
    pub points_per_fiblet: u16,
    pub block_words: u16,
}

/// A chunk whose blocks wait for their codes.
#[derive(Clone, Debug)]
pub struct OffloadChunk {
    pub first_fiber: u64,
    /// One job a block, in block order.
    pub jobs: Vec<BlockJob>,
    /// Points of the chunk.
    pub point_count: usize,
    /// Entries with first blocks relative to the chunk; flags from the measure and the anchors.
    entries: Vec<FiberEntry>,
}

/// What the offloaded loop returns, per block and per point.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OffloadResult {
    /// Every block, whole: the job's head, then the codes (zero after the last point).
    pub blocks: Vec<u32>,
    /// Per block: codes clamped to the cap in the low 16 bits; bit 31 when a point of the block
    /// lies outside the box.
    pub status: Vec<u32>,
    /// Per point: squared distance in mm² between the decoded point (converted to mm in f32) and
    /// the input point, in f64.
    pub squared_error_mm2: Vec<f64>,
}

/// Bit of [`OffloadResult::status`]: a point lies outside the box.
pub const STATUS_OUTSIDE: u32 = 1 << 31;

impl Encoder {
    /// What the offloaded search needs: paper mode with the greedy loop, or best mode with a
    /// beam of at most [`OFFLOAD_MAX_BEAM`].
    pub fn offload_tables(&self) -> Result<OffloadTables, CodecError> {
        self.check_offloadable()?;
        let p = &self.params;
        let search = crate::map::SunflowerSearch::shared();
        Ok(OffloadTables {
            mode: p.mode,
            luts: self
                .tables
                .luts
                .iter()
                .flat_map(|l| l.iter().copied())
                .collect(),
            ratios: p
                .caps_deg
                .iter()
                .map(|&c| crate::map::cap_ratio(c as f64))
                .collect(),
            disk_exponent: 0.5 / p.compander_gamma as f64,
            beam_width: p.beam_width.max(1),
            cap_search: p.cap_search,
            per_fiblet_caps: p.per_fiblet_caps,
            search_codes: search.cells.clone(),
            search_x: search.cell_x.clone(),
            search_y: search.cell_y.clone(),
            candidates: BEST_CANDIDATES as u32,
            power_constants: crate::map::PowTable::shared().values.clone(),
            origin_mm: p.box_transform.origin_mm,
            scale_mm: p.box_transform.scale_mm,
            points_per_fiblet: p.points_per_fiblet,
            block_words: self.header.block_words,
        })
    }

    /// The offloaded search runs paper mode's greedy loop (one cap, no compander) and best
    /// mode with beams of at most [`OFFLOAD_MAX_BEAM`].
    fn check_offloadable(&self) -> Result<(), CodecError> {
        let p = &self.params;
        if p.max_error.is_some() {
            // the bound's checks and fallbacks (other caps, wider beams) run in the CPU encoder
            return Err(CodecError::Unsupported(
                "the offloaded (GPU) encoder does not hold a max-error bound: use the CPU encoder"
                    .into(),
            ));
        }
        match p.mode {
            Mode::Paper if p.beam_width > 1 || p.per_fiblet_caps || p.caps_deg.len() != 1 => {
                Err(CodecError::Unsupported(
                    "the offloaded (GPU) encoder runs paper mode with the greedy loop and one cap: \
                     drop the beam, or use the CPU encoder"
                        .into(),
                ))
            }
            Mode::Paper if p.compander_gamma != 1.0 => Err(CodecError::Unsupported(
                "the offloaded encoder runs paper mode without a compander".into(),
            )),
            Mode::Best if p.beam_width > OFFLOAD_MAX_BEAM => Err(CodecError::Unsupported(format!(
                "the offloaded (GPU) encoder keeps at most {OFFLOAD_MAX_BEAM} beams, not {}: \
                 use a narrower beam or the CPU encoder",
                p.beam_width
            ))),
            _ => Ok(()),
        }
    }

    /// Measures and checks the chunk as [`Encoder::encode_fibers`] does, then writes each
    /// block's job. The encoder does not move on until [`Encoder::finish_offload`].
    pub fn prepare_offload(
        &self,
        points: &[[f32; 3]],
        offsets: &[u64],
        first_fiber_id: u64,
    ) -> Result<OffloadChunk, CodecError> {
        self.check_offloadable()?;
        let meas = self.measure_chunk(points, offsets, first_fiber_id)?;
        let n = self.params.points_per_fiblet as usize;
        let nf = offsets.len() - 1;
        let mut first_blocks = Vec::with_capacity(nf + 1);
        let mut total = 0usize;
        for i in 0..nf {
            first_blocks.push(total);
            total += ((offsets[i + 1] - offsets[i]) as usize).div_ceil(n);
        }
        first_blocks.push(total);
        if total > u32::MAX as usize || points.len() > u32::MAX as usize {
            return Err(CodecError::Limit(
                "an offloaded chunk holds at most 2³² points and blocks: feed smaller chunks"
                    .into(),
            ));
        }
        let ctx = self.ctx();
        let groups: Vec<usize> = (0..nf).step_by(REPORT_GROUP_FIBERS).collect();
        let parts: Vec<(Vec<BlockJob>, Vec<FiberEntry>)> = groups
            .into_par_iter()
            .map(|g| {
                let end = (g + REPORT_GROUP_FIBERS).min(nf);
                let mut jobs = Vec::with_capacity(first_blocks[end] - first_blocks[g]);
                let mut entries = Vec::with_capacity(end - g);
                for i in g..end {
                    let from = offsets[i] as usize;
                    let pts = &points[from..offsets[i + 1] as usize];
                    entries.push(fiber_jobs(
                        &ctx,
                        pts,
                        from,
                        first_fiber_id + i as u64,
                        &meas[i],
                        first_blocks[i],
                        &mut jobs,
                    ));
                }
                (jobs, entries)
            })
            .collect();
        let mut jobs = Vec::with_capacity(total);
        let mut entries = Vec::with_capacity(nf);
        for (j, e) in parts {
            jobs.extend(j);
            entries.extend(e);
        }
        Ok(OffloadChunk {
            first_fiber: first_fiber_id,
            jobs,
            point_count: points.len(),
            entries,
        })
    }

    /// Checks the offloaded results against the chunk's jobs and builds the encoded chunk, its
    /// report in the order [`Encoder::encode_fibers`] builds it; the encoder moves on.
    pub fn finish_offload(
        &mut self,
        chunk: OffloadChunk,
        result: &OffloadResult,
    ) -> Result<EncodedChunk, CodecError> {
        if chunk.first_fiber != self.header.fiber_count {
            return Err(CodecError::Parameter(format!(
                "offloaded chunk starts at fiber {} but fiber {} is next: finish chunks in order",
                chunk.first_fiber, self.header.fiber_count
            )));
        }
        let words = self.header.block_words as usize;
        let nb = chunk.jobs.len();
        if result.blocks.len() != nb * words
            || result.status.len() != nb
            || result.squared_error_mm2.len() != chunk.point_count
        {
            return Err(CodecError::Input(format!(
                "offloaded results hold {} words, {} statuses and {} errors for {nb} blocks of \
                 {words} words and {} points",
                result.blocks.len(),
                result.status.len(),
                result.squared_error_mm2.len(),
                chunk.point_count
            )));
        }
        // best mode's search writes the cap it chose in the spare byte's low 7 bits
        let (cap_bits, ncaps) = match self.params.mode {
            Mode::Paper => (0, 1),
            Mode::Best => (0x7f00, self.params.caps_deg.len() as u32),
        };
        if let Some(b) = (0..nb).find(|&b| {
            let w = &result.blocks[b * words..(b + 1) * words];
            let h = &chunk.jobs[b].head;
            w[..4] != h[..4] || w[4] & 0xffff & !cap_bits != h[4] || (w[4] & cap_bits) >> 8 >= ncaps
        }) {
            return Err(CodecError::Format {
                offset: (b * words * 4) as u64,
                what: format!(
                    "offloaded block {b} came back with other anchors or metadata, or a cap \
                     beyond the table"
                ),
            });
        }
        let n = self.params.points_per_fiblet;
        let nf = chunk.entries.len();
        let groups: Vec<usize> = (0..nf).step_by(REPORT_GROUP_FIBERS).collect();
        let entries = &chunk.entries;
        let first_fiber = chunk.first_fiber;
        let parts: Vec<(Vec<u32>, Vec<FiberEntry>, EncodeReport)> = groups
            .into_par_iter()
            .map(|g| {
                let end = (g + REPORT_GROUP_FIBERS).min(nf);
                let b0 = entries[g].first_block as usize;
                let b1 = entries[end - 1].first_block as usize
                    + entries[end - 1].block_count(n) as usize;
                let mut report = EncodeReport::default();
                let mut out = Vec::with_capacity(end - g);
                let mut errors = Vec::new();
                for (i, e) in entries.iter().enumerate().take(end).skip(g) {
                    let fiber = first_fiber + i as u64;
                    let mut e = *e;
                    let first = e.first_block as usize;
                    for b in first..first + e.block_count(n) as usize {
                        let s = result.status[b];
                        let clamped = s & 0xffff;
                        if s & STATUS_OUTSIDE != 0 {
                            e.flags |= fiber_flags::OUTSIDE_BOX;
                        }
                        if chunk.jobs[b].count >= 3 && clamped > 0 {
                            e.flags |= fiber_flags::CLAMPED;
                            report.clamped_codes += clamped as u64;
                        }
                    }
                    let pc = e.point_count as usize;
                    let from = chunk.jobs.get(first).map_or(0, |j| j.first_point as usize);
                    errors.clear();
                    errors.extend(
                        result.squared_error_mm2[from..from + pc]
                            .iter()
                            .map(|e2| e2.sqrt() * 1000.0),
                    );
                    record_errors(&mut report, &errors, fiber);
                    count_fiber(&mut report, fiber, pc, e.block_count(n) as usize, e.flags);
                    e.first_block -= b0 as u32;
                    out.push(e);
                }
                (result.blocks[b0 * words..b1 * words].to_vec(), out, report)
            })
            .collect();
        self.assemble(parts, chunk.first_fiber, chunk.point_count)
    }
}

/// A fiber's jobs (appended to `jobs`) and its entry, as [`crate::encode`]'s greedy path
/// starts its blocks.
fn fiber_jobs(
    ctx: &crate::encode::Ctx,
    pts: &[[f32; 3]],
    from: usize,
    fiber: u64,
    meas: &FiberMeasure,
    first_block: usize,
    jobs: &mut Vec<BlockJob>,
) -> FiberEntry {
    let n = ctx.p.points_per_fiblet as usize;
    let bx = ctx.p.box_transform;
    let scale = bx.scale_mm as f64;
    let FiberStart {
        step,
        mut flags,
        blocks: nb,
        ..
    } = fiber_start(ctx, pts, meas, first_block);
    let mode = ctx.p.mode;
    let margin_deg = anchor_margin_deg(step, scale);
    let target = |p: &[f32; 3]| [0, 1, 2].map(|k| (p[k] as f64 - bx.origin_mm[k] as f64) / scale);
    let mut targets = Vec::with_capacity(if ctx.p.per_fiblet_caps { n } else { 0 });
    for bi in 0..nb {
        let start = bi * n;
        let count = (pts.len() - start).min(n);
        let cap = if ctx.p.per_fiblet_caps {
            targets.clear();
            targets.extend(pts[start..start + count].iter().map(target));
            initial_cap(ctx, &targets, margin_deg)
        } else {
            0
        };
        let (q0, out0) = quantize(target(&pts[start]));
        let (q1, out1) = if count >= 2 {
            quantize(target(&pts[start + 1]))
        } else {
            (q0, false)
        };
        if out0 || out1 {
            flags |= fiber_flags::OUTSIDE_BOX;
        }
        let p0 = q0.map(|v| v as f32 * ANCHOR_SCALE);
        let p1 = q1.map(|v| v as f32 * ANCHOR_SCALE);
        // best mode's search writes the block's cap in the spare byte
        let low7 = match mode {
            Mode::Paper => (bi & 127) as u32,
            Mode::Best => 0,
        };
        jobs.push(BlockJob {
            head: block_head(q0, q1, fiber, (bi, nb), count, low7),
            first_point: (from + start) as u32,
            count: count as u32,
            step,
            p0,
            p1,
            frame: anchor_frame(mode, p0, p1),
            cap: cap as u32,
        });
    }
    FiberEntry {
        first_block: first_block as u32,
        point_count: pts.len() as u32,
        step,
        flags,
    }
}

impl Encoder {
    /// The offloaded search in Rust, one block after another: what a GPU runs, for tests and
    /// for machines without one (the CPU encoder itself is faster).
    pub fn run_offload_on_cpu(&self, jobs: &[BlockJob], points: &[[f32; 3]]) -> OffloadResult {
        let ctx = self.ctx();
        let n = self.params.points_per_fiblet;
        let words = self.header.block_words as usize;
        let mut out = OffloadResult {
            blocks: vec![0; jobs.len() * words],
            status: vec![0; jobs.len()],
            squared_error_mm2: vec![0.0; points.len()],
        };
        let bx = self.params.box_transform;
        let origin = bx.origin_mm.map(|v| v as f64);
        let scale = bx.scale_mm as f64;
        let mut s = Scratch::new(n as usize, self.params.beam_width as usize);
        for (b, job) in jobs.iter().enumerate() {
            let w = &mut out.blocks[b * words..(b + 1) * words];
            w[..5].copy_from_slice(&job.head);
            let first = job.first_point as usize;
            let count = job.count as usize;
            let pts = &points[first..first + count];
            for (t, p) in s.target.iter_mut().zip(pts) {
                *t = [0, 1, 2].map(|k| (p[k] as f64 - origin[k]) / scale);
            }
            let outside = s.target[..count]
                .iter()
                .any(|t| t.iter().any(|v| !(0.0..=1.0).contains(v)));
            let mut cap = job.cap as usize;
            let mut clamped = 0;
            if count >= 3 {
                let c = choose_codes(&ctx, &mut s, cap, job.step, job.p0, job.p1, count);
                cap = c.cap;
                clamped = c.clamped;
                for j in 2..count {
                    let k = 16 + j;
                    w[k / 4] |= (s.best_codes[j] as u32) << (8 * (k % 4));
                }
            }
            if self.params.mode == Mode::Best {
                w[4] |= (cap as u32) << 8;
            }
            let info = parse_block(w, n);
            let lut: &[Mat<f32>] = &self.tables.luts[cap];
            decode_block_seq(self.params.mode, lut, job.step, w, &info, &mut s.decoded);
            for (j, p) in pts.iter().enumerate() {
                let d = box_to_mm(&bx, s.decoded[j]);
                out.squared_error_mm2[first + j] = (d[0] as f64 - p[0] as f64).powi(2)
                    + (d[1] as f64 - p[1] as f64).powi(2)
                    + (d[2] as f64 - p[2] as f64).powi(2);
            }
            out.status[b] = clamped | if outside { STATUS_OUTSIDE } else { 0 };
        }
        out
    }
}
