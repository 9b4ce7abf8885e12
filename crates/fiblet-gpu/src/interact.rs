//! What a person does to the picture besides the camera: cuts (clip planes, slabs, oriented
//! boxes, closed surface meshes) and one state word per fiber (hidden by a criterion, selected,
//! its colour), shared by every backend and the shading pass (shaders/interact.glsl).
//!
//! ```no_run
//! # use fiblet_gpu::interact::*;
//! let cuts = vec![
//!     Cut::new(CutShape::HalfSpace { normal: [1.0, 0.0, 0.0], offset: -10.0 }, Remove::Outside),
//!     Cut::new(CutShape::aabb([-20.0, -20.0, -5.0], [0.0, 0.0, 5.0]), Remove::Inside),
//! ];
//! assert!(!removes(&cuts, [11.0, 30.0, 0.0]));
//! ```
//! A point is drawn when no cut removes it; [`FiberStates`] hides whole fibers (criteria)
//! before they are decoded. Both are uploaded apart from the tractogram, so changing them costs
//! a small copy, not a new scene.

use std::sync::Arc;

use ash::vk;
use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec3};

use crate::buffer::Buffer;
use crate::command;
use crate::context::Context;
use crate::error::{GpuError, Result};
use crate::surface::SurfaceSdf;

/// Cuts one frame can hold (MAX_CUTS in interact.glsl).
pub const MAX_CUTS: usize = 8;
/// Bits of a fiber's state word (interact.glsl).
pub const FIBER_HIDDEN: u32 = 1;
pub const FIBER_SELECTED: u32 = 2;

/// The region of a cut, in RAS+ mm.
#[derive(Clone, Debug)]
pub enum CutShape {
    /// Points with normal · p + offset ≥ 0 (`x>10`: normal +x, offset −10).
    HalfSpace { normal: [f32; 3], offset: f32 },
    /// Points with |normal · p + offset| ≤ half_width (unit normal).
    Slab {
        normal: [f32; 3],
        offset: f32,
        half_width: f32,
    },
    /// An oriented box: centre, three orthonormal axes and the half size along each.
    Box {
        centre: [f32; 3],
        axes: [[f32; 3]; 3],
        half: [f32; 3],
    },
    /// The inside of a closed surface, as a signed distance grid.
    Mesh(Arc<SurfaceSdf>),
}

impl CutShape {
    /// The axis-aligned box between two corners.
    pub fn aabb(a: [f32; 3], b: [f32; 3]) -> CutShape {
        let (a, b) = (Vec3::from(a), Vec3::from(b));
        CutShape::Box {
            centre: ((a + b) * 0.5).to_array(),
            axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            half: ((a - b).abs() * 0.5).to_array(),
        }
    }
}

/// Which side of its region a cut removes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Remove {
    /// Removes what is inside (a resection cavity).
    Inside,
    /// Removes what is outside: keeps only the inside (a clip plane's kept side, a slab).
    Outside,
}

#[derive(Clone, Debug)]
pub struct Cut {
    pub shape: CutShape,
    pub remove: Remove,
}

impl Cut {
    pub fn new(shape: CutShape, remove: Remove) -> Cut {
        Cut { shape, remove }
    }

    /// Whether `p` (mm) lies in the region, as the pixel test computes it (in box units there:
    /// the two agree but within float rounding at the boundary).
    pub fn inside(&self, p: [f32; 3]) -> bool {
        let p = Vec3::from(p);
        match &self.shape {
            CutShape::HalfSpace { normal, offset } => Vec3::from(*normal).dot(p) + offset >= 0.0,
            CutShape::Slab {
                normal,
                offset,
                half_width,
            } => (Vec3::from(*normal).dot(p) + offset).abs() <= *half_width,
            CutShape::Box { centre, axes, half } => {
                let q = p - Vec3::from(*centre);
                (0..3).all(|i| Vec3::from(axes[i]).dot(q).abs() <= half[i])
            }
            CutShape::Mesh(sdf) => sdf.inside(p.to_array()),
        }
    }

    pub fn removes(&self, p: [f32; 3]) -> bool {
        self.inside(p) == (self.remove == Remove::Inside)
    }
}

