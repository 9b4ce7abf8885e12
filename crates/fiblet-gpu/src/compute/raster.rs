//! [`ComputeRasterizer`]: the GPU side of the compute backend (buffers, pipelines, one frame's
//! commands). See the module doc of [`crate::compute`] for the passes.

use std::sync::Arc;

use ash::vk;
use glam::Mat4;

use super::model::Culling;
use super::pack::Packing;
use super::params::{
    self, ComputeParams, PyramidLayout, PyramidPush, RasterPush, MAX_PYRAMID_LEVELS,
};
use super::{shaders, spirv};
use crate::buffer::Buffer;
use crate::camera::Camera;
use crate::command;
use crate::context::Context;
use crate::coverage::Coverage;
use crate::error::{GpuError, Result};
use crate::gbuffer::{GBuffer, LAYOUT};
use crate::interact::Interaction;
use crate::layout::{
    COUNTER_CULLED_CUT, COUNTER_CULLED_FRUSTUM, COUNTER_CULLED_LOD, COUNTER_CULLED_OCCLUSION,
    COUNTER_DECODED, COUNTER_TESTED,
};
use crate::limits::{COUNTER_WORDS, SCREEN_WORKGROUP};
use crate::pipeline::{Binding, Descriptor, Pipeline};
use crate::scene::FibletScene;
use crate::timestamps::Timestamps;

/// Threads of a raster workgroup (`local_size_x` of compute_raster.comp.glsl): fiblets per batch.
const RASTER_WORKGROUP: u32 = 64;
/// Counter word the raster shader sets when it runs with another subgroup width than the one
/// it was specialised for (COUNTER_COMPUTE_ERROR in compute_common.glsl).
const COUNTER_COMPUTE_ERROR: usize = 7;
/// Fiblets decoded one a lane (COUNTER_COMPUTE_LANE_DECODED in compute_common.glsl).
const COUNTER_COMPUTE_LANE_DECODED: usize = 6;
/// Largest points per fiblet the decode is specialised for (fiblet-codec's limit).
const MAX_POINTS: u32 = 124;
/// Workgroups of one raster dispatch at most (the shader loops over the rest).
const MAX_GROUPS: u32 = 65_535;

/// Per-frame counters of the compute backend (the same meaning as the mesh pipeline's).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ComputeCounters {
    /// Fiblets tested (once per frame, whatever the culling).
    pub tested: u32,
    pub frustum_culled: u32,
    pub occlusion_culled: u32,
    /// Fiblets drawn (pass 1 + pass 2), including those drawn as one far-LOD segment.
    pub decoded: u32,
    /// Fiblets drawn as one segment by the far level of detail.
    pub lod: u32,
    /// Fiblets decoded by one lane each (sequential order), of `decoded`: all of them with one
    /// lane a fiblet, the batches where many survive with the per-batch choice.
    pub lane_decoded: u32,
    /// Fiblets removed before decode by a cut or a hidden fiber (criteria).
    pub removed: u32,
    /// Segments rasterized.
    pub segments: u64,
}

/// What one frame of the compute backend did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ComputeFrame {
    pub counters: ComputeCounters,
    /// GPU time of the whole frame (clear to resolved G-buffer), from timestamps, in ms.
    pub gpu_ms: f64,
}

impl From<ComputeFrame> for crate::raster::FrameStats {
    fn from(f: ComputeFrame) -> Self {
        crate::raster::FrameStats {
            gpu_ms: f.gpu_ms,
            fiblets_tested: u64::from(f.counters.tested),
            culled_frustum: u64::from(f.counters.frustum_culled),
            culled_occlusion: u64::from(f.counters.occlusion_culled),
            culled_lod: u64::from(f.counters.lod),
            culled_cut: u64::from(f.counters.removed),
            fiblets_decoded: u64::from(f.counters.decoded),
            segments: f.counters.segments,
        }
    }
}

