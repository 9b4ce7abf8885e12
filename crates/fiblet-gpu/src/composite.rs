//! Several tractograms in one view: each is drawn and shaded alone with the same camera, then
//! [`Compositor::record`] lays each picture over the first where its fibers are nearer.

use std::sync::Arc;

use crate::buffer::Buffer;
use crate::command;
use crate::context::Context;
use crate::error::Result;
use crate::image::Image;
use crate::limits::SCREEN_WORKGROUP;
use crate::pipeline::{Binding, Descriptor, Pipeline};
use crate::shaders;
use ash::vk;

/// The depth-ordered overlay of shaded pictures.
pub struct Compositor {
    pipeline: Pipeline,
    ctx: Arc<Context>,
}

impl Compositor {
    pub fn new(ctx: &Arc<Context>) -> Result<Compositor> {
        let pipeline = Pipeline::compute(
            ctx,
            shaders::COMPOSITE_COMP,
            &[
                Binding::storage_image(0),
                Binding::storage_buffer(1),
                Binding::storage_image(2),
                Binding::storage_buffer(3),
            ],
            8,
        )?;
        Ok(Compositor {
            pipeline,
            ctx: ctx.clone(),
        })
    }

    /// Records: where `src_depth` (one f32 window depth a pixel, 1 for background) is below
    /// `acc_depth`, `src`'s pixel replaces `acc`'s and its depth `acc_depth`'s. Both images
    /// are `width` × `height` RGBA8 in GENERAL layout (a [`crate::shade::Shader`]'s output
    /// and its [`depth`](crate::shade::Shader::depth) after recording).
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &self,
        cmd: vk::CommandBuffer,
        acc: &Image,
        acc_depth: &Buffer,
        src: &Image,
        src_depth: &Buffer,
        width: u32,
        height: u32,
    ) {
        command::full_barrier(&self.ctx, cmd);
        self.pipeline.bind(cmd);
        self.pipeline.push_descriptors(
            cmd,
            &[
                Descriptor::Image(0, acc),
                Descriptor::Buffer(1, acc_depth),
                Descriptor::Image(2, src),
                Descriptor::Buffer(3, src_depth),
            ],
        );
        self.pipeline
            .push_constants(cmd, bytemuck::cast_slice(&[width, height]));
        command::dispatch(
            &self.ctx,
            cmd,
            width.div_ceil(SCREEN_WORKGROUP),
            height.div_ceil(SCREEN_WORKGROUP),
            1,
        );
        command::full_barrier(&self.ctx, cmd);
    }
}
