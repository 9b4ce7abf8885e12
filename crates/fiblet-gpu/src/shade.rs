//! Deferred shading of the G-buffer (METHOD §5) and PNG encoding.

use std::sync::Arc;

use ash::vk;

use crate::command;
use crate::context::Context;
use crate::error::{GpuError, Result};
use crate::gbuffer::GBuffer;
use crate::image::{Image, ImageDesc};
use crate::layout::ShadePush;
use crate::limits::SCREEN_WORKGROUP;
use crate::pipeline::{Binding, Descriptor, Pipeline};
use crate::shaders;

/// How pixels covered by a fiber are coloured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ShadeMode {
    /// One colour for every fiber.
    Solid,
    /// |tx|, |ty|, |tz| → R, G, B (left–right red, anterior–posterior green, superior–inferior blue).
    #[default]
    Orientation,
    /// A colour per fiber id.
    Fiber,
}

impl ShadeMode {
    fn code(self) -> u32 {
        match self {
            ShadeMode::Solid => 0,
            ShadeMode::Orientation => 1,
            ShadeMode::Fiber => 2,
        }
    }
}

/// The shading pass: G-buffer → RGBA8.
pub struct Shader {
    pipeline: Pipeline,
    ctx: Arc<Context>,
}

impl Shader {
    pub fn new(ctx: &Arc<Context>) -> Result<Shader> {
        let pipeline = Pipeline::compute(
            ctx,
            shaders::SHADE_COMP,
            &[
                Binding::storage_image(0),
                Binding::storage_image(1),
                Binding::storage_image(2),
            ],
            std::mem::size_of::<ShadePush>() as u32,
        )?;
        Ok(Shader {
            pipeline,
            ctx: ctx.clone(),
        })
    }

    /// Shades `gbuffer`; returns RGBA8 pixels, rows top to bottom.
    pub fn shade(&self, gbuffer: &GBuffer, mode: ShadeMode) -> Result<Vec<u8>> {
        let (w, h) = (gbuffer.width, gbuffer.height);
        let colour = Image::new(
            &self.ctx,
            &ImageDesc {
                name: "colour",
                format: vk::Format::R8G8B8A8_UNORM,
                width: w,
                height: h,
                usage: vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC,
            },
        )?;
        let push = ShadePush {
            solid: [0.92, 0.9, 0.85, 1.0],
            background: [0.0, 0.0, 0.0, 1.0],
            mode: mode.code(),
            width: w,
            height: h,
            pad: 0,
        };
        let ctx = &self.ctx;
        command::submit(ctx, |cmd| {
            command::image_barrier(
                ctx,
                cmd,
                colour.raw,
                colour.aspect(),
                vk::ImageLayout::UNDEFINED,
                vk::ImageLayout::GENERAL,
            );
            self.pipeline.bind(cmd);
            self.pipeline.push_descriptors(
                cmd,
                &[
                    Descriptor::Image(0, &gbuffer.fiber_id),
                    Descriptor::Image(1, &gbuffer.tangent),
                    Descriptor::Image(2, &colour),
                ],
            );
            self.pipeline.push_constants(cmd, bytemuck::bytes_of(&push));
            // SAFETY: `cmd` is recording with the pipeline bound and its descriptors pushed.
            unsafe {
                ctx.device.cmd_dispatch(
                    cmd,
                    w.div_ceil(SCREEN_WORKGROUP),
                    h.div_ceil(SCREEN_WORKGROUP),
                    1,
                )
            };
            command::full_barrier(ctx, cmd);
            Ok(())
        })?;
        colour.download(vk::ImageLayout::GENERAL)
    }
}

/// Encodes RGBA8 pixels (rows top to bottom) as a PNG file's bytes.
pub fn encode_png(width: u32, height: u32, rgba: &[u8]) -> Result<Vec<u8>> {
    if rgba.len() != width as usize * height as usize * 4 {
        return Err(GpuError::Parameter(format!(
            "{} bytes of RGBA for {width}×{height}",
            rgba.len()
        )));
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc
            .write_header()
            .map_err(|e| GpuError::Parameter(format!("PNG header: {e}")))?;
        writer
            .write_image_data(rgba)
            .map_err(|e| GpuError::Parameter(format!("PNG data: {e}")))?;
        writer
            .finish()
            .map_err(|e| GpuError::Parameter(format!("PNG end: {e}")))?;
    }
    Ok(out)
}