/// How the raster shader's lanes share out the decode of the fiblets that survive culling
/// (docs/compute-raster.md). Measured on the H100 (BENCHMARKS.md, session 4): one fiblet a
/// lane is fastest without culling (30.6 ms for 2.57 G segments, against 98.7 with the whole
/// subgroup on each), the whole subgroup is fastest with occlusion culling (two-pass 12.3 ms,
/// against 24.9), and the per-batch choice lies between (14.8 ms two-pass), mixing two
/// rounding orders in one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decode {
    /// One fiblet a lane without occlusion culling (`None`, `Frustum`: whole batches
    /// survive), the whole subgroup on each fiblet with it (`Paper`, `TwoPass`: a few
    /// survivors a batch). One rounding order per frame, but two between schemes: about one
    /// pixel in a million moves when the culling changes, so it is for benchmarks only; the
    /// default is `Lanes(subgroup width)` for every scheme.
    PerScheme,
    /// Each batch picks one lane a fiblet or the whole subgroup, whichever costs its longest
    /// lane fewer 3×3 products.
    PerBatch,
    /// This many lanes a fiblet in every batch (a power of two up to the subgroup width; 1
    /// decodes one fiblet a lane in the sequential order).
    Lanes(u32),
}

impl Decode {
    /// `auto` (per scheme), `adaptive` (per batch) or a number of lanes a fiblet.
    pub fn parse(s: &str) -> Option<Decode> {
        match s.trim() {
            "auto" | "" => Some(Decode::PerScheme),
            "adaptive" => Some(Decode::PerBatch),
            n => n.parse().ok().map(Decode::Lanes),
        }
    }
}

/// The compute rasterizer for scenes of one shape (points per fiblet, fiblet count) into
/// G-buffers of one size. It borrows nothing: the scene and the G-buffer are passed to each
/// frame, so a renderer that owns both can own this too.
pub struct ComputeRasterizer {
    ctx: Arc<Context>,
    fiblet_count: u64,
    points_per_fiblet: u32,
    width: u32,
    height: u32,
    packing: Packing,
    decode: Decode,
    subgroup: u32,
    vis: Buffer,
    visbits: Buffer,
    pyramid: Buffer,
    pyramid_layout: PyramidLayout,
    depth: Buffer,
    counters: Buffer,
    params: Buffer,
    /// Decodes with `decode`; under `Decode::PerScheme`, the whole subgroup a fiblet.
    raster: Pipeline,
    /// `Decode::PerScheme` only: one fiblet a lane, for the schemes without occlusion culling.
    raster_one_a_lane: Option<Pipeline>,
    build_pyramid: Pipeline,
    resolve: Pipeline,
    timestamps: Timestamps,
    /// The paper's coverage buffer (`Culling::Paper`), and the camera of the last frame drawn
    /// through [`Self::render_camera`], from whose depth it is built.
    coverage: Coverage,
    previous: Option<Camera>,
    /// Set at first and by [`Self::forget_previous_frame`]: the next two-pass frame sets every
    /// visibility bit first. Everything then counts as visible: pass 1 draws it all and pass 2
    /// tests it all against that depth, clearing the bits of what it hides, so that the second
    /// frame already culls. (All clear, pass 1 would draw nothing, pass 2 would find nothing
    /// hidden behind an empty depth and set every bit: two frames decoding it all.)
    visbits_stale: std::cell::Cell<bool>,
    far_lod: bool,
    /// Cuts and per-fiber states of the scene (none and all shown at first).
    interaction: Interaction,
}

impl ComputeRasterizer {
    /// Checks the device and the stream, makes the buffers and pipelines, with the default
    /// decode, the whole subgroup on each fiblet whatever the culling, so that every scheme
    /// draws the same pixels (`FIBLET_COMPUTE_LANES=auto|adaptive|N` picks another, for
    /// benchmarks).
    pub fn new(
        ctx: &Arc<Context>,
        scene: &FibletScene,
        gbuffer: &GBuffer,
    ) -> Result<ComputeRasterizer> {
        Self::with_decode(
            ctx,
            scene,
            gbuffer,
            decode_from_env(ctx.info.subgroup_size)?,
        )
    }

