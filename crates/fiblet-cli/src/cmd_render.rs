//! `fiblet render`: draw a tractogram headless into a PNG, optionally with its fiber-id buffer
//! and camera so that anyone can check the image independently.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context as _;
use fiblet_gpu::backend::Backend;
use fiblet_gpu::camera::Camera;
use fiblet_gpu::raster::{Culling, FrameStats, MeshOptions, PipelineKind, Renderer};
use fiblet_gpu::scene::{FibletScene, LinesScene};
use fiblet_gpu::shade::{encode_png, Shader};
use fiblet_gpu::{Context, ContextDesc, GpuError};

use crate::cli_error::CliError;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Tractogram (tck, trk, vtk, trx, fiblet); none renders the built-in synthetic demo.
    pub input: Option<PathBuf>,
    /// Output PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "1920x1080")]
    pub size: String,
    /// Camera angle around the superior axis, degrees (0: seen from the left).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub azimuth: f32,
    /// Camera angle above the axial plane, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub elevation: f32,
    /// Magnification (1: the whole tractogram fits the view); above 0.
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    pub zoom: f32,
    #[command(flatten)]
    pub look: crate::look::LookArgs,
    #[command(flatten)]
    pub select: crate::look::SelectArgs,
    /// auto (the fastest on the device: compute where it has 64-bit buffer atomics, measured
    /// faster on the H100, H200 and lavapipe), compute (compute-shader rasterizer), mesh
    /// (task and mesh shaders decoding fiblets), mesh-serial (one thread per fiblet) or lines
    /// (float32 line strips).
    #[arg(long, default_value = "auto")]
    pub pipeline: String,
    /// none, frustum, two-pass (frustum, then occlusion against this frame's depth pyramid) or
    /// paper (frustum, then the paper's coverage buffer from the previous frame; not for lines;
    /// a single render has no previous frame, so it culls by frustum only).
    #[arg(long, default_value = "frustum")]
    pub culling: String,
    /// Far level of detail for the fiblet pipelines (mesh, mesh-serial, compute): on or off (a
    /// fiblet under 4 pixels is drawn as one segment; changes pixels by design).
    #[arg(long, default_value = "off", value_parser = on_off, action = clap::ArgAction::Set)]
    pub lod: bool,
    /// Also write the fiber-id buffer: little-endian u32 per pixel, rows top to bottom,
    /// 0 = background, else fiber index + 1.
    #[arg(long)]
    pub ids: Option<PathBuf>,
    /// Also write the camera as JSON (width, height, view, projection: 4×4 column-major,
    /// RAS+ mm → Vulkan clip).
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// Use the first Vulkan device whose name contains this.
    #[arg(long)]
    pub device: Option<String>,
    /// Overwrite existing outputs.
    #[arg(short, long)]
    pub force: bool,
}

pub fn parse_size(s: &str) -> Result<(u32, u32), CliError> {
    crate::args_check::image_size(s)
}

pub fn parse_pipeline(s: &str) -> Result<Backend, CliError> {
    Backend::parse(s).ok_or_else(|| {
        CliError::usage(format!(
            "--pipeline {s:?}: expected auto, compute, mesh, mesh-serial or lines"
        ))
    })
}

pub fn parse_culling(s: &str) -> Result<Culling, CliError> {
    Culling::parse(s).ok_or_else(|| {
        CliError::usage(format!(
            "--culling {:?}: expected none, frustum, two-pass or paper",
            s.trim()
        ))
    })
}

pub fn gpu_error(err: GpuError) -> CliError {
    match err {
        GpuError::Scene(_) => CliError::bad_input(err),
        other => CliError::environment(other),
    }
}

pub fn open_device(name: Option<&str>) -> Result<Arc<Context>, CliError> {
    Context::new(&ContextDesc {
        device_name: name.map(str::to_owned),
        validation: None,
        ..Default::default()
    })
    .map_err(CliError::environment)
}

