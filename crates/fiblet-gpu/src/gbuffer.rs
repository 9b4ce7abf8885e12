//! The G-buffer every backend writes and every shading pass reads.
//!
//! Three images of the same size, always kept in `GENERAL` layout between passes so that any
//! backend may write them as colour/depth attachments (mesh, lines) or as storage images and
//! copies (a compute rasterizer's resolve pass):
//! - `depth`: D32_SFLOAT, window-space depth (0 near, 1 far, cleared to 1). A compute resolve
//!   writes it with `vkCmdCopyBufferToImage` from a buffer of f32 (it has `TRANSFER_DST`).
//! - `fiber_id`: R32_UINT, 0 = background, else fiber index + 1.
//! - `tangent`: R32_UINT, the unit segment direction in world space, octahedral-encoded as two
//!   snorm16 (`pack_direction` in shaders/common.glsl; [`pack_direction`] here).
//! - `point`: R32_UINT, the index within its fiber of the drawn segment's first point (per-point
//!   colour maps; 0 where the backend has none: the float32 lines pipeline).

use std::sync::Arc;

use ash::vk;

use crate::command;
use crate::context::Context;
use crate::error::{GpuError, Result};
use crate::image::{Image, ImageDesc};

pub const DEPTH_FORMAT: vk::Format = vk::Format::D32_SFLOAT;
pub const FIBER_ID_FORMAT: vk::Format = vk::Format::R32_UINT;
pub const TANGENT_FORMAT: vk::Format = vk::Format::R32_UINT;
pub const POINT_FORMAT: vk::Format = vk::Format::R32_UINT;
/// Colour attachment formats in attachment order (fiber id at location 0, tangent at 1, point
/// at 2).
pub const COLOR_FORMATS: [vk::Format; 3] = [FIBER_ID_FORMAT, TANGENT_FORMAT, POINT_FORMAT];
/// The layout every G-buffer image is in between passes.
pub const LAYOUT: vk::ImageLayout = vk::ImageLayout::GENERAL;

pub struct GBuffer {
    pub width: u32,
    pub height: u32,
    pub depth: Image,
    pub fiber_id: Image,
    pub tangent: Image,
    pub point: Image,
    ctx: Arc<Context>,
}

impl GBuffer {
    pub fn new(ctx: &Arc<Context>, width: u32, height: u32) -> Result<GBuffer> {
        let color_usage = vk::ImageUsageFlags::COLOR_ATTACHMENT
            | vk::ImageUsageFlags::STORAGE
            | vk::ImageUsageFlags::TRANSFER_SRC
            | vk::ImageUsageFlags::TRANSFER_DST;
        let make = |name, format, usage| {
            Image::new(
                ctx,
                &ImageDesc {
                    name,
                    format,
                    width,
                    height,
                    usage,
                },
            )
        };
        let depth = make(
            "gbuffer depth",
            DEPTH_FORMAT,
            vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT
                | vk::ImageUsageFlags::SAMPLED
                | vk::ImageUsageFlags::TRANSFER_SRC
                | vk::ImageUsageFlags::TRANSFER_DST,
        )?;
        let fiber_id = make("gbuffer fiber id", FIBER_ID_FORMAT, color_usage)?;
        let tangent = make("gbuffer tangent", TANGENT_FORMAT, color_usage)?;
        let point = make("gbuffer point", POINT_FORMAT, color_usage)?;
        let g = GBuffer {
            width,
            height,
            depth,
            fiber_id,
            tangent,
            point,
            ctx: ctx.clone(),
        };
        command::submit(ctx, |cmd| {
            for img in [&g.depth, &g.fiber_id, &g.tangent, &g.point] {
                command::image_barrier(
                    ctx,
                    cmd,
                    img.raw,
                    img.aspect(),
                    vk::ImageLayout::UNDEFINED,
                    LAYOUT,
                );
            }
            Ok(())
        })?;
        Ok(g)
    }

    /// Device memory of the three images.
    pub fn bytes(&self) -> u64 {
        self.depth.bytes + self.fiber_id.bytes + self.tangent.bytes + self.point.bytes
    }

    /// Clears ids and tangents to 0 and depth to 1 (far).
    pub fn record_clear(&self, cmd: vk::CommandBuffer) {
        let range = |aspect| vk::ImageSubresourceRange {
            aspect_mask: aspect,
            base_mip_level: 0,
            level_count: 1,
            base_array_layer: 0,
            layer_count: 1,
        };
        let zero = vk::ClearColorValue { uint32: [0; 4] };
        let far = vk::ClearDepthStencilValue {
            depth: 1.0,
            stencil: 0,
        };
        // SAFETY: `cmd` is recording; the images are alive and in `LAYOUT`, which clears allow.
        unsafe {
            let d = &self.ctx.device;
            d.cmd_clear_color_image(
                cmd,
                self.fiber_id.raw,
                LAYOUT,
                &zero,
                &[range(vk::ImageAspectFlags::COLOR)],
            );
            for img in [&self.tangent, &self.point] {
                d.cmd_clear_color_image(
                    cmd,
                    img.raw,
                    LAYOUT,
                    &zero,
                    &[range(vk::ImageAspectFlags::COLOR)],
                );
            }
            d.cmd_clear_depth_stencil_image(
                cmd,
                self.depth.raw,
                LAYOUT,
                &far,
                &[range(vk::ImageAspectFlags::DEPTH)],
            );
        }
        command::full_barrier(&self.ctx, cmd);
    }