    /// As [`Self::new`], with the given decode.
    pub fn with_decode(
        ctx: &Arc<Context>,
        scene: &FibletScene,
        gbuffer: &GBuffer,
        decode: Decode,
    ) -> Result<ComputeRasterizer> {
        let missing = |feature: &str| GpuError::MissingFeature {
            device: ctx.info.name.clone(),
            feature: feature.into(),
        };
        if !ctx.info.buffer_int64_atomics {
            return Err(missing(
                "64-bit storage-buffer atomics (shaderBufferInt64Atomics)",
            ));
        }
        let lanes = ctx.info.subgroup_size;
        if !lanes.is_power_of_two() || lanes > RASTER_WORKGROUP {
            return Err(missing(&format!(
                "a power-of-two subgroup width up to {RASTER_WORKGROUP} (it has {lanes})"
            )));
        }
        if let Decode::Lanes(group) = decode {
            if !group.is_power_of_two() || group > lanes {
                return Err(GpuError::Parameter(format!(
                    "{group} lanes per fiblet: use a power of two up to the subgroup width {lanes}"
                )));
            }
        }
        let n = scene.points_per_fiblet;
        if !(4..=MAX_POINTS).contains(&n) {
            return Err(GpuError::Scene(format!(
                "{n} points per fiblet; the compute backend decodes 4 to {MAX_POINTS}"
            )));
        }
        let packing = Packing::for_points_per_fiblet(n);
        if scene.fiblet_count > packing.max_fiblets() || scene.fiblet_count > u64::from(u32::MAX) {
            return Err(GpuError::Scene(format!(
                "{} fiblets; the compute backend's 64-bit visibility word names at most {} \
                 with {n} points per fiblet (render a subset)",
                scene.fiblet_count,
                packing.max_fiblets()
            )));
        }
        let (w, hgt) = (gbuffer.width, gbuffer.height);
        let pixels = u64::from(w) * u64::from(hgt);
        let pyramid_layout = PyramidLayout::new(w, hgt);
        if pyramid_layout.levels.len() > MAX_PYRAMID_LEVELS {
            return Err(GpuError::Parameter(format!(
                "a {w}×{hgt} target is too large"
            )));
        }
        let vis = Buffer::storage(ctx, "compute visibility", pixels * 8)?;
        let visbits = Buffer::storage(
            ctx,
            "compute visibility bits",
            scene.fiblet_count.div_ceil(32) * 4,
        )?;
        let pyramid = Buffer::storage(
            ctx,
            "compute depth pyramid",
            pyramid_layout.total_floats * 4,
        )?;
        let depth = Buffer::storage(ctx, "compute resolved depth", pixels * 4)?;
        // Device-local like the rest: shader atomics on host-visible memory would cross PCIe;
        // `read_counters` copies them back.
        let counters = Buffer::storage(ctx, "compute counters", u64::from(COUNTER_WORDS) * 4 + 8)?;
        let params = Buffer::storage(
            ctx,
            "compute params",
            std::mem::size_of::<ComputeParams>() as u64,
        )?;
        let profile = profile_mode()?;
        let raster_pipeline = |group: u32, adaptive: bool| -> Result<Pipeline> {
            let spv = spirv::specialize(
                shaders::COMPUTE_RASTER,
                &[
                    (0, lanes),
                    (1, n),
                    (2, profile),
                    (3, group),
                    (4, u32::from(adaptive)),
                ],
            )?;
            Pipeline::compute(
                ctx,
                &spv,
                &[0, 2, 3, 4, 5, 6, 7, 8, 9, 10].map(Binding::storage_buffer),
                std::mem::size_of::<RasterPush>() as u32,
            )
        };
        let (raster, raster_one_a_lane) = match decode {
            Decode::PerScheme => (
                raster_pipeline(lanes, false)?,
                Some(raster_pipeline(1, false)?),
            ),
            Decode::PerBatch => (raster_pipeline(lanes, true)?, None),
            Decode::Lanes(group) => (raster_pipeline(group, false)?, None),
        };
        let build_pyramid = Pipeline::compute(
            ctx,
            shaders::COMPUTE_PYRAMID,
            &[Binding::storage_buffer(0), Binding::storage_buffer(1)],
            std::mem::size_of::<PyramidPush>() as u32,
        )?;
        let resolve = Pipeline::compute(
            ctx,
            shaders::COMPUTE_RESOLVE,
            &[
                Binding::storage_buffer(0),
                Binding::storage_buffer(2),
                Binding::storage_buffer(3),
                Binding::storage_buffer(4),
                Binding::storage_buffer(5),
                Binding::storage_image(6),
                Binding::storage_image(7),
                Binding::storage_image(8),
            ],
            0,
        )?;
        let timestamps = Timestamps::new(ctx, 2)?;
        let coverage = Coverage::new(ctx, w, hgt)?;
        Ok(ComputeRasterizer {
            ctx: ctx.clone(),
            fiblet_count: scene.fiblet_count,
            points_per_fiblet: n,
            width: w,
            height: hgt,
            packing,
            decode,
            subgroup: lanes,
            vis,
            visbits,
            pyramid,
            pyramid_layout,
            depth,
            counters,
            params,
            raster,
            raster_one_a_lane,
            build_pyramid,
            resolve,
            timestamps,
            coverage,
            previous: None,
            visbits_stale: std::cell::Cell::new(true),
            far_lod: false,
            interaction: Interaction::new(ctx, scene.fiber_count, scene.box_)?,
        })
    }

