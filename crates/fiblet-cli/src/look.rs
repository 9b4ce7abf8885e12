//! The options `render`, `pick` and `extract` share: shading, colour maps, cuts, criteria and
//! the selection, parsed into fiblet-gpu's types. All coordinates are RAS+ mm.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context as _;
use fiblet_format::Tractogram;
use fiblet_gpu::colormap::{ColorMap, ColorScale};
use fiblet_gpu::criteria::{self, Compare, Criteria};
use fiblet_gpu::interact::{self, Cut, CutShape, Interaction, FIBER_SELECTED};
use fiblet_gpu::shade::{ColourBy, ShadeOptions};
use fiblet_gpu::surface::{SurfaceSdf, TriMesh, DEFAULT_SDF_NODES};

use crate::cli_error::CliError;

/// Cuts and criteria: which points and fibers are drawn, picked and extracted.
#[derive(clap::Args, Debug, Default, Clone)]
pub struct SelectArgs {
    /// Keep only the points where the condition holds, e.g. `x>10`, `z<=-5` (repeatable).
    #[arg(long, allow_hyphen_values = true)]
    pub clip: Vec<String>,
    /// Keep only a slab AXIS,FROM,TO, e.g. `z,-5,5` (repeatable).
    #[arg(long, allow_hyphen_values = true)]
    pub slab: Vec<String>,
    /// Remove the inside of the box x0,y0,z0,x1,y1,z1 (`:outside` removes the outside instead).
    #[arg(long = "cut-box", allow_hyphen_values = true)]
    pub cut_box: Vec<String>,
    /// Remove the inside of a closed mesh FILE (.obj, .ply, .stl), or with `FILE:outside` keep
    /// only its inside.
    #[arg(long = "cut-mesh")]
    pub cut_mesh: Vec<String>,
    /// Keep fibers at least this long (mm).
    #[arg(long = "min-length")]
    pub min_length: Option<f32>,
    /// Keep fibers at most this long (mm).
    #[arg(long = "max-length")]
    pub max_length: Option<f32>,
    /// Keep fibers passing within R mm of X,Y,Z (repeatable: all must hold).
    #[arg(long, allow_hyphen_values = true)]
    pub near: Vec<String>,
    /// Keep fibers with a point inside the closed mesh FILE.
    #[arg(long)]
    pub through: Vec<PathBuf>,
    /// Keep fibers whose per-streamline property satisfies PROP>=V (also <=, >, <, ==).
    #[arg(long = "where", allow_hyphen_values = true)]
    pub where_: Vec<String>,
}

/// How `render` (and `pick`'s frame) looks.
#[derive(clap::Args, Debug, Clone)]
pub struct LookArgs {
    /// illuminated, orientation, endpoints, fiber, solid or colormap.
    #[arg(long, default_value = "orientation")]
    pub shading: String,
    /// Colour map of `--shading colormap`: viridis, magma, grey, coolwarm.
    #[arg(long, default_value = "viridis")]
    pub colormap: String,
    /// What the colour map shows: a per-streamline property, `length`, or `distance` (to the
    /// first `--near` point).
    #[arg(long = "color-by")]
    pub color_by: Option<String>,
    /// The closed mesh (.obj, .ply, .stl) `--color-by distance` measures each fiber's distance
    /// to (0 inside); without it, the first `--near` point.
    #[arg(long = "distance-to")]
    pub distance_to: Option<PathBuf>,
    /// Values mapped to the ends of the colour map, A,B (default: the data's range).
    #[arg(long, allow_hyphen_values = true)]
    pub range: Option<String>,
    /// Values under this are drawn grey.
    #[arg(long, allow_hyphen_values = true)]
    pub threshold: Option<f32>,
    /// Reverses the colour map.
    #[arg(long)]
    pub reverse: bool,
    /// Lights the lines (illuminated lines) whatever their colour.
    #[arg(long)]
    pub lighting: bool,
    /// Screen-space ambient occlusion.
    #[arg(long)]
    pub ssao: bool,
    /// Fast approximate anti-aliasing.
    #[arg(long)]
    pub fxaa: bool,
    /// Fades far fibers towards the background.
    #[arg(long = "depth-cue")]
    pub depth_cue: bool,
    /// Background colour R,G,B in [0, 1] (or 0..255).
    #[arg(long, default_value = "0,0,0")]
    pub background: String,
    /// Selected fibers, 0-based: 3,17,40-45.
    #[arg(long)]
    pub select: Option<String>,
    /// Draws the selection highlighted with a halo.
    #[arg(long)]
    pub highlight: bool,
    /// With --highlight: the selection also shows through the fibers that hide it.
    #[arg(long = "x-ray")]
    pub x_ray: bool,
}

