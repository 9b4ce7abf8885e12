//! Paper-mode encoding with its closed loop run by another processor (the GPU: `fiblet-gpu`'s
//! `encode` module). Each block re-anchors, so blocks are independent: the codec measures the
//! fibers and writes every block's anchors, metadata and first frame ([`Encoder::prepare_offload`]),
//! the other processor runs the greedy closed loop of each block, one block a thread
//! ([`OffloadTables`] holds what it needs, [`run_offload_on_cpu`] is the loop in Rust), and the
//! codec checks what came back and builds the chunk and its report ([`Encoder::finish_offload`]).
//!
//! The loop is the sequential decoder's f32 arithmetic (no fused multiply-add) and the code
//! choice of [`crate::encode`] in f64; a processor that rounds f64 division and square root
//! correctly produces the CPU encoder's bytes and report exactly. The reported error is that of
//! the codes chosen in any case, since the f32 chain is the decoder's.

use crate::decode::{anchor_frame, box_to_mm, matmul, Mat};
use crate::encode::{
    fiber_start, local_target, quantize, record_errors, FiberStart, REPORT_GROUP_FIBERS,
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
}

impl BlockJob {
    /// 32-bit words of [`BlockJob::to_words`].
    pub const WORDS: usize = 24;

    /// The job as the GPU reads it: head, first point, count, step, p0, p1, frame, one pad word.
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
        w
    }
}

/// What the offloaded closed loop needs besides the jobs and the points.
#[derive(Clone, Debug, PartialEq)]
pub struct OffloadTables {
    /// Code → local rotation (row-major f32), the bitstream's table for the stream's one cap.
    pub lut: Vec<[f32; 9]>,
    /// 1 − cos(cap), the code choice's cap ratio.
    pub ratio: f64,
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
    /// What the offloaded loop needs; paper mode (greedy, one cap, no compander) only.
    pub fn offload_tables(&self) -> Result<OffloadTables, CodecError> {
        let p = &self.params;
        if p.mode != Mode::Paper || p.per_fiblet_caps || p.beam_width > 1 {
            return Err(CodecError::Unsupported(
                "the offloaded (GPU) encoder runs paper mode with the greedy loop: use \
                 `--mode paper` without a beam, or the CPU encoder"
                    .into(),
            ));
        }
        if p.compander_gamma != 1.0 || p.caps_deg.len() != 1 {
            return Err(CodecError::Unsupported(
                "the offloaded encoder takes one cap and no compander (paper mode)".into(),
            ));
        }
        Ok(OffloadTables {
            lut: self.tables.luts[0].to_vec(),
            ratio: crate::map::cap_ratio(p.caps_deg[0] as f64),
            origin_mm: p.box_transform.origin_mm,
            scale_mm: p.box_transform.scale_mm,
            points_per_fiblet: p.points_per_fiblet,
            block_words: self.header.block_words,
        })
    }