    /// The cuts and fiber states every frame applies.
    pub fn interaction(&self) -> &Interaction {
        &self.interaction
    }

    /// The interaction, for shading after the last frame.
    pub fn into_interaction(self) -> Interaction {
        self.interaction
    }

    /// Changes take effect from the next frame; the tractogram is not uploaded again.
    pub fn interaction_mut(&mut self) -> &mut Interaction {
        &mut self.interaction
    }

    /// Whether this rasterizer was made for scenes like `scene` and G-buffers like `gbuffer`.
    pub fn fits(&self, scene: &FibletScene, gbuffer: &GBuffer) -> bool {
        scene.fiblet_count == self.fiblet_count
            && scene.points_per_fiblet == self.points_per_fiblet
            && (gbuffer.width, gbuffer.height) == (self.width, self.height)
    }

    fn check_fits(&self, scene: &FibletScene, gbuffer: &GBuffer) -> Result<()> {
        if self.fits(scene, gbuffer) {
            Ok(())
        } else {
            Err(GpuError::Parameter(format!(
                "compute rasterizer made for {} fiblets of {} points at {}×{}, given {} of {} at                  {}×{}",
                self.fiblet_count,
                self.points_per_fiblet,
                self.width,
                self.height,
                scene.fiblet_count,
                scene.points_per_fiblet,
                gbuffer.width,
                gbuffer.height
            )))
        }
    }

    /// Far level of detail (METHOD §4): a fiblet whose box spans under 4 pixels on screen is
    /// drawn as one segment, from its first point to the next fiblet's, as the mesh pipeline.
    pub fn set_far_lod(&mut self, on: bool) {
        self.far_lod = on;
    }

    /// How the lanes share out the decode.
    pub fn decode(&self) -> Decode {
        self.decode
    }

    /// How many lanes decode one fiblet together in frames culled by `culling`: the decode's
    /// operation order is fiblet-codec's `decode_parallel_prefix(.., lanes)`; with
    /// [`Decode::PerBatch`], batches where many fiblets survive decode one fiblet a lane
    /// (`decode_parallel_prefix(.., 1)`) and the others with this many.
    pub fn lanes_for(&self, culling: Culling) -> u32 {
        match self.decode {
            Decode::Lanes(group) => group,
            Decode::PerBatch => self.subgroup,
            Decode::PerScheme => match culling {
                Culling::None | Culling::Frustum => 1,
                Culling::Paper | Culling::TwoPass => self.subgroup,
            },
        }
    }

    fn raster_for(&self, culling: Culling) -> &Pipeline {
        match (&self.raster_one_a_lane, culling) {
            (Some(p), Culling::None | Culling::Frustum) => p,
            _ => &self.raster,
        }
    }

    /// How depth and id share the visibility word for this stream.
    pub fn packing(&self) -> Packing {
        self.packing
    }

    /// Device memory of the backend's own buffers (beyond the scene and the G-buffer).
    pub fn bytes(&self) -> u64 {
        [
            &self.vis,
            &self.visbits,
            &self.pyramid,
            &self.depth,
            &self.counters,
            &self.params,
        ]
        .iter()
        .map(|b| b.size)
        .chain([self.coverage.bytes()])
        .sum()
    }

