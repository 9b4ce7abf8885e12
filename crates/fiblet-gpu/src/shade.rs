//! Deferred shading of the G-buffer (METHOD §5), FXAA, and PNG encoding.
//!
//! ```no_run
//! # fn f(ctx: &std::sync::Arc<fiblet_gpu::Context>, g: &fiblet_gpu::gbuffer::GBuffer,
//! #      cam: &fiblet_gpu::camera::Camera) -> fiblet_gpu::Result<()> {
//! use fiblet_gpu::shade::{ColourBy, ShadeOptions, Shader};
//! let shader = Shader::new(ctx, g.width, g.height)?;
//! let look = ShadeOptions { lighting: true, ssao: true, fxaa: true, ..ShadeOptions::default() };
//! let rgba = shader.shade(g, cam, &look, None)?;
//! # Ok(()) }
//! ```

use std::sync::Arc;

use ash::vk;
use glam::{Mat4, Vec3};

use crate::buffer::Buffer;
use crate::camera::Camera;
use crate::command;
use crate::context::Context;
use crate::error::{GpuError, Result};
use crate::gbuffer::GBuffer;
use crate::image::{Image, ImageDesc};
use crate::interact::Interaction;
use crate::layout::ShadeParams;
use crate::limits::SCREEN_WORKGROUP;
use crate::pipeline::{Binding, Descriptor, Pipeline};
use crate::shaders;
use crate::timestamps::Timestamps;

/// Where a fiber pixel's base colour comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ColourBy {
    /// One colour for every fiber ([`ShadeOptions::solid`]).
    Solid,
    /// |tx|, |ty|, |tz| of the segment → R, G, B (left–right red, anterior–posterior green,
    /// superior–inferior blue).
    #[default]
    Orientation,
    /// A colour per fiber id (a hash).
    Fiber,
    /// A colour map of a per-point value, one byte a point on the GPU
    /// ([`Interaction::set_point_colours`]); the fiber's own colour where none was given.
    PerPoint,
    /// Each fiber's colour from its state word ([`Interaction::set_colours`]): end-to-end
    /// direction ([`crate::criteria::endpoint_colours`]) or a colour map of a property
    /// ([`crate::colormap`]).
    PerFiber,
}

/// Everything the shading pass does, each part on or off.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadeOptions {
    pub colour: ColourBy,
    /// Illuminated lines: a normal per pixel from the tangent and the view direction, Phong
    /// lighting by a headlight and a key light from the upper left.
    pub lighting: bool,
    /// Screen-space ambient occlusion for dense lines (LineAO-like).
    pub ssao: bool,
    /// Fast approximate anti-aliasing of the shaded image.
    pub fxaa: bool,
    /// Fades far fibers towards the background.
    pub depth_cue: bool,
    /// Selected fibers drawn highlighted with a halo.
    pub highlight: bool,
    /// With `highlight`: selected fibers also show through what hides them; needs the
    /// selection's own frame ([`Shader::record`]'s `selection`).
    pub x_ray: bool,
    pub solid: [f32; 3],
    pub background: [f32; 3],
    pub highlight_colour: [f32; 3],
}

impl Default for ShadeOptions {
    fn default() -> Self {
        ShadeOptions {
            colour: ColourBy::Orientation,
            lighting: false,
            ssao: false,
            fxaa: false,
            depth_cue: false,
            highlight: false,
            x_ray: false,
            solid: [0.92, 0.9, 0.85],
            background: [0.0, 0.0, 0.0],
            highlight_colour: [1.0, 0.85, 0.1],
        }
    }
}

impl ColourBy {
    fn code(self) -> u32 {
        match self {
            ColourBy::Solid => 0,
            ColourBy::Orientation => 1,
            ColourBy::Fiber => 2,
            ColourBy::PerFiber => 3,
            ColourBy::PerPoint => 4,
        }
    }
}

/// The shading pass: G-buffer → RGBA8, then FXAA when asked. Made for one target size.
pub struct Shader {
    shade: Pipeline,
    fxaa: Pipeline,
    depth: Buffer,
    params: Buffer,
    /// Bound as the fiber states when the caller has none (nothing selected, no colours).
    no_states: Buffer,
    colour: Image,
    antialiased: Image,
    width: u32,
    height: u32,
    timestamps: Timestamps,
    ctx: Arc<Context>,
}