fn numbers(s: &str, n: usize, what: &str) -> Result<Vec<f32>, CliError> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            CliError::usage(format!(
                "{what} {s:?}: expected {n} numbers separated by commas"
            ))
        })?;
    if v.len() != n || !v.iter().all(|x| x.is_finite()) {
        return Err(CliError::usage(format!(
            "{what} {s:?}: expected {n} finite numbers separated by commas"
        )));
    }
    Ok(v)
}

/// A closed mesh file as a signed distance grid.
pub fn load_sdf(path: &Path) -> Result<Arc<SurfaceSdf>, CliError> {
    let s = fiblet_format::surface::read_surface(path).map_err(CliError::bad_input)?;
    let mesh = TriMesh {
        vertices: s.vertices,
        triangles: s.triangles,
    };
    SurfaceSdf::build(&mesh, DEFAULT_SDF_NODES)
        .map(Arc::new)
        .map_err(|e| CliError::bad_input(anyhow::anyhow!("{}: {e}", path.display())))
}

impl SelectArgs {
    pub fn cuts(&self) -> Result<Vec<Cut>, CliError> {
        let mut cuts = Vec::new();
        let usage = |e: String| CliError::usage(format!("--{e}"));
        for s in &self.clip {
            cuts.push(interact::parse_clip(s).map_err(usage)?);
        }
        for s in &self.slab {
            cuts.push(interact::parse_slab(s).map_err(usage)?);
        }
        for s in &self.cut_box {
            cuts.push(interact::parse_box(s).map_err(|e| usage(format!("cut-{e}")))?);
        }
        for s in &self.cut_mesh {
            let (file, remove) = interact::split_side(s);
            cuts.push(Cut::new(CutShape::Mesh(load_sdf(Path::new(file))?), remove));
        }
        if cuts.len() > fiblet_gpu::interact::MAX_CUTS {
            return Err(CliError::usage(format!(
                "{} cuts: at most {} at once",
                cuts.len(),
                fiblet_gpu::interact::MAX_CUTS
            )));
        }
        Ok(cuts)
    }

    /// The criteria over `t`'s per-streamline properties.
    pub fn criteria(&self, t: &Tractogram) -> Result<Criteria, CliError> {
        let mut c = Criteria {
            min_length: self.min_length,
            max_length: self.max_length,
            ..Default::default()
        };
        for s in &self.near {
            let v = numbers(s, 4, "--near")?;
            c.near.push(([v[0], v[1], v[2]], v[3]));
        }
        for p in &self.through {
            c.through.push(load_sdf(p)?);
        }
        for s in &self.where_ {
            let (name, cmp, v) = Compare::parse_condition(s).ok_or_else(|| {
                CliError::usage(format!("--where {s:?}: expected PROP>=V (or <=, >, <, ==)"))
            })?;
            c.properties.push((property(t, &name)?, cmp, v));
        }
        Ok(c)
    }

    pub fn is_empty(&self) -> bool {
        self.clip.is_empty()
            && self.slab.is_empty()
            && self.cut_box.is_empty()
            && self.cut_mesh.is_empty()
            && self.min_length.is_none()
            && self.max_length.is_none()
            && self.near.is_empty()
            && self.through.is_empty()
            && self.where_.is_empty()
    }
}

/// One value per streamline: a per-streamline property of one column.
pub fn property(t: &Tractogram, name: &str) -> Result<Vec<f32>, CliError> {
    let names = || {
        let n: Vec<&str> = t.streamline_data.iter().map(|d| d.name.as_str()).collect();
        if n.is_empty() {
            "it has none".to_string()
        } else {
            format!("it has {}", n.join(", "))
        }
    };
    let d = t
        .streamline_data
        .iter()
        .find(|d| d.name == name)
        .ok_or_else(|| {
            CliError::usage(format!("no per-streamline property {name:?}: {}", names()))
        })?;
    if d.columns != 1 {
        return Err(CliError::usage(format!(
            "property {name:?} has {} columns; criteria and colour maps need one",
            d.columns
        )));
    }
    Ok(d.data.clone())
}

