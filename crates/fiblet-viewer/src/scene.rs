//! What the window shows: the tractograms on the device (each with its own look, criteria and
//! selection), drawn with one camera, composited by depth, shaded; offscreen pictures of any
//! size and picking from the same state.

use std::sync::Arc;

use fiblet_format::Tractogram;
use fiblet_gpu::backend::Backend;
use fiblet_gpu::camera::Camera;
use fiblet_gpu::colormap::{ColorMap, ColorScale};
use fiblet_gpu::compute::ComputeRasterizer;
use fiblet_gpu::criteria::{self, Compare, Criteria};
use fiblet_gpu::interact::{Cut, Interaction, FIBER_HIDDEN, FIBER_SELECTED};
use fiblet_gpu::pick::Pick;
use fiblet_gpu::raster::{Culling, FrameStats, MeshOptions, PipelineKind, Renderer};
use fiblet_gpu::scene::FibletScene;
use fiblet_gpu::shade::{ColourBy, ShadeOptions, Shader};
use fiblet_gpu::{Context, GpuError};

use crate::loading::{Fiblets, Loaded};

/// How a tractogram's fibers are coloured, as `fiblet render --shading` names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shading {
    Illuminated,
    Orientation,
    Endpoints,
    Fiber,
    Solid,
    Colormap,
}

impl Shading {
    pub const ALL: [Shading; 6] = [
        Shading::Illuminated,
        Shading::Orientation,
        Shading::Endpoints,
        Shading::Fiber,
        Shading::Solid,
        Shading::Colormap,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Shading::Illuminated => "illuminated",
            Shading::Orientation => "orientation",
            Shading::Endpoints => "endpoints",
            Shading::Fiber => "fiber",
            Shading::Solid => "solid",
            Shading::Colormap => "colormap",
        }
    }

    pub fn parse(s: &str) -> Option<Shading> {
        Shading::ALL.into_iter().find(|m| m.name() == s.trim())
    }
}

/// What the colour map of [`Shading::Colormap`] shows.
#[derive(Clone, Debug, PartialEq)]
pub enum ColourSource {
    Length,
    /// Distance of each fiber to the near-criterion point (or the data's centre).
    Distance,
    /// A per-streamline property of the file.
    Property(String),
}

/// Per-fiber criteria of one tractogram (the panel's sliders).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Filters {
    pub min_length: Option<f32>,
    pub max_length: Option<f32>,
    /// Keep fibers passing within R mm of a point.
    pub near: Option<([f32; 3], f32)>,
    /// Keep fibers whose property compares true.
    pub property: Option<(String, Compare, f32)>,
}

/// The look of one tractogram.
#[derive(Clone, Debug, PartialEq)]
pub struct Look {
    pub shading: Shading,
    pub colormap: ColorMap,
    pub colour_by: ColourSource,
    pub range: Option<(f32, f32)>,
    pub reversed: bool,
    /// Every shading option but the colour source, which `shading` decides.
    pub options: ShadeOptions,
}

impl Default for Look {
    fn default() -> Self {
        Look {
            shading: Shading::Orientation,
            colormap: ColorMap::Viridis,
            colour_by: ColourSource::Length,
            range: None,
            reversed: false,
            options: ShadeOptions::default(),
        }
    }
}

impl Look {
    /// The shading pass's options.
    pub fn shade_options(&self) -> ShadeOptions {
        let mut o = self.options;
        o.colour = match self.shading {
            Shading::Illuminated | Shading::Orientation => ColourBy::Orientation,
            Shading::Endpoints | Shading::Colormap => ColourBy::PerFiber,
            Shading::Fiber => ColourBy::Fiber,
            Shading::Solid => ColourBy::Solid,
        };
        o.lighting |= self.shading == Shading::Illuminated;
        o
    }
}

/// Render targets of one tractogram at one size and backend.
struct Target {
    renderer: Renderer,
    compute: Option<ComputeRasterizer>,
    shader: Shader,
    width: u32,
    height: u32,
    backend: Backend,
}