    /// Begins dynamic rendering into the G-buffer (contents kept), with viewport and scissor
    /// covering it.
    pub fn begin_rendering(&self, cmd: vk::CommandBuffer) {
        let color = [
            vk::RenderingAttachmentInfo::default()
                .image_view(self.fiber_id.view)
                .image_layout(LAYOUT)
                .load_op(vk::AttachmentLoadOp::LOAD)
                .store_op(vk::AttachmentStoreOp::STORE),
            vk::RenderingAttachmentInfo::default()
                .image_view(self.tangent.view)
                .image_layout(LAYOUT)
                .load_op(vk::AttachmentLoadOp::LOAD)
                .store_op(vk::AttachmentStoreOp::STORE),
            vk::RenderingAttachmentInfo::default()
                .image_view(self.point.view)
                .image_layout(LAYOUT)
                .load_op(vk::AttachmentLoadOp::LOAD)
                .store_op(vk::AttachmentStoreOp::STORE),
        ];
        let depth = vk::RenderingAttachmentInfo::default()
            .image_view(self.depth.view)
            .image_layout(LAYOUT)
            .load_op(vk::AttachmentLoadOp::LOAD)
            .store_op(vk::AttachmentStoreOp::STORE);
        let area = vk::Rect2D {
            offset: vk::Offset2D::default(),
            extent: vk::Extent2D {
                width: self.width,
                height: self.height,
            },
        };
        let info = vk::RenderingInfo::default()
            .render_area(area)
            .layer_count(1)
            .color_attachments(&color)
            .depth_attachment(&depth);
        let viewport = vk::Viewport {
            x: 0.0,
            y: 0.0,
            width: self.width as f32,
            height: self.height as f32,
            min_depth: 0.0,
            max_depth: 1.0,
        };
        // SAFETY: `cmd` is recording outside a render pass; the attachments are alive.
        unsafe {
            let d = &self.ctx.device;
            d.cmd_begin_rendering(cmd, &info);
            d.cmd_set_viewport(cmd, 0, &[viewport]);
            d.cmd_set_scissor(cmd, 0, &[area]);
        }
    }

    pub fn end_rendering(&self, cmd: vk::CommandBuffer) {
        // SAFETY: paired with `begin_rendering` in the same command buffer.
        unsafe { self.ctx.device.cmd_end_rendering(cmd) };
        command::full_barrier(&self.ctx, cmd);
    }

    /// The fiber id image: one u32 per pixel, rows top to bottom.
    /// Records a copy of the depth image (float32, rows top to bottom) into `buffer`, which
    /// must hold width × height floats; the image goes back to [`LAYOUT`] after it. The depth
    /// pyramid of two-pass culling and the coverage buffer both start from it.
    pub fn record_depth_to_buffer(&self, cmd: vk::CommandBuffer, buffer: &crate::buffer::Buffer) {
        let (depth, aspect) = (&self.depth, self.depth.aspect());
        let src = vk::ImageLayout::TRANSFER_SRC_OPTIMAL;
        command::image_barrier(&self.ctx, cmd, depth.raw, aspect, LAYOUT, src);
        depth.record_copy_to_buffer(cmd, buffer);
        command::image_barrier(&self.ctx, cmd, depth.raw, aspect, src, LAYOUT);
    }

    pub fn read_fiber_ids(&self) -> Result<Vec<u32>> {
        let bytes = self.fiber_id.download(LAYOUT)?;
        Ok(bytes
            .chunks_exact(4)
            .map(bytemuck::pod_read_unaligned)
            .collect())
    }

    /// The depth image as f32 per pixel.
    pub fn read_depth(&self) -> Result<Vec<f32>> {
        let bytes = self.depth.download(LAYOUT)?;
        Ok(bytes
            .chunks_exact(4)
            .map(bytemuck::pod_read_unaligned)
            .collect())
    }

    /// Checks that the G-buffer has the size of a camera.
    pub fn check_size(&self, width: u32, height: u32) -> Result<()> {
        if (width, height) != (self.width, self.height) {
            return Err(GpuError::Parameter(format!(
                "camera is {width}×{height} but the G-buffer is {}×{}",
                self.width, self.height
            )));
        }
        Ok(())
    }
}

/// The CPU twin of `pack_direction` in common.glsl (for resolve passes and tests).
pub fn pack_direction(d: [f32; 3]) -> u32 {
    let l1 = d[0].abs() + d[1].abs() + d[2].abs();
    if l1 == 0.0 {
        return pack_direction([1.0, 0.0, 0.0]);
    }
    let (x, y, z) = (d[0] / l1, d[1] / l1, d[2] / l1);
    let sign = |v: f32| if v >= 0.0 { 1.0 } else { -1.0 };
    let (ex, ey) = if z >= 0.0 {
        (x, y)
    } else {
        ((1.0 - y.abs()) * sign(x), (1.0 - x.abs()) * sign(y))
    };
    let snorm = |v: f32| ((v.clamp(-1.0, 1.0) * 32767.0).round() as i16) as u16 as u32;
    snorm(ex) | (snorm(ey) << 16)
}