impl Shader {
    pub fn new(ctx: &Arc<Context>, width: u32, height: u32) -> Result<Shader> {
        let shade = Pipeline::compute(
            ctx,
            shaders::SHADE_COMP,
            &[
                Binding::storage_image(0),
                Binding::storage_image(1),
                Binding::storage_image(2),
                Binding::storage_buffer(3),
                Binding::storage_buffer(4),
                Binding::storage_buffer(5),
                Binding::storage_image(6),
                Binding::storage_image(7),
            ],
            0,
        )?;
        let fxaa = Pipeline::compute(
            ctx,
            shaders::FXAA_COMP,
            &[Binding::storage_image(0), Binding::storage_image(1)],
            8,
        )?;
        let image = |name| {
            Image::new(
                ctx,
                &ImageDesc {
                    name,
                    format: vk::Format::R8G8B8A8_UNORM,
                    width,
                    height,
                    usage: vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC,
                },
            )
        };
        Ok(Shader {
            shade,
            fxaa,
            depth: Buffer::storage(
                ctx,
                "shading depth",
                u64::from(width) * u64::from(height) * 4,
            )?,
            params: Buffer::storage(
                ctx,
                "shading params",
                std::mem::size_of::<ShadeParams>() as u64,
            )?,
            no_states: Buffer::storage(ctx, "no fiber states", 16)?,
            colour: image("colour")?,
            antialiased: image("colour after FXAA")?,
            width,
            height,
            timestamps: Timestamps::new(ctx, 2)?,
            ctx: ctx.clone(),
        })
    }

    /// The image [`Self::record`] leaves the picture in for `look` (after FXAA when on).
    pub fn output(&self, look: &ShadeOptions) -> &Image {
        if look.fxaa {
            &self.antialiased
        } else {
            &self.colour
        }
    }

    /// Window depth of each pixel of the last frame recorded (1: background), rows top to
    /// bottom: what [`crate::composite::Compositor`] orders pictures by.
    pub fn depth(&self) -> &Buffer {
        &self.depth
    }

    /// Shades `gbuffer` between two timestamps and returns the GPU time in ms (benchmarks:
    /// the picture stays on the GPU).
    pub fn shade_timed(
        &self,
        gbuffer: &GBuffer,
        camera: &Camera,
        look: &ShadeOptions,
        interaction: Option<&Interaction>,
    ) -> Result<f64> {
        command::submit(&self.ctx, |cmd| {
            self.timestamps.reset(cmd);
            self.timestamps
                .write(cmd, vk::PipelineStageFlags2::TOP_OF_PIPE, 0);
            self.record(cmd, gbuffer, camera, look, interaction)?;
            self.timestamps
                .write(cmd, vk::PipelineStageFlags2::BOTTOM_OF_PIPE, 1);
            Ok(())
        })?;
        let t = self.timestamps.read_ns()?;
        Ok((t[1] - t[0]).max(0.0) / 1e6)
    }

    /// The parameter block for `camera` and `look` (public for tests of the host side).
    pub fn params(
        camera: &Camera,
        look: &ShadeOptions,
        interaction: Option<&Interaction>,
    ) -> ShadeParams {
        let fiber_count = interaction.map_or(0, |i| i.fiber_count() as u32);
        let points = interaction.and_then(|i| i.point_colour_addresses());
        let rgba = |c: [f32; 3]| [c[0], c[1], c[2], 1.0];
        // Lines ~ 1 px wide at 1080 rows: the occlusion radius follows the image height.
        let ao_radius = (camera.height as f32 / 1080.0 * 14.0).max(4.0);
        // Depth cue and occlusion ranges from the camera's depth range (the data's sphere).
        let span = (camera.z_far - camera.z_near).max(1e-3);
        let key = Vec3::new(-0.45, 0.6, 0.65).normalize();
        ShadeParams {
            clip_to_eye: camera.projection.inverse().to_cols_array_2d(),
            view: camera.view.to_cols_array_2d(),
            solid: rgba(look.solid),
            background: rgba(look.background),
            highlight: [
                look.highlight_colour[0],
                look.highlight_colour[1],
                look.highlight_colour[2],
                if !look.highlight {
                    0.0
                } else if look.x_ray {
                    2.0
                } else {
                    1.0
                },
            ],
            key_light: [key.x, key.y, key.z, 0.8],
            viewport: [camera.width as f32, camera.height as f32, 0.0, 0.0],
            ao: [ao_radius, 1.1, 0.3, span * 0.04],
            cue: [camera.z_near + span * 0.25, camera.z_far, 0.75, 0.0],
            colour_mode: look.colour.code(),
            lighting: u32::from(look.lighting),
            ssao: u32::from(look.ssao),
            depth_cue: u32::from(look.depth_cue),
            fiber_count,
            points_on: u32::from(points.is_some()),
            point_bytes: points.map_or([0; 2], |p| p[0]),
            fiber_offsets: points.map_or([0; 2], |p| p[1]),
            byte_colours: points.map_or([0; 2], |p| p[2]),
        }
    }

    /// Records the shading of `gbuffer` (drawn with `camera`) into this shader's colour image
    /// (then FXAA into the second one). `interaction`: the fiber states (selection, colours);
    /// None shades as if no fiber had any. Returns the image holding the result.
    pub fn record(
        &self,
        cmd: vk::CommandBuffer,
        gbuffer: &GBuffer,
        camera: &Camera,
        look: &ShadeOptions,
        interaction: Option<&Interaction>,
    ) -> Result<&Image> {
        self.record_with_selection(cmd, gbuffer, camera, look, interaction, None)
    }