/// `3,17,40-45` → indices.
pub fn parse_ids(s: &str, fibers: usize) -> Result<Vec<u32>, CliError> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad = || CliError::usage(format!("fiber ids {part:?}: expected N or A-B"));
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (
                a.parse::<u32>().map_err(|_| bad())?,
                b.parse::<u32>().map_err(|_| bad())?,
            ),
            None => {
                let v = part.parse::<u32>().map_err(|_| bad())?;
                (v, v)
            }
        };
        if a > b || b as usize >= fibers {
            return Err(CliError::usage(format!(
                "fiber ids {part:?}: the tractogram has fibers 0 to {}",
                fibers.saturating_sub(1)
            )));
        }
        out.extend(a..=b);
    }
    Ok(out)
}

impl LookArgs {
    /// Orientation shading and nothing else (`pick` draws the frame without shading it).
    pub fn plain() -> LookArgs {
        LookArgs {
            shading: "orientation".into(),
            colormap: "viridis".into(),
            color_by: None,
            distance_to: None,
            range: None,
            threshold: None,
            reverse: false,
            lighting: false,
            ssao: false,
            fxaa: false,
            depth_cue: false,
            background: "0,0,0".into(),
            select: None,
            highlight: false,
            x_ray: false,
        }
    }

    /// Whether any option needs the decoded tractogram on the host.
    pub fn needs_host(&self) -> bool {
        matches!(self.shading.as_str(), "endpoints" | "colormap") || self.select.is_some()
    }

    pub fn options(&self) -> Result<ShadeOptions, CliError> {
        let (colour, lit) = match self.shading.as_str() {
            "illuminated" => (ColourBy::Orientation, true),
            "orientation" => (ColourBy::Orientation, false),
            "endpoints" | "colormap" => (ColourBy::PerFiber, false),
            "fiber" => (ColourBy::Fiber, false),
            "solid" => (ColourBy::Solid, false),
            other => {
                return Err(CliError::usage(format!(
                    "--shading {other:?}: expected illuminated, orientation, endpoints, fiber, \
                     solid or colormap"
                )))
            }
        };
        let mut bg = numbers(&self.background, 3, "--background")?;
        if bg.iter().any(|&c| c > 1.0) {
            bg.iter_mut().for_each(|c| *c /= 255.0);
        }
        if bg.iter().any(|&c| !(0.0..=1.0).contains(&c)) {
            return Err(CliError::usage(format!(
                "--background {:?}: components in [0, 1] or 0..255",
                self.background
            )));
        }
        Ok(ShadeOptions {
            colour,
            lighting: lit || self.lighting,
            ssao: self.ssao,
            fxaa: self.fxaa,
            depth_cue: self.depth_cue,
            highlight: self.highlight,
            x_ray: self.x_ray,
            background: [bg[0], bg[1], bg[2]],
            ..ShadeOptions::default()
        })
    }

