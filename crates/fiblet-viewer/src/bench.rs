//! The window's frame, offscreen, against `fiblet bench render`'s frame, in one run on one
//! device: a benchmark, not a test (`fiblet bench view`).
//!
//! Each frame of the paper's orbit is drawn twice: once as the viewer draws a window frame
//! (the compute rasterizer, shading, the blit into a BGRA8 image as a swapchain image would
//! be, and the egui panels and overlay painted over it), once as `bench render` does (the
//! compute rasterizer alone, its own G-buffer and culling state). Both between GPU
//! timestamps, medians over the frames after the first.

use std::path::Path;

use fiblet_format::fiblet_file::FibletFile;
use fiblet_gpu::backend::Backend;
use fiblet_gpu::camera::Camera;
use fiblet_gpu::compute::ComputeRasterizer;
use fiblet_gpu::gbuffer::GBuffer;
use fiblet_gpu::image::{Image, ImageDesc};
use fiblet_gpu::overlay::Overlay;
use fiblet_gpu::present::{self, Target};
use fiblet_gpu::raster::Culling;
use fiblet_gpu::timestamps::Timestamps;
use fiblet_gpu::vk;
use fiblet_gpu::{command, Context, ContextDesc, GpuError};

use crate::camera::OrbitCamera;
use crate::loading::{Fiblets, Loaded};
use crate::scene::View;
use crate::ui::UiState;
use crate::{ViewError, ViewOptions};

/// How to run the benchmark.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub frames: u32,
    pub step_deg: f32,
    pub size: (u32, u32),
    pub elevation: f32,
    pub culling: Culling,
    pub device: Option<String>,
}

/// GPU milliseconds of every frame, both ways.
#[derive(Clone, Debug)]
pub struct BenchResult {
    pub device: String,
    pub segments: u64,
    /// The viewer's window frame (raster, shading, blit, egui).
    pub viewer_ms: Vec<f64>,
    /// `bench render`'s frame (raster only).
    pub render_ms: Vec<f64>,
}

/// Median over the frames after the first (the first draws everything under two-pass culling).
pub fn median_after_first(v: &[f64]) -> f64 {
    let mut rest: Vec<f64> = v.iter().skip(1).copied().collect();
    if rest.is_empty() {
        return f64::NAN;
    }
    rest.sort_by(f64::total_cmp);
    rest[rest.len() / 2]
}

fn timed(
    ctx: &std::sync::Arc<Context>,
    ts: &Timestamps,
    record: impl FnOnce(vk::CommandBuffer) -> Result<(), GpuError>,
) -> Result<f64, GpuError> {
    command::submit(ctx, |cmd| {
        ts.reset(cmd);
        ts.write(cmd, vk::PipelineStageFlags2::TOP_OF_PIPE, 0);
        record(cmd)?;
        ts.write(cmd, vk::PipelineStageFlags2::BOTTOM_OF_PIPE, 1);
        Ok(())
    })?;
    let t = ts.read_ns()?;
    Ok((t[1] - t[0]).max(0.0) / 1e6)
}

/// Runs the orbit over the `.fiblet` at `path`.
pub fn run(path: &Path, o: &BenchOptions) -> Result<BenchResult, ViewError> {
    let ctx = Context::new(&ContextDesc {
        device_name: o.device.clone(),
        validation: None,
        ..Default::default()
    })?;
    let file = FibletFile::open(path).map_err(|e| ViewError::Input(e.to_string()))?;
    let (w, h) = o.size;
    let mut view = View::new(&ctx, Backend::Compute, o.culling)?;
    view.add(Loaded {
        name: path.display().to_string(),
        path: Some(path.to_path_buf()),
        // the points stay compressed: nothing here needs them on the host
        host: fiblet_format::Tractogram::new(),
        fiblets: Fiblets::File(Box::new(file)),
        seconds: 0.0,
    })?;
    let format = vk::Format::B8G8R8A8_UNORM;
    let image = Image::new(
        &ctx,
        &ImageDesc {
            name: "offscreen window",
            format,
            width: w,
            height: h,
            usage: vk::ImageUsageFlags::COLOR_ATTACHMENT
                | vk::ImageUsageFlags::TRANSFER_DST
                | vk::ImageUsageFlags::TRANSFER_SRC,
        },
    )?;
    let target = Target {
        image: image.raw,
        view: image.view,
        format,
        extent: vk::Extent2D {
            width: w,
            height: h,
        },
    };
    let mut overlay = Overlay::new(&ctx, format, 1)?;
    let egui_ctx = egui::Context::default();
    let mut ui = UiState::new(&ViewOptions::default());
    ui.device = ctx.info.name.clone();
    let ts = Timestamps::new(&ctx, 2)?;

    let scene = view.layers[0].scene();
    let baseline_gbuffer = GBuffer::new(&ctx, w, h)?;
    let mut baseline = ComputeRasterizer::new(&ctx, scene, &baseline_gbuffer)?;
    let (lo, hi) = scene.bounds;
    let segments = scene.segment_count;

    let mut viewer_ms = Vec::new();
    let mut render_ms = Vec::new();
    for k in 0..o.frames {
        let az = o.step_deg * k as f32;
        let mut orbit = OrbitCamera::orbit(lo, hi, az, o.elevation, 1.0);
        let camera: Camera = orbit.camera(w, h);
        // the panels and overlay, as the window builds them
        let raw = egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(
                egui::Pos2::ZERO,
                egui::vec2(w as f32, h as f32),
            )),
            ..Default::default()
        };
        let totals = view.totals();
        let vram = view.device_bytes();
        let mut actions = Vec::new();
        let mut output = egui_ctx.run_ui(raw, |root| {
            ui.show(
                root,
                &mut view,
                Some(&mut orbit),
                totals,
                vram,
                &mut actions,
            );
        });
        let textures =
            crate::overlay_textures::Textures(std::mem::take(&mut output.textures_delta));
        let primitives = egui_ctx.tessellate(output.shapes, output.pixels_per_point);
        overlay.update_textures(&textures.0)?;
        view.prepare(&camera)?;
        let ppp = output.pixels_per_point;
        let ms = timed(&ctx, &ts, |cmd| {
            let picture = view.record(cmd, &camera)?;
            present::record_frame(
                &ctx,
                cmd,
                &target,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                |cmd, t| {
                    if let Some(img) = picture {
                        present::blit_to(&ctx, cmd, img.raw, vk::ImageLayout::GENERAL, w, h, t);
                    }
                    Ok(())
                },
                |cmd, t| overlay.record(cmd, t.extent, ppp, &primitives),
            )
        })?;
        view.collect_stats()?;
        viewer_ms.push(ms);
        overlay.free_textures(&textures.0)?;
        let frame =
            baseline.render_camera(scene_of(&view), &baseline_gbuffer, &camera, o.culling)?;
        render_ms.push(frame.gpu_ms);
    }
    ctx.check_validation()?;
    Ok(BenchResult {
        device: ctx.info.name.clone(),
        segments,
        viewer_ms,
        render_ms,
    })
}

fn scene_of(view: &View) -> &fiblet_gpu::scene::FibletScene {
    view.layers[0].scene()
}