/// Points (mm) and offsets of the input, or of the built-in demo.
pub fn load(input: Option<&Path>) -> Result<(Vec<[f32; 3]>, Vec<u64>), CliError> {
    match input {
        None => {
            let demo = fiblet_synth::default_demo();
            Ok((demo.points, demo.offsets))
        }
        Some(path) => {
            let t = fiblet_format::read(path)
                .with_context(|| format!("reading {}", path.display()))
                .map_err(CliError::bad_input)?;
            Ok((t.points, t.offsets))
        }
    }
}

/// The input as a pipeline needs it: float32 polylines, or fiblets read from a `.fiblet` file
/// (uploaded as stored).
pub enum Source {
    /// Points, offsets and, for a decoded `.fiblet`, the anchors' box that the fiblet pipelines
    /// frame the same file on (so that every pipeline shows one view of it).
    #[allow(clippy::type_complexity)]
    Polylines(Vec<[f32; 3]>, Vec<u64>, Option<([f32; 3], [f32; 3])>),
    Fiblets(Fiblets),
}

pub use fiblet_format::open::Fiblets;

/// Uploads the stream as it is; `reserved`: device bytes already taken.
pub fn upload(f: &Fiblets, ctx: &Arc<Context>, reserved: u64) -> Result<FibletScene, CliError> {
    FibletScene::new(ctx, f.header(), &f.blocks(), &f.fibers(), reserved).map_err(gpu_error)
}

/// Reads `input` (none: the built-in demo). A `.fiblet` file stays compressed unless
/// `polylines` asks for float32 points (the lines pipeline).
pub fn load_source(input: Option<&Path>, polylines: bool) -> Result<Source, CliError> {
    // a .fiblet.zst is the .fiblet it holds, never decoded and encoded again
    let is_fiblet =
        input.and_then(fiblet_format::Format::from_path) == Some(fiblet_format::Format::Fiblet);
    match input {
        Some(path) if is_fiblet => {
            let file = fiblet_format::fiblet_file::FibletFile::open(path)
                .with_context(|| format!("reading {}", path.display()))
                .map_err(CliError::bad_input)?;
            if polylines {
                let t = file
                    .to_tractogram()
                    .with_context(|| format!("decoding {}", path.display()))
                    .map_err(CliError::bad_input)?;
                let frame = fiblet_codec::anchor_bounds_mm(&file.header, &file.blocks());
                Ok(Source::Polylines(t.points, t.offsets, frame))
            } else {
                Ok(Source::Fiblets(Fiblets::File(Box::new(file))))
            }
        }
        _ => {
            let (points, offsets) = load(input)?;
            Ok(Source::Polylines(points, offsets, None))
        }
    }
}

impl Source {
    /// Fiblets (compressing polylines on the fly) and, when known, the points' bounding box.
    #[allow(clippy::type_complexity)]
    pub fn into_fiblets(self) -> Result<(Fiblets, Option<([f32; 3], [f32; 3])>), CliError> {
        match self {
            Source::Fiblets(f) => Ok((f, None)),
            Source::Polylines(points, offsets, frame) => {
                let b = frame.unwrap_or_else(|| bounds(&points));
                Ok((
                    Fiblets::Encoded(Box::new(compress(&points, &offsets)?)),
                    Some(b),
                ))
            }
        }
    }
}

/// Compresses on the fly, accepting irregular steps (rendered with their larger error).
pub fn compress(points: &[[f32; 3]], offsets: &[u64]) -> Result<fiblet_codec::Encoded, CliError> {
    let params = fiblet_codec::EncodeParams {
        irregular: fiblet_codec::Irregular::Encode,
        ..Default::default()
    };
    // a progress bar on a terminal: large inputs take a while
    let bar = crate::progress::points_bar(points.len() as u64, "encoding into fiblets");
    crate::progress::encode(points, offsets, &params, &bar)
        .context("compressing the tractogram into fiblets")
        .map_err(CliError::bad_input)
}

pub use fiblet_gpu::camera::bounds;

