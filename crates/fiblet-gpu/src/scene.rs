//! Tractograms in device memory: raw float32 polylines for the plain-lines pipeline, and the
//! fiblet block array (uploaded exactly as stored) with its per-fiber table for the mesh and
//! compute pipelines.

use std::sync::Arc;

use ash::vk;
use fiblet_codec::{FiberEntry, StreamHeader};

use crate::buffer::Buffer;
use crate::context::Context;
use crate::error::{GpuError, Result};

/// Device memory one may fill with scene data once render targets of `reserved` bytes exist.
/// Leaves a tenth of the heap (at least 256 MiB) for the driver and staging.
pub fn scene_budget(ctx: &Context, reserved: u64) -> u64 {
    let heap = ctx.info.device_local_bytes;
    let margin = (heap / 10).max(256 << 20);
    heap.saturating_sub(margin).saturating_sub(reserved)
}

fn check_budget(ctx: &Context, what: &str, needed: u64, reserved: u64) -> Result<()> {
    let budget = scene_budget(ctx, reserved);
    if needed > budget {
        return Err(GpuError::OverBudget {
            what: what.into(),
            needed,
            budget,
        });
    }
    Ok(())
}

/// Float32 points and one indirect draw per fiber (what existing viewers upload).
pub struct LinesScene {
    pub points: Buffer,
    pub draws: Buffer,
    pub draw_count: u32,
    pub fiber_count: u64,
    pub point_count: u64,
    pub segment_count: u64,
    /// Device bytes of this scene (points and draws).
    pub bytes: u64,
}

impl LinesScene {
    /// Uploads `points` (mm) of fibers `offsets` (fibers + 1 entries from 0).
    /// `reserved`: bytes already taken by render targets, for the budget check.
    pub fn new(
        ctx: &Arc<Context>,
        points: &[[f32; 3]],
        offsets: &[u64],
        reserved: u64,
    ) -> Result<LinesScene> {
        if offsets.is_empty() || offsets[offsets.len() - 1] != points.len() as u64 {
            return Err(GpuError::Scene(
                "offsets do not end at the point count".into(),
            ));
        }
        if points.len() as u64 >= u64::from(u32::MAX) {
            return Err(GpuError::Scene(format!(
                "{} points: the lines pipeline indexes vertices with 32 bits",
                points.len()
            )));
        }
        let fiber_count = (offsets.len() - 1) as u64;
        let point_bytes = points.len() as u64 * 12;
        let draw_bytes = fiber_count.max(1) * 16;
        check_budget(
            ctx,
            "the float32 polylines",
            point_bytes + draw_bytes,
            reserved,
        )?;
        let mut draws: Vec<u32> = Vec::with_capacity(fiber_count as usize * 4);
        let mut segment_count = 0u64;
        for (i, w) in offsets.windows(2).enumerate() {
            if w[1] < w[0] {
                return Err(GpuError::Scene(format!("offsets decrease at fiber {i}")));
            }
            let n = w[1] - w[0];
            if n >= 2 {
                // VkDrawIndirectCommand: vertexCount, instanceCount, firstVertex, firstInstance
                draws.extend_from_slice(&[n as u32, 1, w[0] as u32, i as u32]);
                segment_count += n - 1;
            }
        }
        let draw_count = (draws.len() / 4) as u32;
        let points_buf = Buffer::device_local_with_data(
            ctx,
            "line points",
            vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS,
            bytemuck::cast_slice(points),
        )?;
        if draws.is_empty() {
            draws.extend_from_slice(&[0, 0, 0, 0]);
        }
        let draws_buf = Buffer::device_local_with_data(
            ctx,
            "line draws",
            vk::BufferUsageFlags::INDIRECT_BUFFER,
            bytemuck::cast_slice(&draws),
        )?;
        Ok(LinesScene {
            bytes: points_buf.size + draws_buf.size,
            points: points_buf,
            draws: draws_buf,
            draw_count,
            fiber_count,
            point_count: points.len() as u64,
            segment_count,
        })
    }
}

/// A fiblet stream in device memory.
pub struct FibletScene {
    pub blocks: Buffer,
    /// The per-fiber table, 4 words per fiber (first block, points, step, flags).
    pub fibers: Buffer,
    /// 256 row-major 3×3 f32 rotations per cap.
    pub rotations: Buffer,
    pub fiblet_count: u64,
    pub fiber_count: u64,
    pub point_count: u64,
    pub segment_count: u64,
    pub points_per_fiblet: u32,
    pub block_words: u32,
    /// Codec mode byte (0 paper, 1 best).
    pub mode: u32,
    /// Origin (mm) and mm per box unit.
    pub box_: [f32; 4],
    /// Largest step of any fiber, mm (for the bounding sphere N·δ).
    pub max_step_mm: f32,
    /// Radius of the sphere around a fiblet's first point that holds it and the next fiblet's
    /// first point, the largest over the scene (mm, before float margins).
    pub radius_mm: f32,
    /// Device bytes of blocks + fiber table + rotation tables.
    pub bytes: u64,
    /// Bounding box of the anchors, mm (for the camera).
    pub bounds: ([f32; 3], [f32; 3]),
}

