//! The hardware-raster pipelines that fill the G-buffer: plain line strips from float32 points
//! (`lines`) and task + mesh shaders decoding fiblets (`mesh`, `mesh-serial`).

use std::sync::Arc;

use ash::vk;

use crate::buffer::{Buffer, BufferDesc, MemoryLocation};
use crate::camera::Camera;
use crate::command;
use crate::context::Context;
use crate::coverage::Coverage;
use crate::error::{GpuError, Result};
use crate::gbuffer::{GBuffer, COLOR_FORMATS, DEPTH_FORMAT};
use crate::interact::{InteractParams, Interaction};
use crate::layout::{self, FrameParams};
use crate::limits::PYRAMID_MAX_LEVELS;
use crate::limits::{COUNTER_WORDS, FIBLETS_PER_DRAW, MAX_POINTS_PER_FIBLET, TASK_WORKGROUP};
use crate::pipeline::{Binding, Descriptor, GraphicsDesc, Pipeline};
use crate::scene::{FibletScene, LinesScene};
use crate::shaders;
use crate::timestamps::Timestamps;

/// Copies of the counter words (see COUNTER_COPIES in shaders/limits.glsl).
pub const COUNTER_COPIES: u32 = crate::limits::define(crate::limits::LIMITS_GLSL, "COUNTER_COPIES");

/// Which pipeline draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PipelineKind {
    /// Task + mesh shaders, parallel-prefix decode (the paper's pipeline).
    Mesh,
    /// Task + mesh shaders, one thread decodes each fiblet (the paper's "mesh, 1 thread").
    MeshSerial,
    /// Line strips of float32 points (what existing viewers do).
    Lines,
}

impl PipelineKind {
    pub fn name(self) -> &'static str {
        match self {
            PipelineKind::Mesh => "mesh",
            PipelineKind::MeshSerial => "mesh-serial",
            PipelineKind::Lines => "lines",
        }
    }
    pub fn parse(s: &str) -> Option<PipelineKind> {
        match s {
            "mesh" => Some(PipelineKind::Mesh),
            "mesh-serial" => Some(PipelineKind::MeshSerial),
            "lines" => Some(PipelineKind::Lines),
            _ => None,
        }
    }
}

/// Which fiblets the task shader skips. The default is two-pass culling, for a sequence of
/// frames: on the H100 it beats the paper's scheme in both backends (BENCHMARKS.md, session 4)
/// and never misses a visible pixel. A single frame gains nothing from it (its first frame
/// draws everything): `fiblet render` culls by the frustum.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Culling {
    /// Every fiblet is decoded.
    None,
    /// Bounding sphere against the dilated frustum (METHOD §4).
    Frustum,
    /// Frustum, then two-pass occlusion culling: draw the fiblets visible last frame, build a
    /// max depth pyramid of that depth, test every other fiblet's sphere against it and draw
    /// those that may be visible; one visibility bit per fiblet carries over to the next frame.
    /// No visible fiblet is missed, whatever the camera does.
    #[default]
    TwoPass,
    /// Frustum, then the paper's coverage buffer (METHOD §4, [`crate::coverage`]): the previous
    /// frame's depth, max-filtered 4 times, dilated by each fiblet's sphere and re-projected
    /// into the current camera; a fiblet is culled when its first point and the next fiblet's
    /// both lie behind it. One pass, but visible fiblets are missed after camera moves (the
    /// paper's known failure). The first frame of a [`Renderer`] (or after
    /// [`Renderer::forget_previous_frame`]) culls by frustum only.
    Paper,
}

/// What one frame did, from GPU timestamps and counters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameStats {
    /// GPU time from the first to the last draw command, in milliseconds.
    pub gpu_ms: f64,
    pub fiblets_tested: u64,
    pub culled_frustum: u64,
    pub culled_occlusion: u64,
    pub culled_lod: u64,
    /// Fiblets removed before decode by cuts and hidden fibers (criteria).
    pub culled_cut: u64,
    pub fiblets_decoded: u64,
    pub segments: u64,
}