    fn frame_params(&self, s: &FibletScene, view_proj_mm: &Mat4) -> ComputeParams {
        let scale = s.box_[3];
        let b2c = params::box_to_clip(view_proj_mm, [s.box_[0], s.box_[1], s.box_[2]], scale);
        let n = s.points_per_fiblet;
        let mut level_offset = [0u32; 16];
        for (slot, level) in level_offset.iter_mut().zip(&self.pyramid_layout.levels) {
            *slot = level.2;
        }
        // Every point of a fiblet, and the next fiblet's first, lies within (N + 1)·δ of its
        // first point (the first segment is δ plus two anchor grid steps, the join δ plus the
        // encoder's error, under a step): a margin of one δ and four grid steps.
        let radius = (n as f32 + 1.0) * (s.max_step_mm / scale) + 4.0 / 65535.0;
        ComputeParams {
            box_to_clip: b2c.to_cols_array_2d(),
            planes: params::planes(&b2c),
            viewport: [self.width as f32, self.height as f32, 0.0, 0.0],
            fiblet_count: s.fiblet_count as u32,
            points_per_fiblet: n,
            block_words: s.block_words,
            segment_bits: self.packing.segment_bits,
            radius,
            mode: s.mode,
            pyramid_levels: self.pyramid_layout.levels.len() as u32,
            max_step: s.max_step_mm / scale,
            level_offset,
            blocks_address: s.blocks.device_address(),
            pad: [0; 2],
        }
    }

    fn dispatch_raster(
        &self,
        cmd: vk::CommandBuffer,
        scene: &FibletScene,
        raster: &Pipeline,
        pass: u32,
        frustum_on: bool,
    ) {
        let batches = (self.fiblet_count.div_ceil(u64::from(RASTER_WORKGROUP))).max(1);
        let groups = batches.min(u64::from(MAX_GROUPS)) as u32;
        let push = RasterPush {
            pass,
            frustum_on: u32::from(frustum_on),
            group_count: groups,
            lod: u32::from(self.far_lod),
        };
        raster.bind(cmd);
        raster.push_descriptors(
            cmd,
            &[
                Descriptor::Buffer(0, &self.params),
                Descriptor::Buffer(2, &scene.fibers),
                Descriptor::Buffer(3, &scene.rotations),
                Descriptor::Buffer(4, &self.vis),
                Descriptor::Buffer(5, &self.visbits),
                Descriptor::Buffer(6, &self.pyramid),
                Descriptor::Buffer(7, &self.counters),
                Descriptor::Buffer(8, &self.coverage.params),
                Descriptor::Buffer(9, &self.coverage.texels),
                Descriptor::Buffer(10, &self.interaction.params),
            ],
        );
        raster.push_constants(cmd, bytemuck::bytes_of(&push));
        // SAFETY: `cmd` is recording with the pipeline bound and its descriptors pushed.
        unsafe { self.ctx.device.cmd_dispatch(cmd, groups, 1, 1) };
        command::full_barrier(&self.ctx, cmd);
    }

    fn dispatch_pyramid(&self, cmd: vk::CommandBuffer) {
        self.build_pyramid.bind(cmd);
        self.build_pyramid.push_descriptors(
            cmd,
            &[
                Descriptor::Buffer(0, &self.vis),
                Descriptor::Buffer(1, &self.pyramid),
            ],
        );
        let levels = &self.pyramid_layout.levels;
        for (l, &(w, h, offset)) in levels.iter().enumerate() {
            let src = if l == 0 { (0, 0, 0) } else { levels[l - 1] };
            let push = PyramidPush {
                src_offset: src.2,
                src_width: src.0,
                src_height: src.1,
                dst_offset: offset,
                dst_width: w,
                dst_height: h,
                from_vis: u32::from(l == 0),
                pad: 0,
            };
            self.build_pyramid
                .push_constants(cmd, bytemuck::bytes_of(&push));
            // SAFETY: as in `dispatch_raster`.
            unsafe {
                self.ctx
                    .device
                    .cmd_dispatch(cmd, w.div_ceil(8), h.div_ceil(8), 1)
            };
            command::full_barrier(&self.ctx, cmd);
        }
    }