    /// The per-point array `--color-by` names, if it names one (then the colour map is per
    /// point, one byte a point on the GPU).
    pub fn point_array<'t>(&self, t: &'t Tractogram) -> Option<&'t fiblet_format::DataArray> {
        if self.shading != "colormap" {
            return None;
        }
        let name = self.color_by.as_deref()?;
        t.point_data.iter().find(|d| d.name == name)
    }

    fn scale(&self) -> Result<ColorScale, CliError> {
        let map = ColorMap::parse(&self.colormap).ok_or_else(|| {
            CliError::usage(format!(
                "--colormap {:?}: expected {}",
                self.colormap,
                ColorMap::NAMES
            ))
        })?;
        let range = match &self.range {
            Some(r) => {
                let v = numbers(r, 2, "--range")?;
                Some((v[0], v[1]))
            }
            None => None,
        };
        Ok(ColorScale {
            map,
            range,
            threshold: self.threshold,
            reversed: self.reverse,
        })
    }

    /// A per-point colour map, quantised: (codes, fiber offsets, code colours, range, largest
    /// quantisation error), or None when `--color-by` names no per-point array.
    #[allow(clippy::type_complexity)]
    pub fn point_colours(
        &self,
        t: &Tractogram,
    ) -> Result<Option<(Vec<u8>, [[u8; 3]; 256], (f32, f32), f32)>, CliError> {
        let Some(d) = self.point_array(t) else {
            return Ok(None);
        };
        if d.columns != 1 {
            return Err(CliError::usage(format!(
                "per-point array {:?} has {} columns; a colour map needs one",
                d.name, d.columns
            )));
        }
        let scale = self.scale()?;
        let (codes, range, error) = fiblet_gpu::colormap::quantise(&d.data, scale.range);
        Ok(Some((codes, scale.code_colours(range), range, error)))
    }

    /// Per-fiber colours for `endpoints` and `colormap`, None for the other modes.
    pub fn colours(
        &self,
        t: &Tractogram,
        select: &SelectArgs,
    ) -> Result<Option<Vec<[u8; 3]>>, CliError> {
        match self.shading.as_str() {
            "endpoints" => Ok(Some(criteria::endpoint_colours(&t.points, &t.offsets))),
            "colormap" if self.point_array(t).is_some() => Ok(None),
            "colormap" => {
                let scale = self.scale()?;
                let by = self.color_by.as_deref().unwrap_or("length");
                let values = match by {
                    "length" => criteria::fiber_lengths(&t.points, &t.offsets),
                    "distance" => match (&self.distance_to, select.near.first()) {
                        (Some(mesh), _) => {
                            criteria::distances_to_mesh(&t.points, &t.offsets, &*load_sdf(mesh)?)
                        }
                        (None, Some(first)) => {
                            let v = numbers(first, 4, "--near")?;
                            criteria::distances_to_point(&t.points, &t.offsets, [v[0], v[1], v[2]])
                        }
                        (None, None) => {
                            return Err(CliError::usage(
                                "--color-by distance measures to --distance-to MESH, or else to \
                                 the first --near X,Y,Z,R point",
                            ))
                        }
                    },
                    name => property(t, name)?,
                };
                Ok(Some(scale.colours(&values)))
            }
            _ => Ok(None),
        }
    }
}

/// The state words for `t`: hidden where the criteria fail, selected, coloured.
pub fn states(
    t: &Tractogram,
    select: &SelectArgs,
    look: Option<&LookArgs>,
) -> Result<Vec<u32>, CliError> {
    let n = t.offsets.len().saturating_sub(1);
    let crit = select.criteria(t)?;
    let mut states = if crit.is_empty() {
        vec![0u32; n]
    } else {
        criteria::hidden_states(&crit.keep(&t.points, &t.offsets))
    };
    if let Some(look) = look {
        if let Some(ids) = &look.select {
            for i in parse_ids(ids, n)? {
                states[i as usize] |= FIBER_SELECTED;
            }
        }
        if let Some(rgb) = look.colours(t, select)? {
            for (s, c) in states.iter_mut().zip(rgb) {
                *s |= (u32::from(c[0]) << 8) | (u32::from(c[1]) << 16) | (u32::from(c[2]) << 24);
            }
        }
    }
    Ok(states)
}

/// Applies cuts and states to an interaction.
pub fn apply(i: &mut Interaction, cuts: &[Cut], states: &[u32]) -> Result<(), CliError> {
    i.set_cuts(cuts).map_err(crate::cmd_render::gpu_error)?;
    if states.len() != i.fiber_count() {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "the decoded tractogram has {} fibers but the stream {}",
            states.len(),
            i.fiber_count()
        )));
    }
    i.set_states(states).map_err(crate::cmd_render::gpu_error)
}

/// The whole tractogram on the host, as the GPU draws it (a `.fiblet` decoded).
pub fn host_tractogram(input: Option<&Path>) -> Result<Tractogram, CliError> {
    match input {
        None => {
            let demo = fiblet_synth::default_demo();
            let mut t = Tractogram::new();
            t.points = demo.points;
            t.offsets = demo.offsets;
            Ok(t)
        }
        Some(path) => fiblet_format::open::open(path)
            .map(|o| o.tractogram)
            .with_context(|| format!("reading {}", path.display()))
            .map_err(CliError::bad_input),
    }
}