/// Per-frame options of the mesh pipelines.
#[derive(Clone, Copy, Debug, Default)]
pub struct MeshOptions {
    pub culling: Culling,
    /// Lanes of the parallel prefix; 0 = the device's subgroup size. Clamped to
    /// [min(subgroup size, MESH_WORKGROUP), MESH_WORKGROUP]: a lane keeps its points in registers.
    pub prefix_width: u32,
}

/// Draws scenes into its G-buffer. Holds the per-frame buffers and lazily built pipelines.
pub struct Renderer {
    pub gbuffer: GBuffer,
    frame: Buffer,
    counters: Buffer,
    counters_host: Buffer,
    timestamps: Timestamps,
    /// Binding 5 when nothing is captured.
    capture_dummy: Buffer,
    lines: Option<Pipeline>,
    mesh: Option<Pipeline>,
    mesh_serial: Option<Pipeline>,
    occlusion: Occlusion,
    coverage: Coverage,
    /// The camera of the last frame drawn into the G-buffer (the paper's coverage starts from
    /// its depth).
    previous: Option<Camera>,
    far_lod: bool,
    /// Cuts and fiber states of the scene drawn (none: nothing cut, every fiber shown).
    interaction: Option<Interaction>,
    /// Bound in place of `interaction`'s parameters when there is none: no cuts.
    no_interaction: Buffer,
    ctx: Arc<Context>,
}

/// Buffers of two-pass occlusion culling.
struct Occlusion {
    /// One bit per fiblet of `for_scene`.
    visible: Buffer,
    /// (block buffer, fiblet count) the bits belong to; other scenes start with none visible.
    for_scene: Option<(vk::Buffer, u64)>,
    depth: Buffer,
    pyramid: Buffer,
    info: Buffer,
    layout: Vec<(u32, u32, u32)>,
    build: Pipeline,
}

/// Levels of a max pyramid over `width` × `height`: (width, height, offset in floats), from
/// the full size down to 1 × 1.
pub fn pyramid_levels(width: u32, height: u32) -> Vec<(u32, u32, u32)> {
    let mut levels = Vec::new();
    let (mut w, mut h, mut offset) = (width.max(1), height.max(1), 0u32);
    loop {
        levels.push((w, h, offset));
        offset += w * h;
        if (w == 1 && h == 1) || levels.len() == PYRAMID_MAX_LEVELS as usize {
            break;
        }
        w = w.div_ceil(2);
        h = h.div_ceil(2);
    }
    levels
}

impl Occlusion {
    fn new(ctx: &Arc<Context>, width: u32, height: u32) -> Result<Occlusion> {
        let layout = pyramid_levels(width, height);
        let floats: u64 = layout.iter().map(|&(w, h, _)| u64::from(w * h)).sum();
        let mut info_words = vec![0u32; 4 + 4 * PYRAMID_MAX_LEVELS as usize];
        info_words[0] = layout.len() as u32;
        for (i, &(w, h, o)) in layout.iter().enumerate() {
            info_words[4 + 4 * i..8 + 4 * i].copy_from_slice(&[w, h, o, 0]);
        }
        Ok(Occlusion {
            visible: Buffer::storage(ctx, "visibility bits", 16)?,
            for_scene: None,
            depth: Buffer::storage(ctx, "depth copy", u64::from(width) * u64::from(height) * 4)?,
            pyramid: Buffer::storage(ctx, "depth pyramid", floats * 4)?,
            info: Buffer::device_local_with_data(
                ctx,
                "pyramid levels",
                vk::BufferUsageFlags::STORAGE_BUFFER,
                bytemuck::cast_slice(&info_words),
            )?,
            layout,
            build: Pipeline::compute(
                ctx,
                shaders::DEPTH_PYRAMID_COMP,
                &[Binding::storage_buffer(0), Binding::storage_buffer(1)],
                32,
            )?,
        })
    }

    fn bytes(&self) -> u64 {
        self.depth.size + self.pyramid.size + self.info.size
    }