fn numbers(s: &str, n: usize) -> Option<Vec<f32>> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<std::result::Result<_, _>>()
        .ok()?;
    (v.len() == n && v.iter().all(|x| x.is_finite())).then_some(v)
}

fn axis(s: &str) -> Option<[f32; 3]> {
    match s.trim() {
        "x" | "X" => Some([1.0, 0.0, 0.0]),
        "y" | "Y" => Some([0.0, 1.0, 0.0]),
        "z" | "Z" => Some([0.0, 0.0, 1.0]),
        _ => None,
    }
}

/// `x>10` (also `>=`, `<`, `<=`): keeps one side of an axis-aligned plane (`fiblet render --clip`).
pub fn parse_clip(s: &str) -> std::result::Result<Cut, String> {
    let bad = || format!("clip {s:?}: expected AXIS>V or AXIS<V, e.g. x>10");
    let (name, sign, rest) = ["<=", ">=", "<", ">"]
        .iter()
        .find_map(|op| {
            s.split_once(op)
                .map(|(a, b)| (a, if op.starts_with('>') { 1.0 } else { -1.0 }, b))
        })
        .ok_or_else(bad)?;
    let n = axis(name).ok_or_else(bad)?;
    let v: f32 = rest
        .trim()
        .parse()
        .ok()
        .filter(|v: &f32| v.is_finite())
        .ok_or_else(bad)?;
    Ok(Cut::new(
        CutShape::HalfSpace {
            normal: n.map(|c| c * sign),
            offset: -v * sign,
        },
        Remove::Outside,
    ))
}

/// `z,-5,5`: keeps a slab AXIS,FROM,TO (`fiblet render --slab`).
pub fn parse_slab(s: &str) -> std::result::Result<Cut, String> {
    let bad = || format!("slab {s:?}: expected AXIS,FROM,TO, e.g. z,-5,5");
    let (a, rest) = s.split_once(',').ok_or_else(bad)?;
    let n = axis(a).ok_or_else(bad)?;
    let v = numbers(rest, 2).ok_or_else(bad)?;
    let (lo, hi) = (v[0].min(v[1]), v[0].max(v[1]));
    Ok(Cut::new(
        CutShape::Slab {
            normal: n,
            offset: -(lo + hi) * 0.5,
            half_width: (hi - lo) * 0.5,
        },
        Remove::Outside,
    ))
}

/// `SPEC:outside` → (SPEC, keep only the inside); `SPEC` or `SPEC:inside` → (SPEC, remove
/// the inside).
pub fn split_side(s: &str) -> (&str, Remove) {
    match s.rsplit_once(':') {
        Some((head, "outside")) => (head, Remove::Outside),
        Some((head, "inside")) => (head, Remove::Inside),
        _ => (s, Remove::Inside),
    }
}

/// `x0,y0,z0,x1,y1,z1[:outside]`: removes the inside of a box, or its outside
/// (`fiblet render --cut-box`).
pub fn parse_box(s: &str) -> std::result::Result<Cut, String> {
    let (body, remove) = split_side(s);
    let v = numbers(body, 6).ok_or_else(|| {
        format!("box {s:?}: expected x0,y0,z0,x1,y1,z1 (mm), then :outside to keep the inside")
    })?;
    Ok(Cut::new(
        CutShape::aabb([v[0], v[1], v[2]], [v[3], v[4], v[5]]),
        remove,
    ))
}

/// Whether any cut removes `p` (mm).
pub fn removes(cuts: &[Cut], p: [f32; 3]) -> bool {
    cuts.iter().any(|c| c.removes(p))
}

/// `Cut` of interact.glsl (std430).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct CutGpu {
    pub a: [f32; 4],
    pub b: [f32; 4],
    pub c: [f32; 4],
    pub d: [f32; 4],
    pub grid: [u32; 4],
    pub kind: u32,
    pub remove_inside: u32,
    pub plane_count: u32,
    pub pad0: u32,
    /// The region's planes (box units, inside ≥ 0), made clip-space planes each frame.
    pub planes: [[f32; 4]; 6],
}