impl Target {
    fn new(
        ctx: &Arc<Context>,
        scene: &FibletScene,
        width: u32,
        height: u32,
        backend: Backend,
        interaction: Interaction,
    ) -> Result<Target, GpuError> {
        let mut renderer = Renderer::new(ctx, width, height)?;
        let compute = match backend {
            Backend::Compute => {
                let mut c = ComputeRasterizer::new(ctx, scene, &renderer.gbuffer)?;
                *c.interaction_mut() = interaction;
                Some(c)
            }
            Backend::Raster(_) => {
                renderer.set_interaction(Some(interaction));
                None
            }
        };
        Ok(Target {
            shader: Shader::new(ctx, width, height)?,
            renderer,
            compute,
            width,
            height,
            backend,
        })
    }

    fn interaction_mut(&mut self) -> Option<&mut Interaction> {
        match &mut self.compute {
            Some(c) => Some(c.interaction_mut()),
            None => self.renderer.interaction_mut(),
        }
    }

    fn interaction(&self) -> Option<&Interaction> {
        match &self.compute {
            Some(c) => Some(c.interaction()),
            None => self.renderer.interaction(),
        }
    }

    fn into_interaction(mut self) -> Option<Interaction> {
        match self.compute.take() {
            Some(c) => Some(c.into_interaction()),
            None => self.renderer.take_interaction(),
        }
    }
}

/// One tractogram in the view.
pub struct Layer {
    pub name: String,
    pub path: Option<std::path::PathBuf>,
    pub host: Tractogram,
    pub lengths: Vec<f32>,
    pub visible: bool,
    pub look: Look,
    pub filters: Filters,
    /// Selected fibers (by index).
    pub selected: Vec<bool>,
    /// Fibers hidden by hand (besides the criteria).
    pub hidden_by_hand: Vec<bool>,
    /// Fibers the criteria keep, after the last [`Layer::refresh_states`].
    pub kept: usize,
    pub fiblet_bytes: u64,
    pub load_seconds: f64,
    scene: FibletScene,
    target: Option<Target>,
    /// The interaction while no target holds it.
    spare: Option<Interaction>,
    states: Vec<u32>,
    pub stats: FrameStats,
}

fn pack_colour(c: [u8; 3]) -> u32 {
    (u32::from(c[0]) << 8) | (u32::from(c[1]) << 16) | (u32::from(c[2]) << 24)
}

impl Layer {
    /// Uploads a loaded tractogram (refused with both sizes when it does not fit the device).
    pub fn upload(ctx: &Arc<Context>, loaded: Loaded, reserved: u64) -> Result<Layer, GpuError> {
        let Loaded {
            name,
            path,
            host,
            fiblets,
            seconds,
        } = loaded;
        let scene = FibletScene::new(
            ctx,
            fiblets.header(),
            &fiblets.blocks(),
            &fiblets.fibers(),
            reserved,
        )?;
        let fiblet_bytes = fiblets.bytes();
        let n = scene.fiber_count as usize;
        // a benchmark's stream may come without its points (lengths from the fiber table)
        let lengths = if host.points.is_empty() {
            let scale = fiblets.header().box_transform.scale_mm;
            fiblets
                .fibers()
                .iter()
                .map(|f| f.point_count.saturating_sub(1) as f32 * f.step * scale)
                .collect()
        } else {
            criteria::fiber_lengths(&host.points, &host.offsets)
        };
        drop::<Fiblets>(fiblets);
        if !host.points.is_empty() && host.offsets.len().saturating_sub(1) != n {
            return Err(GpuError::Scene(format!(
                "{name}: {} streamlines decoded but {n} in the fiblet stream",
                host.offsets.len().saturating_sub(1)
            )));
        }
        let interaction = Interaction::new(ctx, scene.fiber_count, scene.box_)?;
        let mut layer = Layer {
            name,
            path,
            lengths,
            visible: true,
            look: Look::default(),
            filters: Filters::default(),
            selected: vec![false; n],
            hidden_by_hand: vec![false; n],
            kept: n,
            fiblet_bytes,
            load_seconds: seconds,
            host,
            scene,
            target: None,
            spare: Some(interaction),
            states: vec![0; n],
            stats: FrameStats::default(),
        };
        layer.refresh_states()?;
        Ok(layer)
    }

