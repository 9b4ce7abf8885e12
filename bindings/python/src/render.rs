//! `fiblets.render`: the glue to `fiblet-gpu`, kept in this one file so that it follows that
//! crate's API alone. It drives the library the way `fiblet render` does
//! (`crates/fiblet-cli/src/cmd_render.rs`): a headless `Context`, a `Renderer` for the
//! G-buffer, a `LinesScene` (float32 line strips) or a `FibletScene` (a `.fiblet` uploaded as
//! stored, other inputs compressed on the fly), the orbit `Camera`, then `Shader::shade`
//! (`ShadeOptions` from the options of `fiblet render --shading`) and the fiber-id buffer, with
//! the same cuts, criteria, per-fiber colours and selection (fiblet-gpu's `interact`,
//! `criteria`, `colormap`). The GIL is released for the whole render.

use std::path::PathBuf;

use fiblet_format::fiblet_file::FibletFile;
use fiblet_gpu::backend::Backend;
use fiblet_gpu::camera::Camera;
use fiblet_gpu::colormap::{ColorMap, ColorScale};
use fiblet_gpu::criteria::{self, Criteria};
use fiblet_gpu::interact::{self, Cut, CutShape, Interaction, FIBER_SELECTED};
use fiblet_gpu::raster::{Culling, MeshOptions, PipelineKind, Renderer};
use fiblet_gpu::scene::{FibletScene, LinesScene};
use fiblet_gpu::shade::{ColourBy, ShadeOptions, Shader};
use fiblet_gpu::surface::{SurfaceSdf, TriMesh, DEFAULT_SDF_NODES};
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
    /// `None`: the fastest on the device ([`Backend::fastest_for`]).
    pipeline: Option<Backend>,
    culling: Culling,
    lod: bool,
    device: Option<String>,
    what: Select,
}

/// Cuts, criteria, colours and selection, as `fiblet render`'s options.
#[derive(Default)]
struct Select {
    cuts: Vec<Cut>,
    min_length: Option<f32>,
    max_length: Option<f32>,
    near: Vec<([f32; 3], f32)>,
    /// One flag per streamline: false hides it (the Python side's own criteria).
    keep: Option<Vec<bool>>,
    /// `endpoints`, or a colour map of one value per streamline.
    colours: Colours,
    selected: Option<Vec<u32>>,
}

#[derive(Default)]
enum Colours {
    #[default]
    None,
    Endpoints,
    Map(ColorScale, Vec<f32>),
}

impl Select {
    fn is_empty(&self) -> bool {
        self.cuts.is_empty()
            && self.min_length.is_none()
            && self.max_length.is_none()
            && self.near.is_empty()
            && self.keep.is_none()
            && matches!(self.colours, Colours::None)
            && self.selected.is_none()
    }