    /// Makes the visibility bits belong to `scene`, all set when they are new: the first frame
    /// then draws everything in pass 1 and tests everything against that depth in pass 2,
    /// which clears the bits of what it hides, so that the second frame already culls. (All
    /// clear, pass 1 would draw nothing, pass 2 would find nothing hidden behind an empty
    /// depth and set every bit: the second frame would decode everything again.)
    fn bind_scene(&mut self, ctx: &Arc<Context>, scene: &FibletScene) -> Result<()> {
        let key = (scene.blocks.raw, scene.fiblet_count);
        if self.for_scene != Some(key) {
            self.visible =
                Buffer::storage(ctx, "visibility bits", scene.fiblet_count.div_ceil(32) * 4)?;
            command::submit(ctx, |cmd| {
                command::fill_buffer(ctx, cmd, self.visible.raw, u32::MAX);
                Ok(())
            })?;
            self.for_scene = Some(key);
        }
        Ok(())
    }

    /// Records depth image → buffer → max pyramid.
    fn record_pyramid(&self, ctx: &Context, cmd: vk::CommandBuffer, gbuffer: &GBuffer) {
        gbuffer.record_depth_to_buffer(cmd, &self.depth);
        command::full_barrier(ctx, cmd);
        self.build.bind(cmd);
        self.build.push_descriptors(
            cmd,
            &[
                Descriptor::Buffer(0, &self.depth),
                Descriptor::Buffer(1, &self.pyramid),
            ],
        );
        for (l, &(w, h, offset)) in self.layout.iter().enumerate() {
            let (src_w, src_h, src_o) = if l == 0 {
                (w, h, 0)
            } else {
                self.layout[l - 1]
            };
            let push = [src_o, src_w, src_h, offset, w, h, u32::from(l == 0), 0];
            self.build.push_constants(cmd, bytemuck::cast_slice(&push));
            // SAFETY: `cmd` is recording with the pyramid pipeline bound and its buffers pushed.
            unsafe {
                ctx.device.cmd_dispatch(
                    cmd,
                    w.div_ceil(crate::limits::SCREEN_WORKGROUP),
                    h.div_ceil(crate::limits::SCREEN_WORKGROUP),
                    1,
                )
            };
            command::full_barrier(ctx, cmd);
        }
    }
}

const FRAME_BINDINGS: [Binding; 5] = [
    Binding::storage_buffer(0),
    Binding::storage_buffer(1),
    Binding::storage_buffer(2),
    Binding::storage_buffer(3),
    Binding::storage_buffer(4),
];

impl Renderer {
    pub fn new(ctx: &Arc<Context>, width: u32, height: u32) -> Result<Renderer> {
        let gbuffer = GBuffer::new(ctx, width, height)?;
        let counter_bytes = u64::from(COUNTER_WORDS * COUNTER_COPIES) * 4;
        let frame = Buffer::new(
            ctx,
            &BufferDesc {
                name: "frame params",
                size: std::mem::size_of::<FrameParams>() as u64,
                usage: vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
                location: MemoryLocation::GpuOnly,
            },
        )?;
        let counters = Buffer::new(
            ctx,
            &BufferDesc {
                name: "counters",
                size: counter_bytes,
                usage: vk::BufferUsageFlags::STORAGE_BUFFER
                    | vk::BufferUsageFlags::TRANSFER_DST
                    | vk::BufferUsageFlags::TRANSFER_SRC,
                location: MemoryLocation::GpuOnly,
            },
        )?;
        let counters_host = Buffer::new(
            ctx,
            &BufferDesc {
                name: "counters readback",
                size: counter_bytes,
                usage: vk::BufferUsageFlags::TRANSFER_DST,
                location: MemoryLocation::GpuToCpu,
            },
        )?;
        let capture_dummy = Buffer::new(
            ctx,
            &BufferDesc {
                name: "no capture",
                size: 16,
                usage: vk::BufferUsageFlags::STORAGE_BUFFER,
                location: MemoryLocation::GpuOnly,
            },
        )?;
        let occlusion = Occlusion::new(ctx, width, height)?;
        Ok(Renderer {
            occlusion,
            coverage: Coverage::new(ctx, width, height)?,
            previous: None,
            far_lod: false,
            gbuffer,
            frame,
            counters,
            counters_host,
            timestamps: Timestamps::new(ctx, 2)?,
            capture_dummy,
            interaction: None,
            no_interaction: Buffer::device_local_with_data(
                ctx,
                "no interaction",
                vk::BufferUsageFlags::STORAGE_BUFFER,
                bytemuck::bytes_of(&<InteractParams as bytemuck::Zeroable>::zeroed()),
            )?,
            lines: None,
            mesh: None,
            mesh_serial: None,
            ctx: ctx.clone(),
        })
    }