    fn dispatch_resolve(&self, cmd: vk::CommandBuffer, scene: &FibletScene, g: &GBuffer) {
        self.resolve.bind(cmd);
        self.resolve.push_descriptors(
            cmd,
            &[
                Descriptor::Buffer(0, &self.params),
                Descriptor::Buffer(2, &scene.fibers),
                Descriptor::Buffer(3, &scene.rotations),
                Descriptor::Buffer(4, &self.vis),
                Descriptor::Buffer(5, &self.depth),
                Descriptor::Image(6, &g.fiber_id),
                Descriptor::Image(7, &g.tangent),
                Descriptor::Image(8, &g.point),
            ],
        );
        let region = [crate::image::whole_image_copy(
            vk::ImageAspectFlags::DEPTH,
            g.width,
            g.height,
        )];
        // SAFETY: `cmd` is recording; the resolve pipeline is bound with its descriptors, the
        // storage images are in GENERAL layout (gbuffer.rs).
        unsafe {
            self.ctx.device.cmd_dispatch(
                cmd,
                g.width.div_ceil(SCREEN_WORKGROUP),
                g.height.div_ceil(SCREEN_WORKGROUP),
                1,
            );
        }
        command::full_barrier(&self.ctx, cmd);
        let aspect = g.depth.aspect();
        let transfer = vk::ImageLayout::TRANSFER_DST_OPTIMAL;
        command::image_barrier(&self.ctx, cmd, g.depth.raw, aspect, LAYOUT, transfer);
        // SAFETY: `cmd` is recording outside a render pass; the depth buffer holds
        // width × height f32 and the image, with TRANSFER_DST usage, is in `transfer` layout.
        unsafe {
            self.ctx.device.cmd_copy_buffer_to_image(
                cmd,
                self.depth.raw,
                g.depth.raw,
                transfer,
                &region,
            )
        };
        command::image_barrier(&self.ctx, cmd, g.depth.raw, aspect, transfer, LAYOUT);
    }

    /// Records one frame for the camera `view_proj_mm` (RAS+ mm → Vulkan clip): everything from
    /// clearing the visibility buffer to the resolved G-buffer (ids, tangents and depth are all
    /// overwritten, so no G-buffer clear is needed). Counters are reset at the start of the
    /// frame; read them with [`Self::read_counters`] after the submission completes. With
    /// `Culling::Paper` it tests against the coverage [`Self::record_coverage`] recorded before
    /// it in `cmd`.
    ///
    /// `scene` and `gbuffer` must be those this rasterizer [`fits`](Self::fits) (checked by
    /// [`Self::render`]; a mismatch here is a programming error and draws garbage, not UB,
    /// since every index is bounded by the buffers made for the checked shape).
    pub fn record_frame(
        &self,
        cmd: vk::CommandBuffer,
        scene: &FibletScene,
        gbuffer: &GBuffer,
        view_proj_mm: &Mat4,
        culling: Culling,
    ) {
        self.record_frame_decoded_as(cmd, scene, gbuffer, view_proj_mm, culling, culling);
    }

    /// [`Self::record_frame`] culled by `culling`, decoded as `decode_as` decodes.
    fn record_frame_decoded_as(
        &self,
        cmd: vk::CommandBuffer,
        scene: &FibletScene,
        gbuffer: &GBuffer,
        view_proj_mm: &Mat4,
        culling: Culling,
        decode_as: Culling,
    ) {
        let raster = self.raster_for(decode_as);
        let p = self.frame_params(scene, view_proj_mm);
        // SAFETY: `cmd` is recording outside a render pass; the params buffer has TRANSFER_DST
        // and is exactly size_of::<ComputeParams>() (≤ 65536, a multiple of 4) long.
        unsafe {
            self.ctx
                .device
                .cmd_update_buffer(cmd, self.params.raw, 0, bytemuck::bytes_of(&p))
        };
        let b2c = Mat4::from_cols_array_2d(&p.box_to_clip);
        self.interaction
            .record_update(cmd, &b2c, self.width, self.height);
        command::fill_buffer(&self.ctx, cmd, self.vis.raw, u32::MAX);
        command::fill_buffer(&self.ctx, cmd, self.counters.raw, 0);
        if culling == Culling::TwoPass && self.visbits_stale.replace(false) {
            command::fill_buffer(&self.ctx, cmd, self.visbits.raw, u32::MAX);
        }
        command::full_barrier(&self.ctx, cmd);
        match culling {
            Culling::None => self.dispatch_raster(cmd, scene, raster, 0, false),
            Culling::Frustum => self.dispatch_raster(cmd, scene, raster, 0, true),
            Culling::TwoPass => {
                self.dispatch_raster(cmd, scene, raster, 1, true);
                self.dispatch_pyramid(cmd);
                self.dispatch_raster(cmd, scene, raster, 2, true);
            }
            Culling::Paper => self.dispatch_raster(cmd, scene, raster, 3, true),
        }
        self.dispatch_resolve(cmd, scene, gbuffer);
    }