    /// The state word of every fiber of `points`/`offsets`.
    fn states(&self, points: &[[f32; 3]], offsets: &[u64]) -> PyResult<Vec<u32>> {
        let n = offsets.len().saturating_sub(1);
        let crit = Criteria {
            min_length: self.min_length,
            max_length: self.max_length,
            near: self.near.clone(),
            ..Default::default()
        };
        let mut keep = crit.keep(points, offsets);
        if let Some(k) = &self.keep {
            if k.len() != n {
                return Err(value_error(format!(
                    "keep has {} flags for {n} streamlines",
                    k.len()
                )));
            }
            keep.iter_mut().zip(k).for_each(|(a, b)| *a &= *b);
        }
        let mut states = criteria::hidden_states(&keep);
        let rgb = match &self.colours {
            Colours::None => None,
            Colours::Endpoints => Some(criteria::endpoint_colours(points, offsets)),
            Colours::Map(scale, values) => {
                if values.len() != n {
                    return Err(value_error(format!(
                        "color_by has {} values for {n} streamlines",
                        values.len()
                    )));
                }
                Some(scale.colours(values))
            }
        };
        if let Some(rgb) = rgb {
            for (s, c) in states.iter_mut().zip(rgb) {
                *s |= (u32::from(c[0]) << 8) | (u32::from(c[1]) << 16) | (u32::from(c[2]) << 24);
            }
        }
        for &i in self.selected.iter().flatten() {
            let s = states
                .get_mut(i as usize)
                .ok_or_else(|| value_error(format!("select: streamline {i} of {n}")))?;
            *s |= FIBER_SELECTED;
        }
        Ok(states)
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
    azimuth=0.0, elevation=0.0, zoom=1.0, shading="orientation", pipeline="auto",
    culling="frustum", lod=false, device=None, lighting=false, ssao=false, fxaa=false,
    depth_cue=false, background=[0.0, 0.0, 0.0], clip=vec![], slab=vec![], cut_box=vec![],
    cut_mesh=vec![], min_length=None, max_length=None, near=vec![], keep=None, color_values=None,
    colormap="viridis", color_range=None, threshold=None, reverse=false, select=None,
    highlight=false))]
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
    clip: Vec<String>,
    slab: Vec<String>,
    cut_box: Vec<String>,
    cut_mesh: Vec<String>,
    min_length: Option<f32>,
    max_length: Option<f32>,
    near: Vec<[f32; 4]>,
    keep: Option<Vec<bool>>,
    color_values: Option<PyReadonlyArray1<'py, f32>>,
    colormap: &str,
    color_range: Option<[f32; 2]>,
    threshold: Option<f32>,
    reverse: bool,
    select: Option<Vec<u32>>,
    highlight: bool,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let mut cuts = Vec::new();
    for s in &clip {
        cuts.push(interact::parse_clip(s).map_err(value_error)?);
    }
    for s in &slab {
        cuts.push(interact::parse_slab(s).map_err(value_error)?);
    }
    for s in &cut_box {
        cuts.push(interact::parse_box(s).map_err(value_error)?);
    }
    for s in &cut_mesh {
        let (file, remove) = interact::split_side(s);
        let m = fiblet_format::surface::read_surface(std::path::Path::new(file))
            .map_err(format_error)?;
        let mesh = TriMesh {
            vertices: m.vertices,
            triangles: m.triangles,
        };
        let sdf = SurfaceSdf::build(&mesh, DEFAULT_SDF_NODES)
            .map_err(|e| value_error(format!("{file}: {e}")))?;
        cuts.push(Cut::new(CutShape::Mesh(std::sync::Arc::new(sdf)), remove));
    }
    if cuts.len() > interact::MAX_CUTS {
        return Err(value_error(format!(
            "{} cuts: at most {} at once",
            cuts.len(),
            interact::MAX_CUTS
        )));
    }
    let colours = match (shading, color_values) {
        ("endpoints", _) => Colours::Endpoints,
        ("colormap", Some(v)) => {
            let map = ColorMap::parse(colormap).ok_or_else(|| {
                value_error(format!("colormap {colormap:?}: {}", ColorMap::NAMES))
            })?;
            let scale = ColorScale {
                map,
                range: color_range.map(|r| (r[0], r[1])),
                threshold,
                reversed: reverse,
            };
            Colours::Map(
                scale,
                v.as_slice()
                    .map_err(|_| value_error("color_by must be contiguous"))?
                    .to_vec(),
            )
        }
        ("colormap", None) => return Err(value_error("shading colormap needs color_by")),
        _ => Colours::None,
    };
    let what = Select {
        cuts,
        min_length,
        max_length,
        near: near.iter().map(|v| ([v[0], v[1], v[2]], v[3])).collect(),
        keep,
        colours,
        selected: select,
    };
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
        look: ShadeOptions {
            highlight,
            ..look(shading, lighting, ssao, fxaa, depth_cue, background)?
        },
        pipeline: match pipeline {
            "auto" => None,
            o => Some(Backend::parse(o).ok_or_else(|| {
                value_error(format!(
                    "pipeline {o:?}: auto, compute, mesh, mesh-serial or lines"
                ))
            })?),
        },
        culling: Culling::parse(culling).ok_or_else(|| {
            value_error(format!(
                "culling {culling:?}: none, frustum, two-pass or paper"
            ))
        })?,
        lod,
        device,
        what,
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