    /// Far level of detail for the mesh pipelines (METHOD §4, off by default): a fiblet whose
    /// sphere projects under 4 pixels is drawn as one segment to the next fiblet's first point.
    /// It changes pixels by design, so culling is judged with it off.
    pub fn set_far_lod(&mut self, on: bool) {
        self.far_lod = on;
    }

    /// Device bytes of the render targets and per-frame buffers.
    pub fn bytes(&self) -> u64 {
        self.gbuffer.bytes()
            + self.frame.size
            + self.counters.size
            + self.occlusion.bytes()
            + self.coverage.bytes()
    }

    /// Makes the next frame the first: `Culling::Paper` has no previous depth to start from
    /// and culls by frustum only. Call it when something other than this renderer (e.g. the
    /// compute backend) drew into the G-buffer, or when the view jumps to another sequence.
    pub fn forget_previous_frame(&mut self) {
        self.previous = None;
        // two-pass culling starts again from "everything visible"
        self.occlusion.for_scene = None;
    }

    /// The paper's coverage buffer (read it back after a `Culling::Paper` frame to inspect it).
    pub fn coverage(&self) -> &Coverage {
        &self.coverage
    }

    /// Cuts and fiber states for the mesh pipelines (made for the scene they draw: its fiber
    /// count and box); None removes them.
    pub fn set_interaction(&mut self, interaction: Option<Interaction>) {
        self.interaction = interaction;
    }

    pub fn take_interaction(&mut self) -> Option<Interaction> {
        self.interaction.take()
    }

    pub fn interaction(&self) -> Option<&Interaction> {
        self.interaction.as_ref()
    }

    pub fn interaction_mut(&mut self) -> Option<&mut Interaction> {
        self.interaction.as_mut()
    }

    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    fn lines_pipeline(&mut self) -> Result<&Pipeline> {
        if self.lines.is_none() {
            let stages = [
                (vk::ShaderStageFlags::VERTEX, shaders::LINES_VERT),
                (vk::ShaderStageFlags::FRAGMENT, shaders::GBUFFER_FRAG),
            ];
            self.lines = Some(Pipeline::graphics(
                &self.ctx,
                &GraphicsDesc {
                    name: "lines",
                    stages: &stages,
                    bindings: &FRAME_BINDINGS[..1],
                    push_constant_bytes: 4,
                    topology: vk::PrimitiveTopology::LINE_STRIP,
                    bresenham: true,
                    color_formats: &COLOR_FORMATS,
                    depth_format: Some(DEPTH_FORMAT),
                },
            )?);
        }
        self.lines
            .as_ref()
            .ok_or_else(|| GpuError::Parameter("lines pipeline".into()))
    }