    /// Records the paper's coverage buffer for `Culling::Paper`: `gbuffer`'s depth (the frame
    /// drawn with `previous`) seen from `current`. Without a previous camera (or one of another
    /// size) the coverage culls nothing. Must be recorded before [`Self::record_frame`]
    /// overwrites the G-buffer.
    pub fn record_coverage(
        &self,
        cmd: vk::CommandBuffer,
        scene: &FibletScene,
        gbuffer: &GBuffer,
        previous: Option<&Camera>,
        current: &Camera,
    ) {
        self.coverage
            .record(cmd, gbuffer, previous, current, scene.sphere_radius_mm());
    }

    /// Records and submits one frame between two timestamps, waits for it, and returns its
    /// counters and GPU time. `Culling::Paper` needs the previous frame's camera: use
    /// [`Self::render_camera`].
    pub fn render(
        &self,
        scene: &FibletScene,
        gbuffer: &GBuffer,
        view_proj_mm: &Mat4,
        culling: Culling,
    ) -> Result<ComputeFrame> {
        if culling == Culling::Paper {
            return Err(GpuError::Parameter(
                "paper culling builds on the previous frame's camera: use render_camera".into(),
            ));
        }
        self.submit_frame(scene, gbuffer, view_proj_mm, culling, culling, None)
    }

    /// What a frame culled by `culling` must look like: every fiblet drawn, decoded as
    /// `culling` decodes them (the same rounding order), without touching the culling state
    /// (visibility bits, previous camera). Wrongly culled pixels are those that differ from it.
    pub fn render_unculled_as(
        &self,
        scene: &FibletScene,
        gbuffer: &GBuffer,
        view_proj_mm: &Mat4,
        culling: Culling,
    ) -> Result<ComputeFrame> {
        self.submit_frame(scene, gbuffer, view_proj_mm, Culling::None, culling, None)
    }

    /// [`Self::render`] for `camera`, which also remembers it: with `Culling::Paper` each frame
    /// culls against the coverage of the frame before (the first, or the first after
    /// [`Self::forget_previous_frame`], culls by the frustum only).
    pub fn render_camera(
        &mut self,
        scene: &FibletScene,
        gbuffer: &GBuffer,
        camera: &Camera,
        culling: Culling,
    ) -> Result<ComputeFrame> {
        let previous = self.previous.take();
        let coverage = (culling == Culling::Paper).then_some((previous.as_ref(), camera));
        let frame = self.submit_frame(
            scene,
            gbuffer,
            &camera.view_proj(),
            culling,
            culling,
            coverage,
        );
        self.previous = Some(*camera);
        frame
    }

    /// Records the frame [`Self::render_camera`] submits, between two timestamps, into the
    /// caller's `cmd` (a window's frame), and remembers `camera` as the previous one. Read its
    /// counters and GPU time with [`Self::last_frame`] once `cmd` has completed.
    pub fn record_camera_frame(
        &mut self,
        cmd: vk::CommandBuffer,
        scene: &FibletScene,
        gbuffer: &GBuffer,
        camera: &Camera,
        culling: Culling,
    ) -> Result<()> {
        self.check_fits(scene, gbuffer)?;
        let previous = self.previous.take();
        self.timestamps.reset(cmd);
        self.timestamps
            .write(cmd, vk::PipelineStageFlags2::TOP_OF_PIPE, 0);
        if culling == Culling::Paper {
            self.record_coverage(cmd, scene, gbuffer, previous.as_ref(), camera);
        }
        self.record_frame(cmd, scene, gbuffer, &camera.view_proj(), culling);
        self.timestamps
            .write(cmd, vk::PipelineStageFlags2::BOTTOM_OF_PIPE, 1);
        self.previous = Some(*camera);
        Ok(())
    }

    /// Counters and GPU time of the last frame recorded by [`Self::record_camera_frame`],
    /// after its command buffer completed.
    pub fn last_frame(&self) -> Result<ComputeFrame> {
        let t = self.timestamps.read_ns()?;
        Ok(ComputeFrame {
            counters: self.read_counters()?,
            gpu_ms: (t[1] - t[0]).max(0.0) / 1e6,
        })
    }