    pub fn fiber_count(&self) -> usize {
        self.selected.len()
    }

    pub fn segment_count(&self) -> u64 {
        self.scene.segment_count
    }

    /// The stream on the device.
    pub(crate) fn scene(&self) -> &FibletScene {
        &self.scene
    }

    /// Bytes this tractogram holds on the device (stream, targets, per-fiber states).
    pub fn device_bytes(&self) -> u64 {
        let t = self.target.as_ref().map_or(0, |t| {
            t.renderer.bytes() + t.compute.as_ref().map_or(0, |c| c.bytes())
        });
        self.scene.bytes + t + self.interaction().map_or(0, |i| i.bytes())
    }

    /// The data's box, lo and hi (mm).
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        if self.host.points.is_empty() {
            return self.scene.bounds;
        }
        fiblet_gpu::camera::bounds(&self.host.points)
    }

    /// Names of the per-streamline properties with one column.
    pub fn properties(&self) -> Vec<String> {
        self.host
            .streamline_data
            .iter()
            .filter(|d| d.columns == 1)
            .map(|d| d.name.clone())
            .collect()
    }

    fn property(&self, name: &str) -> Option<Vec<f32>> {
        self.host
            .streamline_data
            .iter()
            .find(|d| d.name == name && d.columns == 1)
            .map(|d| d.data.clone())
    }

    /// The values the colour map shows, one a fiber.
    pub fn colour_values(&self) -> Vec<f32> {
        match &self.look.colour_by {
            ColourSource::Length => self.lengths.clone(),
            ColourSource::Distance => {
                let centre = self.filters.near.map_or_else(
                    || {
                        let (lo, hi) = self.bounds();
                        [0, 1, 2].map(|k| (lo[k] + hi[k]) * 0.5)
                    },
                    |(c, _)| c,
                );
                criteria::distances_to_point(&self.host.points, &self.host.offsets, centre)
            }
            ColourSource::Property(name) => self
                .property(name)
                .unwrap_or_else(|| vec![0.0; self.fiber_count()]),
        }
    }

    fn criteria(&self) -> Criteria {
        let mut c = Criteria {
            min_length: self.filters.min_length,
            max_length: self.filters.max_length,
            ..Default::default()
        };
        if let Some(near) = self.filters.near {
            c.near.push(near);
        }
        if let Some((name, cmp, v)) = &self.filters.property {
            if let Some(values) = self.property(name) {
                c.properties.push((values, *cmp, *v));
            }
        }
        c
    }

    /// Recomputes every fiber's state word (criteria, hand-hidden, selection, colour) and
    /// uploads it.
    pub fn refresh_states(&mut self) -> Result<(), GpuError> {
        let crit = self.criteria();
        let points = !self.host.points.is_empty();
        let keep = if crit.is_empty() || !points {
            vec![true; self.fiber_count()]
        } else {
            crit.keep(&self.host.points, &self.host.offsets)
        };
        let colours = match self.look.shading {
            _ if !points => None,
            Shading::Endpoints => Some(criteria::endpoint_colours(
                &self.host.points,
                &self.host.offsets,
            )),
            Shading::Colormap => {
                let mut scale = ColorScale::new(self.look.colormap);
                scale.range = self.look.range;
                scale.reversed = self.look.reversed;
                Some(scale.colours(&self.colour_values()))
            }
            _ => None,
        };
        self.kept = 0;
        for i in 0..self.fiber_count() {
            let mut s = 0;
            if !keep[i] || self.hidden_by_hand[i] {
                s |= FIBER_HIDDEN;
            } else {
                self.kept += 1;
            }
            if self.selected[i] {
                s |= FIBER_SELECTED;
            }
            if let Some(c) = &colours {
                s |= pack_colour(c[i]);
            }
            self.states[i] = s;
        }
        let states = self.states.clone();
        if let Some(i) = self.interaction_mut() {
            i.set_states(&states)?;
        }
        Ok(())
    }

    /// Sets the cuts shared by every tractogram.
    pub fn set_cuts(&mut self, cuts: &[Cut]) -> Result<(), GpuError> {
        match self.interaction_mut() {
            Some(i) => i.set_cuts(cuts),
            None => Ok(()),
        }
    }

    fn interaction_mut(&mut self) -> Option<&mut Interaction> {
        match &mut self.target {
            Some(t) => t.interaction_mut(),
            None => self.spare.as_mut(),
        }
    }

    fn interaction(&self) -> Option<&Interaction> {
        match &self.target {
            Some(t) => t.interaction(),
            None => self.spare.as_ref(),
        }
    }

    /// Makes the render targets for `width` × `height` and `backend` if they differ.
    fn ensure_target(
        &mut self,
        ctx: &Arc<Context>,
        width: u32,
        height: u32,
        backend: Backend,
    ) -> Result<(), GpuError> {
        if let Some(t) = &self.target {
            if (t.width, t.height, t.backend) == (width, height, backend) {
                return Ok(());
            }
        }
        if let Some(old) = self.target.take() {
            self.spare = old.into_interaction();
        }
        let interaction = match self.spare.take() {
            Some(i) => i,
            None => Interaction::new(ctx, self.scene.fiber_count, self.scene.box_)?,
        };
        self.target = Some(Target::new(
            ctx,
            &self.scene,
            width,
            height,
            backend,
            interaction,
        )?);
        Ok(())
    }

    /// A fresh interaction with this layer's cuts and states (offscreen pictures).
    fn copy_interaction(&self, ctx: &Arc<Context>, cuts: &[Cut]) -> Result<Interaction, GpuError> {
        let mut i = Interaction::new(ctx, self.scene.fiber_count, self.scene.box_)?;
        i.set_cuts(cuts)?;
        i.set_states(&self.states)?;
        Ok(i)
    }

    /// Drops the render targets (a window resize remakes them).
    pub fn release_target(&mut self) {
        if let Some(old) = self.target.take() {
            self.spare = old.into_interaction();
        }
    }
}