    fn mesh_pipeline(&mut self, serial: bool) -> Result<&Pipeline> {
        if !self.ctx.info.mesh_shader {
            return Err(GpuError::MissingFeature {
                device: self.ctx.info.name.clone(),
                feature: "task and mesh shaders (VK_EXT_mesh_shader)".into(),
            });
        }
        let slot = if serial {
            &mut self.mesh_serial
        } else {
            &mut self.mesh
        };
        if slot.is_none() {
            let mesh = if serial {
                shaders::FIBLET_SERIAL_MESH
            } else {
                shaders::FIBLET_MESH
            };
            let stages = [
                (vk::ShaderStageFlags::TASK_EXT, shaders::FIBLET_TASK),
                (vk::ShaderStageFlags::MESH_EXT, mesh),
                (
                    vk::ShaderStageFlags::FRAGMENT,
                    shaders::GBUFFER_PERPRIM_FRAG,
                ),
            ];
            let mut bindings: Vec<Binding> = FRAME_BINDINGS
                .iter()
                .copied()
                .filter(|b| b.binding != 1)
                .collect();
            for b in 5..=11 {
                bindings.push(Binding::storage_buffer(b));
            }
            // fiblet.mesh.glsl's specialization constants: the narrowest prefix width (lanes
            // keep ⌈58/width⌉ points in registers; shared memory only where a subgroup is
            // narrower than the workgroup), and lavapipe's line clipping workaround (Mesa's
            // draw module leaves mesh-shader line vertices outside x/y unprojected; hardware
            // clips correctly), for CPU devices.
            let lanes_min = self
                .ctx
                .info
                .subgroup_size
                .clamp(1, crate::limits::MESH_WORKGROUP);
            let clip_lines = self.ctx.info.device_type == vk::PhysicalDeviceType::CPU;
            *slot = Some(Pipeline::graphics_specialized(
                &self.ctx,
                &GraphicsDesc {
                    name: "fiblets",
                    stages: &stages,
                    bindings: &bindings,
                    push_constant_bytes: 8,
                    topology: vk::PrimitiveTopology::LINE_LIST,
                    bresenham: true,
                    color_formats: &COLOR_FORMATS,
                    depth_format: Some(DEPTH_FORMAT),
                },
                vk::ShaderStageFlags::MESH_EXT,
                &[lanes_min, u32::from(clip_lines)],
            )?);
        }
        slot.as_ref()
            .ok_or_else(|| GpuError::Parameter("mesh pipeline".into()))
    }

    fn frame_params(&self, camera: &Camera) -> FrameParams {
        let (hx, hy) = camera.half_fov();
        FrameParams {
            view_proj: camera.view_proj().to_cols_array_2d(),
            view: camera.view.to_cols_array_2d(),
            box_: [0.0, 0.0, 0.0, 1.0],
            viewport: [
                camera.width as f32,
                camera.height as f32,
                1.0 / camera.width as f32,
                1.0 / camera.height as f32,
            ],
            cull: [1.0 / hx.sin(), 1.0 / hy.sin(), camera.z_near, camera.z_far],
            fiblet_count: 0,
            points_per_fiblet: 0,
            flags: 0,
            prefix_width: 0,
            fiber_count: 0,
            block_words: 0,
            sphere_radius_mm: 0.0,
            max_step_mm: 0.0,
            blocks_address: [0; 2],
            points_address: [0; 2],
        }
    }

    /// Records: upload params, clear counters and G-buffer, timestamp, `draw`, timestamp,
    /// counters to the host. Then reads the stats. With `coverage` (camera, sphere radius), the
    /// paper's coverage buffer is built from the G-buffer's depth of the previous frame first;
    /// its time, and the G-buffer clear after it, count in the frame's GPU time.
    fn frame<F>(
        &mut self,
        params: &FrameParams,
        coverage: Option<(&Camera, f32)>,
        draw: F,
    ) -> Result<FrameStats>
    where
        F: FnOnce(&Renderer, vk::CommandBuffer) -> Result<()>,
    {
        let ctx = self.ctx.clone();
        command::submit(&ctx, |cmd| self.record_frame(cmd, params, coverage, draw))?;
        self.last_frame()
    }