/// `InteractParams` of interact.glsl (std430).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct InteractParams {
    pub clip_to_box: [[f32; 4]; 4],
    pub viewport: [f32; 4],
    pub cut_count: u32,
    pub states_on: u32,
    pub states_address: [u32; 2],
    pub sdf_address: [u32; 2],
    pub pad: [u32; 2],
    pub cuts: [CutGpu; MAX_CUTS],
}

const _: () = assert!(std::mem::size_of::<CutGpu>() == 192);
const _: () = assert!(std::mem::size_of::<InteractParams>() == 112 + 192 * MAX_CUTS);

/// The GPU side of the cuts and fiber states of one scene: a parameter block rewritten each
/// frame (the camera's inverse for the pixel test), one state word per fiber, the meshes'
/// distance grids.
pub struct Interaction {
    ctx: Arc<Context>,
    pub params: Buffer,
    states: Buffer,
    states_host: Vec<u32>,
    hidden_any: bool,
    sdf: Option<Buffer>,
    cuts: Vec<Cut>,
    /// GPU cuts in box units of the scene (origin, mm per unit) they were made for.
    cuts_gpu: Vec<CutGpu>,
    box_: [f32; 4],
    /// Per-point colour map: one byte a point, each fiber's first point, a colour a byte.
    point_colours: Option<[Buffer; 3]>,
}

impl Interaction {
    /// No cuts, every fiber shown, unselected, grey. `box_`: the scene's origin (mm) and mm per
    /// box unit (`FibletScene::box_`).
    pub fn new(ctx: &Arc<Context>, fiber_count: u64, box_: [f32; 4]) -> Result<Interaction> {
        let states = states_buffer(ctx, &vec![0u32; fiber_count as usize])?;
        let params = Buffer::device_local_with_data(
            ctx,
            "interaction params",
            vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
            bytemuck::bytes_of(&InteractParams::zeroed()),
        )?;
        Ok(Interaction {
            ctx: ctx.clone(),
            params,
            states,
            states_host: vec![0; fiber_count as usize],
            hidden_any: false,
            sdf: None,
            cuts: Vec::new(),
            cuts_gpu: Vec::new(),
            box_,
            point_colours: None,
        })
    }

    pub fn fiber_count(&self) -> usize {
        self.states_host.len()
    }

    pub fn cuts(&self) -> &[Cut] {
        &self.cuts
    }

    pub fn states(&self) -> &[u32] {
        &self.states_host
    }

    /// The state buffer (one u32 per fiber) for the shading pass.
    pub fn states_buffer(&self) -> &Buffer {
        &self.states
    }