impl FibletScene {
    /// Uploads `blocks` as they are and the fiber table. `reserved`: bytes already taken by
    /// render targets, for the budget check.
    pub fn new(
        ctx: &Arc<Context>,
        header: &StreamHeader,
        blocks: &[u32],
        fibers: &[FiberEntry],
        reserved: u64,
    ) -> Result<FibletScene> {
        header
            .validate()
            .map_err(|e| GpuError::Scene(e.to_string()))?;
        // Any N the codec allows: the mesh pipelines refuse N > 60 when they draw, the compute
        // backend decodes up to 124.
        let n = u32::from(header.points_per_fiblet);
        let words = header.block_words as usize;
        if !blocks.len().is_multiple_of(words) {
            return Err(GpuError::Scene(format!(
                "block array of {} words is not a multiple of {words}",
                blocks.len()
            )));
        }
        let fiblet_count = (blocks.len() / words) as u64;
        if fiblet_count >= u64::from(u32::MAX) / words as u64 {
            return Err(GpuError::Scene(format!(
                "{fiblet_count} fiblets: block words are indexed with 32 bits"
            )));
        }
        let rotations: Vec<f32> = header
            .caps_deg
            .iter()
            .flat_map(|&c| fiblet_codec::rotation_table(header.mode, c, header.compander_gamma))
            .flatten()
            .collect();
        let table: Vec<u8> = fibers.iter().flat_map(|f| f.to_bytes()).collect();
        let needed = blocks.len() as u64 * 4 + table.len() as u64 + rotations.len() as u64 * 4;
        check_budget(ctx, "the fiblet blocks and fiber table", needed, reserved)?;

        let mut max_step = 0.0f32;
        let mut segment_count = 0u64;
        let mut point_count = 0u64;
        for f in fibers {
            if f.step.is_finite() {
                max_step = max_step.max(f.step);
            }
            point_count += u64::from(f.point_count);
            segment_count += u64::from(f.point_count.saturating_sub(1));
        }
        let scale = header.box_transform.scale_mm;
        let origin = header.box_transform.origin_mm;
        // The radius (box units) of a sphere around each fiblet's first point holding all its points and the next fiblet's first point:
        // decoded steps are exactly δ long, so point j lies within |P1 − P0| + (j − 1)·δ of P0,
        // and the join ends at the next anchor. The largest over all fiblets is exact, unlike
        // the paper's N·δ, which irregular or re-anchored fibers can exceed.
        let anchor = |b: &[u32], second: bool| -> [f32; 3] {
            let q = if second {
                [b[1] >> 16, b[2] & 0xFFFF, b[2] >> 16]
            } else {
                [b[0] & 0xFFFF, b[0] >> 16, b[1] & 0xFFFF]
            };
            q.map(|v| v as f32 * fiblet_codec::ANCHOR_SCALE)
        };
        let dist = |a: [f32; 3], b: [f32; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        let mut radius_box = 0.0f32;
        let all: Vec<&[u32]> = blocks.chunks_exact(words).collect();
        for (i, b) in all.iter().enumerate() {
            let p0 = anchor(b, false);
            let meta = b[4] & 0xFF;
            let count = (meta & 63) | (((b[4] >> 8) & 0xFF) >> 7) << 6;
            let step = fibers.get(b[3] as usize).map_or(0.0, |f| {
                if f.step.is_finite() {
                    f.step
                } else {
                    0.0
                }
            });
            let mut r = if count >= 2 {
                dist(anchor(b, true), p0) + count.saturating_sub(2) as f32 * step
            } else {
                0.0
            };
            if meta & 0x40 == 0 {
                if let Some(next) = all.get(i + 1) {
                    r = r.max(dist(anchor(next, false), p0));
                }
            }
            radius_box = radius_box.max(r);
        }
        let (lo, hi) = fiblet_codec::anchor_bounds_mm(header, blocks)
            .unwrap_or((origin, origin.map(|o| o + scale)));
        let blocks_buf = Buffer::device_local_with_data(
            ctx,
            "fiblet blocks",
            vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS,
            bytemuck::cast_slice(blocks),
        )?;
        let fibers_buf = Buffer::device_local_with_data(
            ctx,
            "fiber table",
            vk::BufferUsageFlags::STORAGE_BUFFER,
            &table,
        )?;
        let rotations_buf = Buffer::device_local_with_data(
            ctx,
            "rotation tables",
            vk::BufferUsageFlags::STORAGE_BUFFER,
            bytemuck::cast_slice(&rotations),
        )?;
        Ok(FibletScene {
            bytes: blocks_buf.size + fibers_buf.size + rotations_buf.size,
            blocks: blocks_buf,
            fibers: fibers_buf,
            rotations: rotations_buf,
            fiblet_count,
            fiber_count: fibers.len() as u64,
            point_count,
            segment_count,
            points_per_fiblet: n,
            block_words: words as u32,
            mode: u32::from(header.mode.to_byte()),
            box_: [origin[0], origin[1], origin[2], scale],
            max_step_mm: max_step * scale,
            radius_mm: radius_box * scale,
            bounds: (lo, hi),
        })
    }

    /// Radius (mm) of a sphere around any fiblet's first point that holds the whole fiblet and
    /// the next fiblet's first point (`radius_mm` with room for float rounding).
    pub fn sphere_radius_mm(&self) -> f32 {
        let grid = self.box_[3] / 65535.0;
        self.radius_mm * 1.001 + 2.0 * grid
    }
}