/// The drawing state of the window.
pub struct View {
    pub ctx: Arc<Context>,
    pub layers: Vec<Layer>,
    pub backend: Backend,
    pub culling: Culling,
    pub cuts: Vec<Cut>,
    compositor: fiblet_gpu::composite::Compositor,
}

/// What the overlay shows of the last frame.
#[derive(Clone, Copy, Debug, Default)]
pub struct Totals {
    pub gpu_ms: f64,
    pub fiblets_decoded: u64,
    pub fiblets_culled: u64,
    pub segments: u64,
}

impl View {
    pub fn new(ctx: &Arc<Context>, backend: Backend, culling: Culling) -> Result<View, GpuError> {
        Ok(View {
            ctx: ctx.clone(),
            layers: Vec::new(),
            backend,
            culling,
            cuts: Vec::new(),
            compositor: fiblet_gpu::composite::Compositor::new(ctx)?,
        })
    }

    /// The device bytes every tractogram holds.
    pub fn device_bytes(&self) -> u64 {
        self.layers.iter().map(Layer::device_bytes).sum()
    }

    /// Adds a loaded tractogram.
    pub fn add(&mut self, loaded: Loaded) -> Result<(), GpuError> {
        let mut layer = Layer::upload(&self.ctx, loaded, self.device_bytes())?;
        layer.set_cuts(&self.cuts)?;
        self.layers.push(layer);
        Ok(())
    }