    /// What [`Self::frame`] records, into the caller's `cmd`.
    fn record_frame<F>(
        &self,
        cmd: vk::CommandBuffer,
        params: &FrameParams,
        coverage: Option<(&Camera, f32)>,
        draw: F,
    ) -> Result<()>
    where
        F: FnOnce(&Renderer, vk::CommandBuffer) -> Result<()>,
    {
        let ctx = &self.ctx;
        // SAFETY: `cmd` is recording; the frame buffer has TRANSFER_DST and is 208 bytes.
        unsafe {
            ctx.device
                .cmd_update_buffer(cmd, self.frame.raw, 0, bytemuck::bytes_of(params))
        };
        command::fill_buffer(ctx, cmd, self.counters.raw, 0);
        if let Some((camera, radius)) = coverage {
            self.timestamps.reset(cmd);
            self.timestamps
                .write(cmd, vk::PipelineStageFlags2::ALL_COMMANDS, 0);
            self.coverage
                .record(cmd, &self.gbuffer, self.previous.as_ref(), camera, radius);
            self.gbuffer.record_clear(cmd);
        } else {
            self.gbuffer.record_clear(cmd);
            self.timestamps.reset(cmd);
            self.timestamps
                .write(cmd, vk::PipelineStageFlags2::ALL_COMMANDS, 0);
        }
        draw(self, cmd)?;
        self.timestamps
            .write(cmd, vk::PipelineStageFlags2::ALL_COMMANDS, 1);
        let region = [vk::BufferCopy {
            src_offset: 0,
            dst_offset: 0,
            size: self.counters.size,
        }];
        // SAFETY: both buffers are alive and of equal size; the barrier after rendering
        // makes the shader atomics visible to the copy.
        unsafe {
            ctx.device
                .cmd_copy_buffer(cmd, self.counters.raw, self.counters_host.raw, &region)
        };
        command::full_barrier(ctx, cmd);
        Ok(())
    }

    /// Counters and GPU time of the last frame recorded (by [`Self::record_fiblets`] or a
    /// draw), once its command buffer has completed.
    pub fn last_frame(&self) -> Result<FrameStats> {
        let t = self.timestamps.read_ns()?;
        let words: Vec<u32> = self
            .counters_host
            .read()?
            .chunks_exact(4)
            .map(bytemuck::pod_read_unaligned)
            .collect();
        let sum = |k: usize| -> u64 {
            (0..COUNTER_COPIES as usize)
                .map(|c| u64::from(words[c * COUNTER_WORDS as usize + k]))
                .sum()
        };
        Ok(FrameStats {
            gpu_ms: (t[1] - t[0]).max(0.0) / 1e6,
            fiblets_tested: sum(layout::COUNTER_TESTED),
            culled_frustum: sum(layout::COUNTER_CULLED_FRUSTUM),
            culled_occlusion: sum(layout::COUNTER_CULLED_OCCLUSION),
            culled_lod: sum(layout::COUNTER_CULLED_LOD),
            culled_cut: sum(layout::COUNTER_CULLED_CUT),
            fiblets_decoded: sum(layout::COUNTER_DECODED),
            segments: sum(layout::COUNTER_SEGMENTS),
        })
    }

    /// Draws float32 line strips.
    pub fn draw_lines(&mut self, scene: &LinesScene, camera: &Camera) -> Result<FrameStats> {
        self.gbuffer.check_size(camera.width, camera.height)?;
        self.lines_pipeline()?;
        let mut params = self.frame_params(camera);
        params.points_address = scene.points.device_address();
        let max_draws = 1u32 << 20;
        let mut stats = self.frame(&params, None, |r, cmd| {
            let Some(p) = r.lines.as_ref() else {
                return Err(GpuError::Parameter("lines pipeline".into()));
            };
            r.gbuffer.begin_rendering(cmd);
            p.bind(cmd);
            p.push_descriptors(cmd, &[Descriptor::Buffer(0, &r.frame)]);
            p.push_constants(cmd, &(scene.point_count as u32).to_le_bytes());
            let mut first = 0u32;
            while first < scene.draw_count {
                let n = (scene.draw_count - first).min(max_draws);
                // SAFETY: `cmd` is recording inside dynamic rendering with the pipeline bound;
                // the draws buffer holds `draw_count` 16-byte commands.
                unsafe {
                    r.ctx.device.cmd_draw_indirect(
                        cmd,
                        scene.draws.raw,
                        u64::from(first) * 16,
                        n,
                        16,
                    )
                };
                first += n;
            }
            r.gbuffer.end_rendering(cmd);
            Ok(())
        })?;
        self.previous = Some(*camera);
        stats.segments = scene.segment_count;
        Ok(stats)
    }