    /// Measures and checks the chunk as [`Encoder::encode_fibers`] does, then writes each
    /// block's job. The encoder does not move on until [`Encoder::finish_offload`].
    pub fn prepare_offload(
        &self,
        points: &[[f32; 3]],
        offsets: &[u64],
        first_fiber_id: u64,
    ) -> Result<OffloadChunk, CodecError> {
        self.offload_tables()?;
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
        if let Some(b) = (0..nb).find(|&b| {
            let w = &result.blocks[b * words..(b + 1) * words];
            let h = &chunk.jobs[b].head;
            w[..4] != h[..4] || w[4] & 0xffff != h[4]
        }) {
            return Err(CodecError::Format {
                offset: (b * words * 4) as u64,
                what: format!("offloaded block {b} came back with other anchors or metadata"),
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
                    report.points += pc as u64;
                    report.blocks += e.block_count(n) as u64;
                    report.flag(fiber, e.flags);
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
    let target = |p: [f32; 3]| [0, 1, 2].map(|k| (p[k] as f64 - bx.origin_mm[k] as f64) / scale);
    for bi in 0..nb {
        let start = bi * n;
        let count = (pts.len() - start).min(n);
        let (q0, out0) = quantize(target(pts[start]));
        let (q1, out1) = if count >= 2 {
            quantize(target(pts[start + 1]))
        } else {
            (q0, false)
        };
        if out0 || out1 {
            flags |= fiber_flags::OUTSIDE_BOX;
        }
        let p0 = q0.map(|v| v as f32 * ANCHOR_SCALE);
        let p1 = q1.map(|v| v as f32 * ANCHOR_SCALE);
        let begin = bi == 0;
        let end = bi + 1 == nb;
        let meta = (count as u32 & 63) | (begin as u32) << 7 | (end as u32) << 6;
        let spare = (bi & 127) as u32 | ((count as u32 >> 6) & 1) << 7;
        jobs.push(BlockJob {
            head: [
                q0[0] as u32 | (q0[1] as u32) << 16,
                q0[2] as u32 | (q1[0] as u32) << 16,
                q1[1] as u32 | (q1[2] as u32) << 16,
                fiber as u32,
                meta | spare << 8,
            ],
            first_point: (from + start) as u32,
            count: count as u32,
            step,
            p0,
            p1,
            frame: anchor_frame(Mode::Paper, p0, p1),
        });
    }
    FiberEntry {
        first_block: first_block as u32,
        point_count: pts.len() as u32,
        step,
        flags,
    }
}

/// The offloaded loop in Rust, one block after another: what a GPU runs, for tests and for
/// machines without one (the CPU encoder's interleaved path is faster).
pub fn run_offload_on_cpu(
    tables: &OffloadTables,
    jobs: &[BlockJob],
    points: &[[f32; 3]],
) -> OffloadResult {
    let words = tables.block_words as usize;
    let mut out = OffloadResult {
        blocks: vec![0; jobs.len() * words],
        status: vec![0; jobs.len()],
        squared_error_mm2: vec![0.0; points.len()],
    };
    let lut: Vec<Mat<f32>> = tables.lut.clone();
    let origin = tables.origin_mm.map(|v| v as f64);
    let scale = tables.scale_mm as f64;
    let bx = crate::BoxTransform {
        origin_mm: tables.origin_mm,
        scale_mm: tables.scale_mm,
    };
    for (b, job) in jobs.iter().enumerate() {
        let w = &mut out.blocks[b * words..(b + 1) * words];
        w[..5].copy_from_slice(&job.head);
        let first = job.first_point as usize;
        let pts = &points[first..first + job.count as usize];
        let target = |p: [f32; 3]| [0, 1, 2].map(|k| (p[k] as f64 - origin[k]) / scale);
        let mut outside = false;
        let mut clamped = 0u32;
        let mut g = job.frame;
        let mut o = [0.0f32; 3];
        let p1 = job.p1;
        for (j, p) in pts.iter().enumerate() {
            let t = target(*p);
            outside |= t.iter().any(|v| !(0.0..=1.0).contains(v));
            let decoded = match j {
                0 => job.p0,
                1 => p1,
                _ => {
                    let cur = [p1[0] + o[0], p1[1] + o[1], p1[2] + o[2]];
                    let (code, c) = offload_code(tables.ratio, &g, cur, t);
                    clamped += c as u32;
                    let k = 16 + j;
                    w[k / 4] |= (code as u32) << (8 * (k % 4));
                    g = matmul(&g, &lut[code as usize]);
                    let s = job.step;
                    o = [o[0] + s * g[0], o[1] + s * g[3], o[2] + s * g[6]];
                    [p1[0] + o[0], p1[1] + o[1], p1[2] + o[2]]
                }
            };
            let d = box_to_mm(&bx, decoded);
            out.squared_error_mm2[first + j] = (d[0] as f64 - p[0] as f64).powi(2)
                + (d[1] as f64 - p[1] as f64).powi(2)
                + (d[2] as f64 - p[2] as f64).powi(2);
        }
        out.status[b] = clamped | if outside { STATUS_OUTSIDE } else { 0 };
    }
    out
}

/// The paper code of the step from `cur` towards `target`, as the CPU encoder picks it.
fn offload_code(ratio: f64, g: &Mat<f32>, cur: [f32; 3], target: [f64; 3]) -> (u8, bool) {
    let l = local_target(g, cur, target);
    let (u, w, clamped) = crate::map::paper_uv(l, ratio, 1.0);
    (u + 16 * w, clamped)
}