    /// [`Self::record`], with `selection`: a G-buffer of the same camera where only the
    /// selected fibers were drawn (for `look.x_ray`).
    pub fn record_with_selection(
        &self,
        cmd: vk::CommandBuffer,
        gbuffer: &GBuffer,
        camera: &Camera,
        look: &ShadeOptions,
        interaction: Option<&Interaction>,
        selection: Option<&GBuffer>,
    ) -> Result<&Image> {
        if let Some(s) = selection {
            s.check_size(self.width, self.height)?;
        }
        let mut look = *look;
        look.x_ray &= selection.is_some();
        let look = &look;
        let (w, h) = (self.width, self.height);
        gbuffer.check_size(w, h)?;
        if (camera.width, camera.height) != (w, h) {
            return Err(GpuError::Parameter(format!(
                "camera is {}×{} but the shader is {w}×{h}",
                camera.width, camera.height
            )));
        }
        let states = interaction.map_or(&self.no_states, |i| i.states_buffer());
        let p = Self::params(camera, look, interaction);
        let ctx = &self.ctx;
        command::update_buffer(ctx, cmd, self.params.raw, bytemuck::bytes_of(&p));
        gbuffer.record_depth_to_buffer(cmd, &self.depth);
        for img in [&self.colour, &self.antialiased] {
            command::image_barrier(
                ctx,
                cmd,
                img.raw,
                img.aspect(),
                vk::ImageLayout::UNDEFINED,
                vk::ImageLayout::GENERAL,
            );
        }
        command::full_barrier(ctx, cmd);
        self.shade.bind(cmd);
        self.shade.push_descriptors(
            cmd,
            &[
                Descriptor::Image(0, &gbuffer.fiber_id),
                Descriptor::Image(1, &gbuffer.tangent),
                Descriptor::Image(2, &self.colour),
                Descriptor::Buffer(3, &self.depth),
                Descriptor::Buffer(4, states),
                Descriptor::Buffer(5, &self.params),
                Descriptor::Image(6, &gbuffer.point),
                Descriptor::Image(7, &selection.unwrap_or(gbuffer).fiber_id),
            ],
        );
        let groups = (w.div_ceil(SCREEN_WORKGROUP), h.div_ceil(SCREEN_WORKGROUP));
        command::dispatch(ctx, cmd, groups.0, groups.1, 1);
        command::full_barrier(ctx, cmd);
        if !look.fxaa {
            return Ok(&self.colour);
        }
        self.fxaa.bind(cmd);
        self.fxaa.push_descriptors(
            cmd,
            &[
                Descriptor::Image(0, &self.colour),
                Descriptor::Image(1, &self.antialiased),
            ],
        );
        self.fxaa.push_constants(cmd, bytemuck::cast_slice(&[w, h]));
        command::dispatch(ctx, cmd, groups.0, groups.1, 1);
        command::full_barrier(ctx, cmd);
        Ok(&self.antialiased)
    }

    /// Shades `gbuffer` and waits; returns RGBA8 pixels, rows top to bottom.
    pub fn shade(
        &self,
        gbuffer: &GBuffer,
        camera: &Camera,
        look: &ShadeOptions,
        interaction: Option<&Interaction>,
    ) -> Result<Vec<u8>> {
        self.shade_with_selection(gbuffer, camera, look, interaction, None)
    }

    /// [`Self::shade`] with the selection's own frame (x-ray highlight).
    pub fn shade_with_selection(
        &self,
        gbuffer: &GBuffer,
        camera: &Camera,
        look: &ShadeOptions,
        interaction: Option<&Interaction>,
        selection: Option<&GBuffer>,
    ) -> Result<Vec<u8>> {
        let mut fxaa_used = false;
        command::submit(&self.ctx, |cmd| {
            let out =
                self.record_with_selection(cmd, gbuffer, camera, look, interaction, selection)?;
            fxaa_used = std::ptr::eq(out, &self.antialiased);
            Ok(())
        })?;
        let img = if fxaa_used {
            &self.antialiased
        } else {
            &self.colour
        };
        img.download(vk::ImageLayout::GENERAL)
    }
}

/// The RAS+ mm point under a pixel centre at window depth `z` (pixel coordinates, rows top
/// to bottom), through the inverse of the camera's matrices: picking and the tests use it.
pub fn unproject(camera: &Camera, x: u32, y: u32, z: f32) -> Vec3 {
    let ndc = glam::Vec2::new(
        (x as f32 + 0.5) / camera.width as f32 * 2.0 - 1.0,
        (y as f32 + 0.5) / camera.height as f32 * 2.0 - 1.0,
    );
    let inv: Mat4 = camera.view_proj().inverse();
    inv.project_point3(ndc.extend(z))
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
