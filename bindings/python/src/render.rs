//! `fiblets.render`: the glue to `fiblet-gpu`, kept in this one file so that it follows that
//! crate's API alone. It drives the library the way `fiblet render` does
//! (`crates/fiblet-viewer/src/cmd_render.rs`): a headless `Context`, a `Renderer` for the
//! G-buffer, a `LinesScene` (float32 line strips) or a `FibletScene` (a `.fiblet` uploaded as
//! stored, other inputs compressed on the fly), the orbit `Camera`, then `Shader::shade`
//! (`ShadeOptions` from the options of `fiblet render --shading`) and the fiber-id buffer. The GIL is
//! released for the whole render.

use std::path::PathBuf;

use fiblet_format::fiblet_file::FibletFile;
use fiblet_gpu::camera::Camera;
use fiblet_gpu::raster::{Culling, MeshOptions, PipelineKind, Renderer};
use fiblet_gpu::scene::{FibletScene, LinesScene};
use fiblet_gpu::shade::{ColourBy, ShadeOptions, Shader};
use fiblet_gpu::{Context, ContextDesc, GpuError};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::points_slice;
use crate::errors::{format_error, value_error};

/// The options of `fiblet render`, by the same names.
struct Options {
    width: u32,
    height: u32,
    azimuth: f32,
    elevation: f32,
    zoom: f32,
    look: ShadeOptions,
    pipeline: Pipe,
    culling: Cull,
    lod: bool,
    device: Option<String>,
}

#[derive(Clone, Copy, PartialEq)]
enum Pipe {
    Raster(PipelineKind),
    Compute,
}

#[derive(Clone, Copy)]
enum Cull {
    None,
    Frustum,
    TwoPass,
    Paper,
}

impl Cull {
    fn raster(self) -> Culling {
        match self {
            Cull::None => Culling::None,
            Cull::Frustum => Culling::Frustum,
            Cull::TwoPass => Culling::TwoPass,
            Cull::Paper => Culling::Paper,
        }
    }
    fn compute(self) -> fiblet_gpu::compute::Culling {
        match self {
            Cull::None => fiblet_gpu::compute::Culling::None,
            Cull::Frustum => fiblet_gpu::compute::Culling::Frustum,
            Cull::TwoPass => fiblet_gpu::compute::Culling::TwoPass,
            Cull::Paper => fiblet_gpu::compute::Culling::Paper,
        }
    }
}

fn gpu_error(e: GpuError) -> PyErr {
    match e {
        GpuError::Scene(_) => value_error(e.to_string()),
        other => PyRuntimeError::new_err(format!("render: {other}")),
    }
}

/// What is drawn: points or a stored `.fiblet`.
enum Input<'a> {
    Polylines(&'a [[f32; 3]], &'a [u64]),
    Fiblet(PathBuf),
}

/// An RGBA image (H, W, 4) uint8, the fiber ids (H, W) uint32 (0 background, else fiber index
/// + 1; rows top to bottom) and the camera (`view`, `projection`: 4×4 float32, RAS+ mm → Vulkan
/// clip, applied to column vectors).
#[pyfunction]
#[pyo3(signature = (points=None, offsets=None, fiblet_path=None, width=1920, height=1080,
    azimuth=0.0, elevation=0.0, zoom=1.0, shading="orientation", pipeline="mesh",
    culling="frustum", lod=false, device=None, lighting=false, ssao=false, fxaa=false,
    depth_cue=false, background=[0.0, 0.0, 0.0]))]