    /// Draws a fiblet scene with the task + mesh pipeline. With `capture`, the mesh shader also
    /// writes every decoded point (mm) to it, `MAX_POINTS_PER_FIBLET` × 3 floats per fiblet
    /// (culling is then off, so that every fiblet is decoded).
    pub fn draw_fiblets(
        &mut self,
        scene: &FibletScene,
        camera: &Camera,
        kind: PipelineKind,
        options: MeshOptions,
        capture: Option<&Buffer>,
    ) -> Result<FrameStats> {
        self.prepare_fiblets(scene, kind, options, capture)?;
        let ctx = self.ctx.clone();
        command::submit(&ctx, |cmd| {
            self.record_fiblets(cmd, scene, camera, kind, options, capture)
        })?;
        self.last_frame()
    }

    /// What [`Self::record_fiblets`] needs made before recording (it submits work of its own
    /// when the scene is new): the pipeline, and two-pass culling's bits for `scene`. Call it
    /// before recording into a command buffer of one's own.
    pub fn prepare_fiblets(
        &mut self,
        scene: &FibletScene,
        kind: PipelineKind,
        options: MeshOptions,
        capture: Option<&Buffer>,
    ) -> Result<()> {
        match kind {
            PipelineKind::Mesh => self.mesh_pipeline(false)?,
            PipelineKind::MeshSerial => self.mesh_pipeline(true)?,
            PipelineKind::Lines => {
                return Err(GpuError::Parameter(
                    "draw_fiblets with the lines pipeline".into(),
                ))
            }
        };
        if options.culling == Culling::TwoPass && capture.is_none() {
            self.occlusion.bind_scene(&self.ctx, scene)?;
        }
        Ok(())
    }