    /// Replaces the cuts (at most [`MAX_CUTS`]); meshes' grids are uploaded here.
    pub fn set_cuts(&mut self, cuts: &[Cut]) -> Result<()> {
        if cuts.len() > MAX_CUTS {
            return Err(GpuError::Parameter(format!(
                "{} cuts: at most {MAX_CUTS} at once",
                cuts.len()
            )));
        }
        let [ox, oy, oz, scale] = self.box_;
        let origin = Vec3::new(ox, oy, oz);
        let mut sdf_values: Vec<f32> = Vec::new();
        let mut out = Vec::new();
        for cut in cuts {
            let mut g = CutGpu::zeroed();
            g.remove_inside = u32::from(cut.remove == Remove::Inside);
            // p_mm = origin + scale · p_box.
            match &cut.shape {
                CutShape::HalfSpace { normal, offset } | CutShape::Slab { normal, offset, .. } => {
                    let n = Vec3::from(*normal);
                    let len = n.length();
                    if len.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
                        || !offset.is_finite()
                    {
                        return Err(GpuError::Parameter(
                            "a cut plane needs a nonzero normal".into(),
                        ));
                    }
                    // n·(o + s·q) + d = s·(n·q) + (n·o + d); divided by s·|n| so that the box
                    // units test is a distance too.
                    let k = 1.0 / (scale * len);
                    let nb = n * scale * k;
                    let db = (n.dot(origin) + offset) * k;
                    g.a = [nb.x, nb.y, nb.z, db];
                    g.planes[0] = g.a;
                    g.plane_count = 1;
                    if let CutShape::Slab { half_width, .. } = cut.shape {
                        g.kind = 1;
                        let h = half_width / (scale * len);
                        g.b[0] = h;
                        // h − (n·q + d) ≥ 0 and h + (n·q + d) ≥ 0.
                        g.planes[0] = [-nb.x, -nb.y, -nb.z, h - db];
                        g.planes[1] = [nb.x, nb.y, nb.z, h + db];
                        g.plane_count = 2;
                    }
                }
                CutShape::Box { centre, axes, half } => {
                    g.kind = 2;
                    let c = (Vec3::from(*centre) - origin) / scale;
                    g.a = [c.x, c.y, c.z, 0.0];
                    let rows: Vec<[f32; 4]> = (0..3)
                        .map(|i| {
                            let r = Vec3::from(axes[i]).normalize_or_zero() * (scale / half[i]);
                            [r.x, r.y, r.z, 0.0]
                        })
                        .collect();
                    g.b = rows[0];
                    g.c = rows[1];
                    g.d = rows[2];
                    // 1 ∓ r·(q − c) ≥ 0 for each row r.
                    for (i, r) in rows.iter().enumerate() {
                        let rv = Vec3::new(r[0], r[1], r[2]);
                        let rc = rv.dot(c);
                        g.planes[2 * i] = [-rv.x, -rv.y, -rv.z, 1.0 + rc];
                        g.planes[2 * i + 1] = [rv.x, rv.y, rv.z, 1.0 - rc];
                    }
                    g.plane_count = 6;
                }
                CutShape::Mesh(sdf) => {
                    g.kind = 3;
                    let o = (Vec3::from(sdf.origin_mm) - origin) / scale;
                    let spacing = sdf.spacing_mm / scale;
                    g.a = [o.x, o.y, o.z, 1.0 / spacing];
                    g.b = [spacing, 0.0, 0.0, 0.0];
                    g.grid = [
                        sdf.dims[0],
                        sdf.dims[1],
                        sdf.dims[2],
                        sdf_values.len() as u32,
                    ];
                    sdf_values.extend(sdf.values.iter().map(|v| v / scale));
                }
            }
            out.push(g);
        }
        self.sdf = if sdf_values.is_empty() {
            None
        } else {
            Some(Buffer::device_local_with_data(
                &self.ctx,
                "cut distances",
                vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS,
                bytemuck::cast_slice(&sdf_values),
            )?)
        };
        self.cuts = cuts.to_vec();
        self.cuts_gpu = out;
        Ok(())
    }

    /// Replaces every fiber's state word (bits: [`FIBER_HIDDEN`], [`FIBER_SELECTED`]; bits
    /// 8..31: R, G, B) and uploads them.
    pub fn set_states(&mut self, states: &[u32]) -> Result<()> {
        if states.len() != self.states_host.len() {
            return Err(GpuError::Parameter(format!(
                "{} fiber states for {} fibers",
                states.len(),
                self.states_host.len()
            )));
        }
        self.states_host.copy_from_slice(states);
        self.upload_states()
    }

    /// Sets or clears `bit` for every fiber by `on`, keeping the other bits.
    pub fn set_bit(&mut self, bit: u32, on: impl Fn(usize) -> bool) -> Result<()> {
        for (i, s) in self.states_host.iter_mut().enumerate() {
            *s = if on(i) { *s | bit } else { *s & !bit };
        }
        self.upload_states()
    }

    /// Sets every fiber's colour (R, G, B bytes), keeping its flags.
    pub fn set_colours(&mut self, rgb: &[[u8; 3]]) -> Result<()> {
        if rgb.len() != self.states_host.len() {
            return Err(GpuError::Parameter(format!(
                "{} colours for {} fibers",
                rgb.len(),
                self.states_host.len()
            )));
        }
        for (s, c) in self.states_host.iter_mut().zip(rgb) {
            *s = (*s & 0xFF)
                | (u32::from(c[0]) << 8)
                | (u32::from(c[1]) << 16)
                | (u32::from(c[2]) << 24);
        }
        self.upload_states()
    }