#[allow(clippy::too_many_arguments)]
pub fn render<'py>(
    py: Python<'py>,
    points: Option<PyReadonlyArray2<'py, f32>>,
    offsets: Option<PyReadonlyArray1<'py, u64>>,
    fiblet_path: Option<PathBuf>,
    width: u32,
    height: u32,
    azimuth: f32,
    elevation: f32,
    zoom: f32,
    shading: &str,
    pipeline: &str,
    culling: &str,
    lod: bool,
    device: Option<String>,
    lighting: bool,
    ssao: bool,
    fxaa: bool,
    depth_cue: bool,
    background: [f32; 3],
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    if width == 0 || height == 0 || width > 16384 || height > 16384 {
        return Err(value_error(format!(
            "size {width}x{height}: each side from 1 to 16384"
        )));
    }
    let opts = Options {
        width,
        height,
        azimuth,
        elevation,
        zoom,
        look: look(shading, lighting, ssao, fxaa, depth_cue, background)?,
        pipeline: match pipeline {
            "compute" => Pipe::Compute,
            o => Pipe::Raster(PipelineKind::parse(o).ok_or_else(|| {
                value_error(format!(
                    "pipeline {o:?}: mesh, mesh-serial, lines or compute"
                ))
            })?),
        },
        culling: match culling {
            "none" => Cull::None,
            "frustum" => Cull::Frustum,
            "two-pass" => Cull::TwoPass,
            "paper" => Cull::Paper,
            o => {
                return Err(value_error(format!(
                    "culling {o:?}: none, frustum, two-pass or paper"
                )))
            }
        },
        lod,
        device,
    };
    let input = match (&points, &offsets, fiblet_path) {
        (_, _, Some(p)) => Input::Fiblet(p),
        (Some(p), Some(o), None) => {
            let o = o
                .as_slice()
                .map_err(|_| value_error("offsets must be a contiguous uint64 array"))?;
            Input::Polylines(points_slice(p)?, o)
        }
        _ => {
            return Err(value_error(
                "render needs points and offsets, or a .fiblet path",
            ))
        }
    };
    let (rgba, ids, camera) = py.allow_threads(|| draw(input, &opts))?;
    let h = height as usize;
    let w = width as usize;
    let rgba = PyArray1::from_vec(py, rgba).reshape([h, w, 4])?.into_any();
    let ids = PyArray1::from_vec(py, ids).reshape([h, w])?.into_any();
    let cam = PyDict::new(py);
    cam.set_item("width", camera.width)?;
    cam.set_item("height", camera.height)?;
    // column-major 4×4 → numpy row-major (M[r, c])
    let m = |cols: [f32; 16]| -> PyResult<Bound<'py, PyAny>> {
        let rows: Vec<f32> = (0..16).map(|i| cols[(i % 4) * 4 + i / 4]).collect();
        Ok(PyArray1::from_vec(py, rows).reshape([4, 4])?.into_any())
    };
    cam.set_item("view", m(camera.view.to_cols_array())?)?;
    cam.set_item("projection", m(camera.projection.to_cols_array())?)?;
    Ok((rgba, ids, cam))
}

/// The shading of `fiblet render --shading` (`crates/fiblet-viewer/src/look.rs`) without the
/// modes that need per-fiber colours (endpoints, colormap).
fn look(
    shading: &str,
    lighting: bool,
    ssao: bool,
    fxaa: bool,
    depth_cue: bool,
    background: [f32; 3],
) -> PyResult<ShadeOptions> {
    let (colour, lit) = match shading {
        "illuminated" => (ColourBy::Orientation, true),
        "orientation" => (ColourBy::Orientation, false),
        "fiber" => (ColourBy::Fiber, false),
        "solid" => (ColourBy::Solid, false),
        o => {
            return Err(value_error(format!(
                "shading {o:?}: illuminated, orientation, fiber or solid"
            )))
        }
    };
    if background.iter().any(|c| !(0.0..=1.0).contains(c)) {
        return Err(value_error(format!(
            "background {background:?}: components in [0, 1]"
        )));
    }
    Ok(ShadeOptions {
        colour,
        lighting: lit || lighting,
        ssao,
        fxaa,
        depth_cue,
        background,
        ..ShadeOptions::default()
    })
}