/// Writes `bytes` through the output helper (committed with the command's other outputs).
pub fn write_file(path: &Path, bytes: &[u8], force: bool) -> Result<(), CliError> {
    if path.exists() && !force {
        return Err(CliError::usage(format!(
            "{} exists; pass -f to overwrite",
            path.display()
        )));
    }
    crate::outputs::write_bytes(path, bytes)
}

/// Little-endian u32 per pixel.
pub fn ids_bytes(ids: &[u32]) -> Vec<u8> {
    ids.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// `on` / `off` flags (clap value parser).
pub fn on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" => Ok(true),
        "off" => Ok(false),
        other => Err(format!("{other:?}: expected on or off")),
    }
}

/// A frame drawn into a renderer's G-buffer, with what the options made of the tractogram.
pub struct Drawn {
    pub ctx: Arc<Context>,
    pub renderer: Renderer,
    pub camera: Camera,
    pub stats: FrameStats,
    /// The cuts and fiber states the frame used (mesh and compute pipelines), for shading.
    pub interaction: Option<fiblet_gpu::interact::Interaction>,
    /// The decoded tractogram, when an option needed it on the host.
    pub host: Option<fiblet_format::Tractogram>,
    pub pipeline: Backend,
    /// A per-point colour map was uploaded: its range and largest quantisation error.
    pub point_colours: Option<((f32, f32), f32)>,
    /// `--x-ray`: a frame of the selected fibers alone, in this renderer's G-buffer.
    pub selection: Option<Renderer>,
}

/// The states that hide every fiber but the selected ones.
fn selection_only(states: &[u32]) -> Vec<u32> {
    use fiblet_gpu::interact::{FIBER_HIDDEN, FIBER_SELECTED};
    states
        .iter()
        .map(|&s| {
            if s & FIBER_SELECTED != 0 {
                s & !FIBER_HIDDEN
            } else {
                s | FIBER_HIDDEN
            }
        })
        .collect()
}

