//! GPU timestamps, for frame times that do not include host overhead.

use std::sync::Arc;

use ash::vk;

use crate::context::Context;
use crate::error::{GpuError, Result};

/// A pool of `count` timestamp queries.
pub struct Timestamps {
    pub raw: vk::QueryPool,
    count: u32,
    ctx: Arc<Context>,
}

impl Timestamps {
    pub fn new(ctx: &Arc<Context>, count: u32) -> Result<Timestamps> {
        if ctx.info.timestamp_valid_bits == 0 {
            return Err(GpuError::MissingFeature {
                device: ctx.info.name.clone(),
                feature: "timestamps on the graphics queue".into(),
            });
        }
        let info = vk::QueryPoolCreateInfo::default()
            .query_type(vk::QueryType::TIMESTAMP)
            .query_count(count);
        // SAFETY: the device is alive; the pool is destroyed in `Drop`.
        let raw = unsafe { ctx.device.create_query_pool(&info, None) }
            .map_err(GpuError::vk("vkCreateQueryPool"))?;
        Ok(Timestamps {
            raw,
            count,
            ctx: ctx.clone(),
        })
    }

    /// Resets every query; record before the first `write` of a submission.
    pub fn reset(&self, cmd: vk::CommandBuffer) {
        // SAFETY: `cmd` is recording; the range is the whole pool.
        unsafe {
            self.ctx
                .device
                .cmd_reset_query_pool(cmd, self.raw, 0, self.count)
        };
    }

    /// Writes timestamp `index` once all earlier work reaches `stage`.
    pub fn write(&self, cmd: vk::CommandBuffer, stage: vk::PipelineStageFlags2, index: u32) {
        debug_assert!(index < self.count);
        // SAFETY: `cmd` is recording; the query was reset in this command buffer.
        unsafe {
            self.ctx
                .device
                .cmd_write_timestamp2(cmd, stage, self.raw, index)
        };
    }

    /// Every query's value in nanoseconds (after the submission has completed).
    pub fn read_ns(&self) -> Result<Vec<f64>> {
        let mut ticks = vec![0u64; self.count as usize];
        // SAFETY: the submission that wrote the queries has completed (`submit` waits), and
        // `ticks` has one u64 per query.
        unsafe {
            self.ctx.device.get_query_pool_results(
                self.raw,
                0,
                &mut ticks,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .map_err(GpuError::vk("vkGetQueryPoolResults"))?;
        let mask = if self.ctx.info.timestamp_valid_bits >= 64 {
            u64::MAX
        } else {
            (1u64 << self.ctx.info.timestamp_valid_bits) - 1
        };
        let period = self.ctx.info.timestamp_period_ns;
        Ok(ticks.iter().map(|&t| (t & mask) as f64 * period).collect())
    }
}

impl Drop for Timestamps {
    fn drop(&mut self) {
        // SAFETY: no submission using the pool is in flight (every `submit` waits).
        unsafe { self.ctx.device.destroy_query_pool(self.raw, None) };
    }
}
