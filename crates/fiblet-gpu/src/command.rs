//! One-shot command submission and the barriers the passes need.

use std::sync::Arc;

use ash::vk;

use crate::context::Context;
use crate::error::{GpuError, Result};

/// Records commands with `record`, submits them and waits for them to finish.
///
/// Waiting on every submission keeps resource lifetimes trivial (nothing in flight once this
/// returns); frame timing uses GPU timestamps, so the wait does not distort measurements.
pub fn submit<F>(ctx: &Arc<Context>, record: F) -> Result<()>
where
    F: FnOnce(vk::CommandBuffer) -> Result<()>,
{
    let pool = ctx
        .command_pool
        .lock()
        .map_err(|_| GpuError::Parameter("command pool lock poisoned".into()))?;
    // SAFETY: the pool is locked for the whole recording and submission, so no other thread
    // allocates from it or uses the queue; the fence wait makes the command buffer idle before
    // it is freed.
    unsafe {
        let alloc = vk::CommandBufferAllocateInfo::default()
            .command_pool(*pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        let cmd = ctx
            .device
            .allocate_command_buffers(&alloc)
            .map_err(GpuError::vk("vkAllocateCommandBuffers"))?[0];
        let free = |ctx: &Context| ctx.device.free_command_buffers(*pool, &[cmd]);
        let begin = vk::CommandBufferBeginInfo::default()
            .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
        if let Err(e) = ctx.device.begin_command_buffer(cmd, &begin) {
            free(ctx);
            return Err(GpuError::vk("vkBeginCommandBuffer")(e));
        }
        let recorded = record(cmd);
        let ended = ctx.device.end_command_buffer(cmd);
        if let Err(e) = recorded {
            free(ctx);
            return Err(e);
        }
        if let Err(e) = ended {
            free(ctx);
            return Err(GpuError::vk("vkEndCommandBuffer")(e));
        }
        let fence = match ctx
            .device
            .create_fence(&vk::FenceCreateInfo::default(), None)
        {
            Ok(f) => f,
            Err(e) => {
                free(ctx);
                return Err(GpuError::vk("vkCreateFence")(e));
            }
        };
        let cmds = [cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        let result = ctx
            .device
            .queue_submit(ctx.queue, &submit, fence)
            .map_err(GpuError::vk("vkQueueSubmit"))
            .and_then(|_| {
                ctx.device
                    .wait_for_fences(&[fence], true, u64::MAX)
                    .map_err(GpuError::vk("vkWaitForFences"))
            });
        ctx.device.destroy_fence(fence, None);
        free(ctx);
        result
    }
}

/// Everything written before is visible to everything after (coarse; used between passes).
pub fn full_barrier(ctx: &Context, cmd: vk::CommandBuffer) {
    let barrier = [vk::MemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::ALL_COMMANDS)
        .src_access_mask(vk::AccessFlags2::MEMORY_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::ALL_COMMANDS)
        .dst_access_mask(vk::AccessFlags2::MEMORY_READ | vk::AccessFlags2::MEMORY_WRITE)];
    let dep = vk::DependencyInfo::default().memory_barriers(&barrier);
    // SAFETY: `cmd` is in the recording state (callers are inside `submit`).
    unsafe { ctx.device.cmd_pipeline_barrier2(cmd, &dep) };
}

/// Moves `image` from `old` to `new` layout, making prior writes visible to all later work.
pub fn image_barrier(
    ctx: &Context,
    cmd: vk::CommandBuffer,
    image: vk::Image,
    aspect: vk::ImageAspectFlags,
    old: vk::ImageLayout,
    new: vk::ImageLayout,
) {
    let barrier = [vk::ImageMemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::ALL_COMMANDS)
        .src_access_mask(vk::AccessFlags2::MEMORY_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::ALL_COMMANDS)
        .dst_access_mask(vk::AccessFlags2::MEMORY_READ | vk::AccessFlags2::MEMORY_WRITE)
        .old_layout(old)
        .new_layout(new)
        .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .image(image)
        .subresource_range(vk::ImageSubresourceRange {
            aspect_mask: aspect,
            base_mip_level: 0,
            level_count: vk::REMAINING_MIP_LEVELS,
            base_array_layer: 0,
            layer_count: 1,
        })];
    let dep = vk::DependencyInfo::default().image_memory_barriers(&barrier);
    // SAFETY: `cmd` is recording and `image` is alive until the submission completes.
    unsafe { ctx.device.cmd_pipeline_barrier2(cmd, &dep) };
}

/// Fills a buffer with a 32-bit value (e.g. zeroing counters).
pub fn fill_buffer(ctx: &Context, cmd: vk::CommandBuffer, buffer: vk::Buffer, value: u32) {
    // SAFETY: `cmd` is recording, the buffer was created with TRANSFER_DST (callers' contract).
    unsafe {
        ctx.device
            .cmd_fill_buffer(cmd, buffer, 0, vk::WHOLE_SIZE, value)
    };
}

/// Dispatches `x × y × z` workgroups of the bound compute pipeline.
pub fn dispatch(ctx: &Context, cmd: vk::CommandBuffer, x: u32, y: u32, z: u32) {
    // SAFETY: `cmd` is recording with a compute pipeline bound and its descriptors pushed
    // (callers bind and push first).
    unsafe { ctx.device.cmd_dispatch(cmd, x, y, z) };
}

/// Records an inline update of the start of `buffer` with `data` (at most 65536 bytes, a
/// multiple of 4: per-frame parameter blocks).
pub fn update_buffer(ctx: &Context, cmd: vk::CommandBuffer, buffer: vk::Buffer, data: &[u8]) {
    debug_assert!(data.len() <= 65536 && data.len().is_multiple_of(4));
    // SAFETY: `cmd` is recording outside a render pass; callers pass a buffer created with
    // TRANSFER_DST that holds at least `data.len()` bytes.
    unsafe { ctx.device.cmd_update_buffer(cmd, buffer, 0, data) };
}