/// Loads `args.input`, uploads it and draws one frame with the camera, cuts and criteria of
/// `args`. `need_host`: keep the decoded tractogram (picking).
pub fn draw(args: &Args, need_host: bool) -> Result<Drawn, CliError> {
    let (width, height) = parse_size(&args.size)?;
    let lod = args.lod;
    // usage errors before the device opens
    let named = (args.pipeline.trim() != "auto")
        .then(|| parse_pipeline(&args.pipeline))
        .transpose()?;
    let culling = parse_culling(&args.culling)?;
    crate::args_check::render_values(args)?;
    let cuts = args.select.cuts()?;
    let ctx = open_device(args.device.as_deref())?;
    let kind = named.unwrap_or_else(|| Backend::fastest_for(&ctx.info));
    let interacting = !args.select.is_empty() || args.look.needs_host();
    if interacting && kind == Backend::Raster(PipelineKind::Lines) {
        return Err(CliError::usage(
            "cuts, criteria, per-fiber colours and selections need the mesh or compute pipeline \
             (lines draws float32 strips as other viewers do)",
        ));
    }
    let host = if interacting || need_host {
        Some(crate::look::host_tractogram(args.input.as_deref())?)
    } else {
        None
    };
    let states = match &host {
        Some(t) if interacting => Some(crate::look::states(t, &args.select, Some(&args.look))?),
        _ => None,
    };
    let source = load_source(
        args.input.as_deref(),
        kind == Backend::Raster(PipelineKind::Lines),
    )?;
    let limit = ctx.info.max_image_dimension_2d;
    if width > limit || height > limit {
        return Err(CliError::usage(format!(
            "--size {width}x{height}: {} draws images of at most {limit} pixels a side",
            ctx.info.name
        )));
    }
    let mut renderer = Renderer::new(&ctx, width, height).map_err(gpu_error)?;
    renderer.set_far_lod(lod);
    let orbit = |(lo, hi): ([f32; 3], [f32; 3])| {
        Camera::orbit(
            lo,
            hi,
            width,
            height,
            args.azimuth,
            args.elevation,
            args.zoom,
        )
    };
    let mut interaction = None;
    let mut point_colours = None;
    let mut selection = None;
    let x_ray = args.look.x_ray && args.look.highlight && args.look.select.is_some();
    let (stats, camera): (FrameStats, Camera) = match (kind, source) {
        (Backend::Raster(PipelineKind::Lines), Source::Polylines(points, offsets, frame)) => {
            let camera = orbit(frame.unwrap_or_else(|| bounds(&points)));
            let scene =
                LinesScene::new(&ctx, &points, &offsets, renderer.bytes()).map_err(gpu_error)?;
            drop(points);
            (
                renderer.draw_lines(&scene, &camera).map_err(gpu_error)?,
                camera,
            )
        }
        (_, source) => {
            let (enc, box_) = source.into_fiblets()?;
            let scene = upload(&enc, &ctx, renderer.bytes())?;
            drop(enc);
            let camera = orbit(box_.unwrap_or(scene.bounds));
            let mut made =
                fiblet_gpu::interact::Interaction::new(&ctx, scene.fiber_count, scene.box_)
                    .map_err(gpu_error)?;
            let states = states.unwrap_or_else(|| vec![0; scene.fiber_count as usize]);
            crate::look::apply(&mut made, &cuts, &states)?;
            if let Some(t) = &host {
                if let Some((codes, lut, range, error)) = args.look.point_colours(t)? {
                    made.set_point_colours(&codes, &t.offsets, &lut)
                        .map_err(gpu_error)?;
                    point_colours = Some((range, error));
                }
            }
            let stats = match kind {
                Backend::Raster(raster) => {
                    let options = MeshOptions {
                        culling,
                        prefix_width: 0,
                    };
                    if x_ray {
                        let mut only = Renderer::new(&ctx, width, height).map_err(gpu_error)?;
                        let mut i = fiblet_gpu::interact::Interaction::new(
                            &ctx,
                            scene.fiber_count,
                            scene.box_,
                        )
                        .map_err(gpu_error)?;
                        crate::look::apply(&mut i, &cuts, &selection_only(made.states()))?;
                        only.set_interaction(Some(i));
                        let frustum = MeshOptions {
                            culling: Culling::Frustum,
                            prefix_width: 0,
                        };
                        only.draw_fiblets(&scene, &camera, raster, frustum, None)
                            .map_err(gpu_error)?;
                        selection = Some(only);
                    }
                    renderer.set_interaction(Some(made));
                    let stats = renderer
                        .draw_fiblets(&scene, &camera, raster, options, None)
                        .map_err(gpu_error)?;
                    interaction = renderer.take_interaction();
                    stats
                }
                Backend::Compute => {
                    let mut compute = fiblet_gpu::compute::ComputeRasterizer::new(
                        &ctx,
                        &scene,
                        &renderer.gbuffer,
                    )
                    .map_err(gpu_error)?;
                    compute.set_far_lod(lod);
                    if x_ray {
                        let only = Renderer::new(&ctx, width, height).map_err(gpu_error)?;
                        let all = made.states().to_vec();
                        made.set_states(&selection_only(&all)).map_err(gpu_error)?;
                        *compute.interaction_mut() = made;
                        compute
                            .render(
                                &scene,
                                &only.gbuffer,
                                &camera.view_proj(),
                                fiblet_gpu::compute::Culling::Frustum,
                            )
                            .map_err(gpu_error)?;
                        compute
                            .interaction_mut()
                            .set_states(&all)
                            .map_err(gpu_error)?;
                        selection = Some(only);
                    } else {
                        *compute.interaction_mut() = made;
                    }
                    // One frame has no previous one: paper culling culls by the frustum only,
                    // as in the mesh pipelines.
                    let stats = compute
                        .render_camera(&scene, &renderer.gbuffer, &camera, culling)
                        .map_err(gpu_error)?
                        .into();
                    interaction = Some(compute.into_interaction());
                    stats
                }
            };
            (stats, camera)
        }
    };
    Ok(Drawn {
        ctx,
        renderer,
        camera,
        stats,
        interaction,
        host,
        pipeline: kind,
        point_colours,
        selection,
    })
}