fn bounds(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            if p[k].is_finite() {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    if lo[0] > hi[0] {
        return ([-1.0; 3], [1.0; 3]);
    }
    (lo, hi)
}

fn draw(input: Input<'_>, o: &Options) -> PyResult<(Vec<u8>, Vec<u32>, Camera)> {
    let ctx = Context::new(&ContextDesc {
        device_name: o.device.clone(),
        validation: None,
    })
    .map_err(gpu_error)?;
    let mut renderer = Renderer::new(&ctx, o.width, o.height).map_err(gpu_error)?;
    renderer.set_far_lod(o.lod);
    let orbit = |(lo, hi): ([f32; 3], [f32; 3])| {
        Camera::orbit(lo, hi, o.width, o.height, o.azimuth, o.elevation, o.zoom)
    };
    let lines = o.pipeline == Pipe::Raster(PipelineKind::Lines);
    // a .fiblet stays compressed unless the lines pipeline needs float32 points
    let (encoded, frame, decoded) = match input {
        Input::Fiblet(path) => {
            let file = FibletFile::open(&path).map_err(format_error)?;
            let frame = fiblet_codec::anchor_bounds_mm(&file.header, &file.blocks());
            if lines {
                let t = file.to_tractogram().map_err(format_error)?;
                (None, frame, Some((t.points, t.offsets)))
            } else {
                let enc = fiblet_codec::Encoded {
                    header: file.header.clone(),
                    blocks: file.blocks(),
                    fibers: file.fibers(),
                    report: Default::default(),
                };
                (Some(enc), None, None)
            }
        }
        Input::Polylines(points, offsets) => {
            if lines {
                (None, None, Some((points.to_vec(), offsets.to_vec())))
            } else {
                let params = fiblet_codec::EncodeParams {
                    irregular: fiblet_codec::Irregular::Encode,
                    ..Default::default()
                };
                let enc = fiblet_codec::encode(points, offsets, &params).map_err(|e| {
                    value_error(format!("compressing the tractogram into fiblets: {e}"))
                })?;
                (Some(enc), Some(bounds(points)), None)
            }
        }
    };
    let camera = match (encoded, decoded) {
        (_, Some((points, offsets))) => {
            let camera = orbit(frame.unwrap_or_else(|| bounds(&points)));
            let scene =
                LinesScene::new(&ctx, &points, &offsets, renderer.bytes()).map_err(gpu_error)?;
            renderer.draw_lines(&scene, &camera).map_err(gpu_error)?;
            camera
        }
        (Some(enc), None) => {
            let scene = FibletScene::new(
                &ctx,
                &enc.header,
                &enc.blocks,
                &enc.fibers,
                renderer.bytes(),
            )
            .map_err(gpu_error)?;
            let camera = orbit(frame.unwrap_or(scene.bounds));
            match o.pipeline {
                Pipe::Raster(kind) => {
                    let options = MeshOptions {
                        culling: o.culling.raster(),
                        prefix_width: 0,
                    };
                    renderer
                        .draw_fiblets(&scene, &camera, kind, options, None)
                        .map_err(gpu_error)?;
                }
                Pipe::Compute => {
                    let mut compute = fiblet_gpu::compute::ComputeRasterizer::new(
                        &ctx,
                        &scene,
                        &renderer.gbuffer,
                    )
                    .map_err(gpu_error)?;
                    compute.set_far_lod(o.lod);
                    compute
                        .render_camera(&scene, &renderer.gbuffer, &camera, o.culling.compute())
                        .map_err(gpu_error)?;
                }
            }
            camera
        }
        (None, None) => return Err(value_error("nothing to render")),
    };
    let shader = Shader::new(&ctx, o.width, o.height).map_err(gpu_error)?;
    let rgba = shader
        .shade(&renderer.gbuffer, &camera, &o.look, None)
        .map_err(gpu_error)?;
    let ids = renderer.gbuffer.read_fiber_ids().map_err(gpu_error)?;
    Ok((rgba, ids, camera))
}