    /// A colour map of per-point values: `bytes` one code a point (the tractogram's order),
    /// `offsets` the fibers' first points (fibers + 1 entries), `colours` the colour of each
    /// code (R, G, B). See [`crate::colormap::quantise`].
    pub fn set_point_colours(
        &mut self,
        bytes: &[u8],
        offsets: &[u64],
        colours: &[[u8; 3]; 256],
    ) -> Result<()> {
        if offsets.len() != self.states_host.len() + 1
            || offsets.last().copied() != Some(bytes.len() as u64)
        {
            return Err(GpuError::Parameter(format!(
                "{} point values and {} offsets for {} fibers",
                bytes.len(),
                offsets.len(),
                self.states_host.len()
            )));
        }
        let usage =
            vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS;
        let mut padded = bytes.to_vec();
        padded.resize(bytes.len().div_ceil(4) * 4 + 4, 0);
        let words: Vec<u32> = offsets
            .iter()
            .flat_map(|&o| [o as u32, (o >> 32) as u32])
            .collect();
        let lut: Vec<u32> = colours
            .iter()
            .map(|c| u32::from(c[0]) | (u32::from(c[1]) << 8) | (u32::from(c[2]) << 16))
            .collect();
        self.point_colours = Some([
            Buffer::device_local_with_data(&self.ctx, "point values", usage, &padded)?,
            Buffer::device_local_with_data(
                &self.ctx,
                "fiber first points",
                usage,
                bytemuck::cast_slice(&words),
            )?,
            Buffer::device_local_with_data(
                &self.ctx,
                "point colours",
                usage,
                bytemuck::cast_slice(&lut),
            )?,
        ]);
        Ok(())
    }

    /// Device addresses of the per-point colour map's buffers, when set.
    pub fn point_colour_addresses(&self) -> Option<[[u32; 2]; 3]> {
        self.point_colours.as_ref().map(|b| {
            [
                b[0].device_address(),
                b[1].device_address(),
                b[2].device_address(),
            ]
        })
    }

    fn upload_states(&mut self) -> Result<()> {
        self.hidden_any = self.states_host.iter().any(|s| s & FIBER_HIDDEN != 0);
        if self.states_host.is_empty() {
            return Ok(());
        }
        self.states = states_buffer(&self.ctx, &self.states_host)?;
        Ok(())
    }

    /// The parameter block for a frame whose box → clip matrix is `box_to_clip`.
    pub fn frame_params(&self, box_to_clip: &Mat4, width: u32, height: u32) -> InteractParams {
        let mut p = InteractParams::zeroed();
        p.clip_to_box = box_to_clip.inverse().to_cols_array_2d();
        p.viewport = [width as f32, height as f32, 0.0, 0.0];
        p.cut_count = self.cuts_gpu.len() as u32;
        p.states_on = u32::from(self.hidden_any);
        p.states_address = self.states.device_address();
        p.sdf_address = self
            .sdf
            .as_ref()
            .map_or(p.states_address, |b| b.device_address());
        // A box-space plane P (P · [q, 1] ≥ 0) is M⁻ᵀ P in clip space (clip = M [q, 1]).
        let to_clip = box_to_clip.inverse().transpose();
        for (slot, c) in p.cuts.iter_mut().zip(&self.cuts_gpu) {
            *slot = *c;
            for plane in slot.planes.iter_mut().take(c.plane_count as usize) {
                *plane = (to_clip * glam::Vec4::from(*plane)).to_array();
            }
        }
        p
    }

    /// Records the update of the parameter block for this frame.
    pub fn record_update(
        &self,
        cmd: vk::CommandBuffer,
        box_to_clip: &Mat4,
        width: u32,
        height: u32,
    ) {
        let p = self.frame_params(box_to_clip, width, height);
        command::update_buffer(&self.ctx, cmd, self.params.raw, bytemuck::bytes_of(&p));
    }

    pub fn bytes(&self) -> u64 {
        self.params.size
            + self.states.size
            + self.sdf.as_ref().map_or(0, |b| b.size)
            + self
                .point_colours
                .as_ref()
                .map_or(0, |b| b.iter().map(|x| x.size).sum())
    }
}

fn states_buffer(ctx: &Arc<Context>, states: &[u32]) -> Result<Buffer> {
    Buffer::device_local_with_data(
        ctx,
        "fiber states",
        vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS,
        bytemuck::cast_slice(states),
    )
}