pub fn run(args: Args) -> Result<(), CliError> {
    crate::args_check::render_outputs(&args)?;
    let mut look = args.look.options()?;
    let d = draw(&args, false)?;
    if let Some(((lo, hi), error)) = d.point_colours {
        look.colour = fiblet_gpu::shade::ColourBy::PerPoint;
        eprintln!(
            "{}: one byte a point on the GPU over {lo}..{hi}, quantisation error at most {error:.3e}",
            args.look.color_by.as_deref().unwrap_or_default()
        );
    }
    let (width, height) = (d.camera.width, d.camera.height);
    let shader = Shader::new(&d.ctx, width, height).map_err(gpu_error)?;
    let rgba = shader
        .shade_with_selection(
            &d.renderer.gbuffer,
            &d.camera,
            &look,
            d.interaction.as_ref(),
            d.selection.as_ref().map(|r| &r.gbuffer),
        )
        .map_err(gpu_error)?;
    let png = encode_png(width, height, &rgba).map_err(gpu_error)?;
    write_file(&args.output, &png, args.force)?;
    if let Some(path) = &args.ids {
        let ids = d.renderer.gbuffer.read_fiber_ids().map_err(gpu_error)?;
        write_file(path, &ids_bytes(&ids), args.force)?;
    }
    if let Some(path) = &args.camera {
        write_file(path, d.camera.to_json().as_bytes(), args.force)?;
    }
    eprintln!(
        "{}: {}×{} on {} with {}, {:.2} ms GPU, {} segments drawn, {} fiblets removed by cuts and criteria",
        args.output.display(),
        width,
        height,
        d.ctx.info.name,
        d.pipeline.name(),
        d.stats.gpu_ms,
        d.stats.segments,
        d.stats.culled_cut
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)
    use super::*;

    /// A `.fiblet` input reaches the mesh pipelines as stored, and the lines pipeline decoded.
    #[test]
    fn fiblet_input_is_used_as_stored() {
        let points: Vec<[f32; 3]> = (0..130).map(|i| [i as f32 * 0.5, 0.0, 0.0]).collect();
        let offsets = vec![0u64, 70, 130];
        let enc = compress(&points, &offsets).unwrap();
        let dir = std::env::temp_dir().join(format!("fiblet-render-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.fiblet");
        fiblet_format::fiblet_file::write_fiblet(&path, &enc, Default::default(), &[], &[])
            .unwrap();
        match load_source(Some(&path), false).unwrap() {
            Source::Fiblets(read) => {
                assert!(matches!(read.blocks(), std::borrow::Cow::Borrowed(_)));
                assert_eq!(&read.blocks()[..], &enc.blocks[..]);
                assert_eq!(&read.fibers()[..], &enc.fibers[..]);
            }
            Source::Polylines(..) => panic!("a .fiblet file should stay compressed"),
        }
        match load_source(Some(&path), true).unwrap() {
            Source::Polylines(p, o, frame) => {
                assert_eq!(o, offsets);
                assert!((p[129][0] - 64.5).abs() < 0.05);
                assert_eq!(
                    frame,
                    fiblet_codec::anchor_bounds_mm(&enc.header, &enc.blocks)
                );
            }
            Source::Fiblets(_) => panic!("the lines pipeline needs points"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn parses_sizes_and_names() {
        assert_eq!(parse_size("640x480").unwrap(), (640, 480));
        assert!(parse_size("0x4").is_err());
        assert_eq!(parse_pipeline("compute").unwrap(), Backend::Compute);
        assert_eq!(parse_culling("two-pass").unwrap(), Culling::TwoPass);
        assert_eq!(parse_culling("paper").unwrap(), Culling::Paper);
        assert!(parse_culling("some").is_err());
        assert!(on_off("maybe").is_err());
    }
}