/// The shading of `fiblet render --shading` (`crates/fiblet-cli/src/look.rs`).
fn look(
    shading: &str,
    lighting: bool,
    ssao: bool,
    fxaa: bool,
    depth_cue: bool,
    background: [f32; 3],
) -> PyResult<ShadeOptions> {
    let (colour, lit) = match shading {
        "endpoints" | "colormap" => (ColourBy::PerFiber, false),
        "illuminated" => (ColourBy::Orientation, true),
        "orientation" => (ColourBy::Orientation, false),
        "fiber" => (ColourBy::Fiber, false),
        "solid" => (ColourBy::Solid, false),
        o => {
            return Err(value_error(format!(
                "shading {o:?}: illuminated, orientation, endpoints, fiber, solid or colormap"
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

use fiblet_gpu::camera::bounds;

fn draw(input: Input<'_>, o: &Options) -> PyResult<(Vec<u8>, Vec<u32>, Camera)> {
    let ctx = Context::new(&ContextDesc {
        device_name: o.device.clone(),
        validation: None,
        ..Default::default()
    })
    .map_err(gpu_error)?;
    let mut renderer = Renderer::new(&ctx, o.width, o.height).map_err(gpu_error)?;
    renderer.set_far_lod(o.lod);
    let orbit = |(lo, hi): ([f32; 3], [f32; 3])| {
        Camera::orbit(lo, hi, o.width, o.height, o.azimuth, o.elevation, o.zoom)
    };
    let pipeline = o
        .pipeline
        .unwrap_or_else(|| Backend::fastest_for(&ctx.info));
    let lines = pipeline == Backend::Raster(PipelineKind::Lines);
    if lines && !o.what.is_empty() {
        return Err(value_error(
            "cuts, criteria, per-fiber colours and selections need the mesh or compute pipeline",
        ));
    }
    // The host's points for criteria and colours: the input's, or the .fiblet decoded.
    let states = if o.what.is_empty() {
        None
    } else {
        match &input {
            Input::Polylines(points, offsets) => Some(o.what.states(points, offsets)?),
            Input::Fiblet(path) => {
                let t = FibletFile::open(path)
                    .and_then(|f| f.to_tractogram())
                    .map_err(format_error)?;
                Some(o.what.states(&t.points, &t.offsets)?)
            }
        }
    };
    let mut interaction = None;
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
            let mut made =
                Interaction::new(&ctx, scene.fiber_count, scene.box_).map_err(gpu_error)?;
            made.set_cuts(&o.what.cuts).map_err(gpu_error)?;
            if let Some(s) = &states {
                if s.len() as u64 != scene.fiber_count {
                    return Err(value_error(format!(
                        "{} streamlines but the stream holds {} fibers",
                        s.len(),
                        scene.fiber_count
                    )));
                }
                made.set_states(s).map_err(gpu_error)?;
            }
            match pipeline {
                Backend::Raster(kind) => {
                    let options = MeshOptions {
                        culling: o.culling,
                        prefix_width: 0,
                    };
                    renderer.set_interaction(Some(made));
                    renderer
                        .draw_fiblets(&scene, &camera, kind, options, None)
                        .map_err(gpu_error)?;
                    interaction = renderer.take_interaction();
                }
                Backend::Compute => {
                    let mut compute = fiblet_gpu::compute::ComputeRasterizer::new(
                        &ctx,
                        &scene,
                        &renderer.gbuffer,
                    )
                    .map_err(gpu_error)?;
                    compute.set_far_lod(o.lod);
                    *compute.interaction_mut() = made;
                    compute
                        .render_camera(&scene, &renderer.gbuffer, &camera, o.culling)
                        .map_err(gpu_error)?;
                    interaction = Some(compute.into_interaction());
                }
            }
            camera
        }
        (None, None) => return Err(value_error("nothing to render")),
    };
    let shader = Shader::new(&ctx, o.width, o.height).map_err(gpu_error)?;
    let rgba = shader
        .shade(&renderer.gbuffer, &camera, &o.look, interaction.as_ref())
        .map_err(gpu_error)?;
    let ids = renderer.gbuffer.read_fiber_ids().map_err(gpu_error)?;
    Ok((rgba, ids, camera))
}