    /// Records [`Self::draw_fiblets`]'s frame into the caller's `cmd` (a window's frame), after
    /// [`Self::prepare_fiblets`] (else the two-pass bits of a new scene are missing, an error);
    /// read its counters and GPU time with [`Self::last_frame`] once `cmd` has completed.
    pub fn record_fiblets(
        &mut self,
        cmd: vk::CommandBuffer,
        scene: &FibletScene,
        camera: &Camera,
        kind: PipelineKind,
        options: MeshOptions,
        capture: Option<&Buffer>,
    ) -> Result<()> {
        self.gbuffer.check_size(camera.width, camera.height)?;
        let serial = match kind {
            PipelineKind::Mesh => false,
            PipelineKind::MeshSerial => true,
            PipelineKind::Lines => {
                return Err(GpuError::Parameter(
                    "draw_fiblets with the lines pipeline".into(),
                ))
            }
        };
        if scene.points_per_fiblet > MAX_POINTS_PER_FIBLET {
            return Err(GpuError::Scene(format!(
                "{} points per fiblet; a mesh-shader workgroup decodes at most \
                 {MAX_POINTS_PER_FIBLET} (the compute pipeline decodes up to 124, or re-encode \
                 with the paper's 60)",
                scene.points_per_fiblet
            )));
        }
        if let Some(c) = capture {
            let need = scene.fiblet_count * u64::from(MAX_POINTS_PER_FIBLET) * 12;
            if c.size < need {
                return Err(GpuError::Parameter(format!(
                    "capture buffer of {} bytes, {need} needed",
                    c.size
                )));
            }
        }
        self.mesh_pipeline(serial)?;
        let mut params = self.frame_params(camera);
        params.box_ = scene.box_;
        params.blocks_address = scene.blocks.device_address();
        params.fiblet_count = scene.fiblet_count as u32;
        params.points_per_fiblet = scene.points_per_fiblet;
        params.block_words = scene.block_words;
        params.fiber_count = scene.fiber_count as u32;
        params.prefix_width = options.prefix_width;
        params.sphere_radius_mm = scene.sphere_radius_mm();
        params.max_step_mm = scene.max_step_mm;
        let mut flags = scene.mode << 16;
        if capture.is_some() {
            flags |= layout::FLAG_CAPTURE;
        } else if options.culling != Culling::None {
            flags |= layout::FLAG_FRUSTUM_CULL;
        }
        if self.far_lod && capture.is_none() {
            flags |= layout::FLAG_LOD;
        }
        let two_pass = options.culling == Culling::TwoPass && capture.is_none();
        if two_pass && self.occlusion.for_scene != Some((scene.blocks.raw, scene.fiblet_count)) {
            return Err(GpuError::Parameter(
                "record_fiblets before prepare_fiblets for this scene".into(),
            ));
        }
        let paper = options.culling == Culling::Paper && capture.is_none();
        params.flags = flags;
        let fiblets = scene.fiblet_count;
        let coverage = paper.then_some((camera, params.sphere_radius_mm));
        self.record_frame(cmd, &params, coverage, |r, cmd| {
            let p = if serial {
                r.mesh_serial.as_ref()
            } else {
                r.mesh.as_ref()
            };
            let Some(p) = p else {
                return Err(GpuError::Parameter("mesh pipeline".into()));
            };
            let Some(mesh) = r.ctx.mesh.as_ref() else {
                return Err(GpuError::Parameter("mesh shader functions".into()));
            };
            let interact = match &r.interaction {
                Some(i) => {
                    let b2c = crate::compute::params::box_to_clip(
                        &camera.view_proj(),
                        [scene.box_[0], scene.box_[1], scene.box_[2]],
                        scene.box_[3],
                    );
                    i.record_update(cmd, &b2c, camera.width, camera.height);
                    command::full_barrier(&r.ctx, cmd);
                    &i.params
                }
                None => &r.no_interaction,
            };
            let draw_pass = |pass: u32| {
                r.gbuffer.begin_rendering(cmd);
                p.bind(cmd);
                p.push_descriptors(
                    cmd,
                    &[
                        Descriptor::Buffer(0, &r.frame),
                        Descriptor::Buffer(2, &scene.fibers),
                        Descriptor::Buffer(3, &r.counters),
                        Descriptor::Buffer(4, &scene.rotations),
                        Descriptor::Buffer(5, capture.unwrap_or(&r.capture_dummy)),
                        Descriptor::Buffer(6, &r.occlusion.visible),
                        Descriptor::Buffer(7, &r.occlusion.pyramid),
                        Descriptor::Buffer(8, &r.occlusion.info),
                        Descriptor::Buffer(9, &r.coverage.params),
                        Descriptor::Buffer(10, &r.coverage.texels),
                        Descriptor::Buffer(11, interact),
                    ],
                );
                let mut first = 0u64;
                while first < fiblets {
                    let n = (fiblets - first).min(u64::from(FIBLETS_PER_DRAW)) as u32;
                    let push = [first as u32, pass];
                    p.push_constants(cmd, bytemuck::cast_slice(&push));
                    // SAFETY: `cmd` is recording inside dynamic rendering with the mesh
                    // pipeline bound and its descriptors pushed; the group count is within the
                    // limits (FIBLETS_PER_DRAW / TASK_WORKGROUP workgroups).
                    unsafe { mesh.cmd_draw_mesh_tasks(cmd, n.div_ceil(TASK_WORKGROUP), 1, 1) };
                    first += u64::from(n);
                }
                r.gbuffer.end_rendering(cmd);
            };
            if two_pass {
                draw_pass(1);
                r.occlusion.record_pyramid(&r.ctx, cmd, &r.gbuffer);
                draw_pass(2);
            } else if paper {
                draw_pass(3);
            } else {
                draw_pass(0);
            }
            Ok(())
        })?;
        self.previous = Some(*camera);
        Ok(())
    }
}
