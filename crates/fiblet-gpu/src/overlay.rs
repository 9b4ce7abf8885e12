//! An egui interface painted on the same device as the picture (feature `egui`), through
//! egui-ash-renderer in dynamic rendering onto the swapchain image.
//!
//! Per frame: [`Overlay::update_textures`] with the frame's `textures_delta` before recording,
//! [`Overlay::record`] inside the presenter's overlay recorder, [`Overlay::free_textures`]
//! after the frame.

use std::sync::Arc;

use ash::vk;
use egui_ash_renderer::{DynamicRendering, Options, RenderMode, Renderer};

use crate::context::Context;
use crate::error::{GpuError, Result};

fn egui_error(e: egui_ash_renderer::RendererError) -> GpuError {
    GpuError::Parameter(format!("egui painter: {e}"))
}

/// The egui painter for one swapchain format.
pub struct Overlay {
    // dropped before the context it was made on
    renderer: Renderer<egui_ash_renderer::allocator::DefaultAllocator>,
    ctx: Arc<Context>,
}

impl Overlay {
    /// A painter drawing into images of `format` (the presenter's), with `frames_in_flight`
    /// sets of vertex buffers.
    pub fn new(ctx: &Arc<Context>, format: vk::Format, frames_in_flight: usize) -> Result<Overlay> {
        let renderer = Renderer::with_default_allocator(
            &ctx.instance,
            ctx.physical,
            ctx.device.clone(),
            RenderMode::DynamicRendering(DynamicRendering {
                color_attachment_format: format,
                depth_attachment_format: None,
                stencil_attachment_format: None,
            }),
            Options {
                in_flight_frames: frames_in_flight,
                enable_depth_test: false,
                enable_depth_write: false,
                // an UNORM target: the painter's shader encodes egui's colours itself
                srgb_framebuffer: false,
            },
        )
        .map_err(egui_error)?;
        Ok(Overlay {
            renderer,
            ctx: ctx.clone(),
        })
    }

    /// Uploads new and changed egui textures. A replaced texture is destroyed at once, so the
    /// device is drained first (rare: the font atlas at start and when it grows).
    pub fn update_textures(&mut self, delta: &egui::TexturesDelta) -> Result<()> {
        if delta.set.is_empty() {
            return Ok(());
        }
        self.ctx.wait_idle()?;
        // the painter submits on our queue: hold the queue lock, and lend it the pool it guards
        let pool = self
            .ctx
            .command_pool
            .lock()
            .map_err(|_| GpuError::Parameter("queue lock poisoned".into()))?;
        for (id, images) in &delta.set {
            for image in images {
                self.renderer
                    .set_texture(self.ctx.queue, *pool, *id, image)
                    .map_err(egui_error)?;
            }
        }
        Ok(())
    }

    /// Frees the textures egui no longer uses (after the frame that last drew them).
    pub fn free_textures(&mut self, delta: &egui::TexturesDelta) -> Result<()> {
        if delta.free.is_empty() {
            return Ok(());
        }
        self.ctx.wait_idle()?;
        for id in &delta.free {
            self.renderer.free_texture(*id).map_err(egui_error)?;
        }
        Ok(())
    }

    /// Records the tessellated interface inside dynamic rendering on an image of `extent`.
    pub fn record(
        &mut self,
        cmd: vk::CommandBuffer,
        extent: vk::Extent2D,
        pixels_per_point: f32,
        primitives: &[egui::ClippedPrimitive],
    ) -> Result<()> {
        self.renderer
            .cmd_draw(cmd, extent, pixels_per_point, primitives)
            .map_err(egui_error)
    }
}