    /// Box around every tractogram.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        self.layers
            .iter()
            .map(Layer::bounds)
            .reduce(|(alo, ahi), (blo, bhi)| {
                (
                    [0, 1, 2].map(|k| alo[k].min(blo[k])),
                    [0, 1, 2].map(|k| ahi[k].max(bhi[k])),
                )
            })
    }

    pub fn set_cuts(&mut self, cuts: Vec<Cut>) -> Result<(), GpuError> {
        for l in &mut self.layers {
            l.set_cuts(&cuts)?;
        }
        self.cuts = cuts;
        Ok(())
    }

    /// Sums of the last frame's counters.
    pub fn totals(&self) -> Totals {
        let mut t = Totals::default();
        for l in self.layers.iter().filter(|l| l.visible) {
            t.gpu_ms += l.stats.gpu_ms;
            t.fiblets_decoded += l.stats.fiblets_decoded;
            t.fiblets_culled +=
                l.stats.culled_frustum + l.stats.culled_occlusion + l.stats.culled_cut;
            t.segments += l.stats.segments;
        }
        t
    }

    /// Reads the counters of the frame that last completed (the compute backend's; the mesh
    /// pipeline's come back with its draw in `prepare`).
    pub fn collect_stats(&mut self) -> Result<(), GpuError> {
        for l in self.layers.iter_mut().filter(|l| l.visible) {
            if let Some(Target {
                compute: Some(c), ..
            }) = &l.target
            {
                l.stats = c.last_frame()?.into();
            }
        }
        Ok(())
    }

    /// Before recording a window frame: render targets of the window's size and backend.
    pub fn prepare(&mut self, camera: &Camera) -> Result<(), GpuError> {
        let (w, h) = (camera.width, camera.height);
        for l in self.layers.iter_mut().filter(|l| l.visible) {
            l.ensure_target(&self.ctx, w, h, self.backend)?;
            if let (Backend::Raster(kind), Some(t)) = (self.backend, l.target.as_mut()) {
                let options = MeshOptions {
                    culling: self.culling,
                    prefix_width: 0,
                };
                // Submitted on its own, before the window's command buffer: recorded into that
                // buffer (Renderer::record_fiblets), the shading that follows it in the same
                // buffer read an empty G-buffer on lavapipe, although the frame's ids were
                // there after it (not understood; the compute backend records in place).
                t.renderer.prepare_fiblets(&l.scene, kind, options, None)?;
                l.stats = draw_mesh(&mut t.renderer, &l.scene, camera, kind, self.culling)?;
            }
        }
        Ok(())
    }

    /// Records the compute frames, the shading and the composite of every visible layer into
    /// `cmd`; returns the image that holds the picture (GENERAL layout), if any layer shows.
    pub fn record(
        &mut self,
        cmd: fiblet_gpu::vk::CommandBuffer,
        camera: &Camera,
    ) -> Result<Option<&fiblet_gpu::image::Image>, GpuError> {
        let culling = self.culling;
        let mut first: Option<usize> = None;
        for (k, l) in self.layers.iter_mut().enumerate() {
            if !l.visible {
                continue;
            }
            let look = l.look.shade_options();
            let Some(t) = l.target.as_mut() else {
                continue;
            };
            match (t.compute.as_mut(), self.backend) {
                (Some(c), _) => {
                    c.record_camera_frame(cmd, &l.scene, &t.renderer.gbuffer, camera, culling)?
                }
                // drawn by `prepare`
                (None, Backend::Raster(_)) => {}
                (None, Backend::Compute) => {
                    return Err(GpuError::Parameter(
                        "compute target without rasterizer".into(),
                    ))
                }
            }
            let interaction = t.interaction();
            t.shader
                .record(cmd, &t.renderer.gbuffer, camera, &look, interaction)?;
            first.get_or_insert(k);
        }
        let Some(f) = first else {
            return Ok(None);
        };
        fn out(l: &Layer) -> Result<&fiblet_gpu::image::Image, GpuError> {
            let t = l
                .target
                .as_ref()
                .ok_or_else(|| GpuError::Parameter("a shown layer has no target".into()))?;
            Ok(t.shader.output(&l.look.shade_options()))
        }
        for l in self.layers.iter().skip(f + 1).filter(|l| l.visible) {
            let (acc, src) = (&self.layers[f], l);
            let (Some(at), Some(st)) = (acc.target.as_ref(), src.target.as_ref()) else {
                continue;
            };
            self.compositor.record(
                cmd,
                out(acc)?,
                at.shader.depth(),
                out(src)?,
                st.shader.depth(),
                camera.width,
                camera.height,
            );
        }
        out(&self.layers[f]).map(Some)
    }

    /// Draws every visible layer offscreen at `camera`'s size and composites on the host:
    /// RGBA8 rows top to bottom (a screenshot larger than the window).
    pub fn picture(&self, camera: &Camera, background: [f32; 3]) -> Result<Vec<u8>, GpuError> {
        let (w, h) = (camera.width, camera.height);
        let n = w as usize * h as usize;
        let bg = background.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8);
        let mut rgba: Vec<u8> = (0..n).flat_map(|_| [bg[0], bg[1], bg[2], 255]).collect();
        let mut depth = vec![1.0f32; n];
        for l in self.layers.iter().filter(|l| l.visible) {
            let interaction = l.copy_interaction(&self.ctx, &self.cuts)?;
            let mut t = Target::new(&self.ctx, &l.scene, w, h, self.backend, interaction)?;
            match (self.backend, t.compute.as_mut()) {
                (Backend::Compute, Some(c)) => {
                    c.render_camera(&l.scene, &t.renderer.gbuffer, camera, self.culling)?;
                }
                (Backend::Raster(kind), _) => {
                    draw_mesh(&mut t.renderer, &l.scene, camera, kind, self.culling)?;
                }
                (Backend::Compute, None) => {
                    return Err(GpuError::Parameter(
                        "compute target without rasterizer".into(),
                    ))
                }
            }
            let look = l.look.shade_options();
            let pixels = t
                .shader
                .shade(&t.renderer.gbuffer, camera, &look, t.interaction())?;
            let d = t.renderer.gbuffer.read_depth()?;
            for i in 0..n {
                if d[i] < depth[i] {
                    depth[i] = d[i];
                    rgba[i * 4..i * 4 + 4].copy_from_slice(&pixels[i * 4..i * 4 + 4]);
                }
            }
        }
        Ok(rgba)
    }

    /// The fiber under pixel (`x`, `y`) of the last window frame, nearest over the layers:
    /// (layer, pick).
    pub fn pick(&self, camera: &Camera, x: u32, y: u32) -> Result<Option<(usize, Pick)>, GpuError> {
        let mut best: Option<(usize, Pick, f32)> = None;
        for (k, l) in self.layers.iter().enumerate().filter(|(_, l)| l.visible) {
            let Some(t) = &l.target else { continue };
            if (t.width, t.height) != (camera.width, camera.height) {
                continue;
            }
            let ids = t.renderer.gbuffer.read_fiber_ids()?;
            let depth = t.renderer.gbuffer.read_depth()?;
            if let Some(p) =
                fiblet_gpu::pick::pick(camera, &ids, &depth, x, y, &l.host.points, &l.host.offsets)
            {
                let d = depth[(y * camera.width + x) as usize];
                if best.as_ref().is_none_or(|b| d < b.2) {
                    best = Some((k, p, d));
                }
            }
        }
        Ok(best.map(|(k, p, _)| (k, p)))
    }
}

fn draw_mesh(
    renderer: &mut Renderer,
    scene: &FibletScene,
    camera: &Camera,
    kind: PipelineKind,
    culling: Culling,
) -> Result<FrameStats, GpuError> {
    renderer.draw_fiblets(
        scene,
        camera,
        kind,
        MeshOptions {
            culling,
            prefix_width: 0,
        },
        None,
    )
}