    /// The next [`Self::render_camera`] has no previous frame (a new camera path), and the
    /// next two-pass frame starts from "everything visible".
    pub fn forget_previous_frame(&mut self) {
        self.previous = None;
        self.visbits_stale.set(true);
    }

    fn submit_frame(
        &self,
        scene: &FibletScene,
        gbuffer: &GBuffer,
        view_proj_mm: &Mat4,
        culling: Culling,
        decode_as: Culling,
        coverage: Option<(Option<&Camera>, &Camera)>,
    ) -> Result<ComputeFrame> {
        self.check_fits(scene, gbuffer)?;
        command::submit(&self.ctx, |cmd| {
            self.timestamps.reset(cmd);
            self.timestamps
                .write(cmd, vk::PipelineStageFlags2::TOP_OF_PIPE, 0);
            if let Some((previous, current)) = coverage {
                self.record_coverage(cmd, scene, gbuffer, previous, current);
            }
            self.record_frame_decoded_as(cmd, scene, gbuffer, view_proj_mm, culling, decode_as);
            self.timestamps
                .write(cmd, vk::PipelineStageFlags2::BOTTOM_OF_PIPE, 1);
            Ok(())
        })?;
        let t = self.timestamps.read_ns()?;
        Ok(ComputeFrame {
            counters: self.read_counters()?,
            gpu_ms: (t[1] - t[0]).max(0.0) / 1e6,
        })
    }

    /// The counters of the last completed frame.
    pub fn read_counters(&self) -> Result<ComputeCounters> {
        let bytes = self.counters.download()?;
        let words: Vec<u32> = bytes
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if words[COUNTER_COMPUTE_ERROR] != 0 {
            return Err(GpuError::MissingFeature {
                device: self.ctx.info.name.clone(),
                feature: format!(
                    "a fixed compute subgroup width of {} (the raster shader saw another)",
                    self.ctx.info.subgroup_size
                ),
            });
        }
        Ok(ComputeCounters {
            tested: words[COUNTER_TESTED],
            frustum_culled: words[COUNTER_CULLED_FRUSTUM],
            occlusion_culled: words[COUNTER_CULLED_OCCLUSION],
            decoded: words[COUNTER_DECODED],
            lod: words[COUNTER_CULLED_LOD],
            lane_decoded: words[COUNTER_COMPUTE_LANE_DECODED],
            removed: words[COUNTER_CULLED_CUT],
            segments: u64::from(words[COUNTER_WORDS as usize])
                | (u64::from(words[COUNTER_WORDS as usize + 1]) << 32),
        })
    }

    /// The visibility buffer of the last frame (for tests and debugging).
    pub fn read_visibility(&self) -> Result<Vec<u64>> {
        let bytes = self.vis.download()?;
        Ok(bytes
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect())
    }
}

/// `FIBLET_COMPUTE_LANES` (benchmarks): `auto` or unset (per scheme), `adaptive` (per batch)
/// or lanes per fiblet in every batch.
fn decode_from_env(subgroup: u32) -> Result<Decode> {
    match std::env::var("FIBLET_COMPUTE_LANES") {
        // One rounding order for every culling scheme: toggling culling moves no pixel.
        Err(_) => Ok(Decode::Lanes(subgroup)),
        Ok(v) => Decode::parse(&v).ok_or_else(|| {
            GpuError::Parameter(format!(
                "FIBLET_COMPUTE_LANES={v:?}: expected auto, adaptive or a power of two up to \
                 the subgroup width"
            ))
        }),
    }
}

/// `FIBLET_COMPUTE_PROFILE` (benchmarks only, docs/compute-raster.md): 0 or unset draws; 1
/// decodes every surviving fiblet but draws one pixel of it; 2 only culls. It splits a frame's
/// time into culling, decoding and rasterizing on a real GPU, where no profiler may be at hand.
fn profile_mode() -> Result<u32> {
    match std::env::var("FIBLET_COMPUTE_PROFILE") {
        Err(_) => Ok(0),
        Ok(v) => match v.as_str() {
            "0" | "" => Ok(0),
            "1" => Ok(1),
            "2" => Ok(2),
            other => Err(GpuError::Parameter(format!(
                "FIBLET_COMPUTE_PROFILE={other:?}: expected 0 (draw), 1 (decode only) or 2 (cull only)"
            ))),
        },
    }
}
