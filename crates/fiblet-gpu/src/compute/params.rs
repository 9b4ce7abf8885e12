//! Host mirrors of the compute shaders' data layouts (`shaders/compute_common.glsl`,
//! `compute_raster.comp.glsl`, `compute_pyramid.comp.glsl`), with size asserts, and the
//! per-frame values computed from a camera.

use bytemuck::{Pod, Zeroable};
use glam::{Mat4, Vec3};

use super::model;

/// `ComputeParams` of compute_common.glsl (std430).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ComputeParams {
    pub box_to_clip: [[f32; 4]; 4],
    pub planes: [[f32; 4]; 6],
    pub viewport: [f32; 4],
    pub fiblet_count: u32,
    pub points_per_fiblet: u32,
    pub block_words: u32,
    pub segment_bits: u32,
    pub radius: f32,
    pub mode: u32,
    pub pyramid_levels: u32,
    /// Largest fiber step δ, box units (the culling bounds).
    pub max_step: f32,
    pub level_offset: [u32; 16],
    /// Device address of the block array (read through a buffer reference: it may exceed the
    /// 4 GiB a storage-buffer descriptor can span).
    pub blocks_address: [u32; 2],
    pub pad: [u32; 2],
}

const _: () = assert!(std::mem::size_of::<ComputeParams>() == 288);
const _: () = assert!(std::mem::offset_of!(ComputeParams, blocks_address) == 272);
const _: () = assert!(std::mem::offset_of!(ComputeParams, viewport) == 160);
const _: () = assert!(std::mem::offset_of!(ComputeParams, fiblet_count) == 176);
const _: () = assert!(std::mem::offset_of!(ComputeParams, radius) == 192);
const _: () = assert!(std::mem::offset_of!(ComputeParams, level_offset) == 208);

/// Push constants of compute_raster.comp.glsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct RasterPush {
    /// 0: one pass; 1, 2: the passes of two-pass culling.
    pub pass: u32,
    pub frustum_on: u32,
    pub group_count: u32,
    /// 1: far level of detail.
    pub lod: u32,
}

/// Push constants of compute_pyramid.comp.glsl (the `Push` block of shaders/pyramid.glsl, whose
/// `from_base` is `from_vis` here).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct PyramidPush {
    pub src_offset: u32,
    pub src_width: u32,
    pub src_height: u32,
    pub dst_offset: u32,
    pub dst_width: u32,
    pub dst_height: u32,
    pub from_vis: u32,
    pub pad: u32,
}

/// Levels of the depth pyramid in one float buffer: (width, height, offset in floats).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PyramidLayout {
    pub levels: Vec<(u32, u32, u32)>,
    pub total_floats: u64,
}

/// Most pyramid levels the shader's offset table holds (32768 pixels wide).
pub const MAX_PYRAMID_LEVELS: usize = 16;

impl PyramidLayout {
    /// Level 0 is the full `width` × `height`; each next level halves (rounding up) to 1 × 1.
    pub fn new(width: u32, height: u32) -> PyramidLayout {
        let mut levels = Vec::new();
        let (mut w, mut h, mut offset) = (width.max(1), height.max(1), 0u64);
        loop {
            levels.push((w, h, offset as u32));
            offset += u64::from(w) * u64::from(h);
            if w == 1 && h == 1 {
                break;
            }
            w = w.div_ceil(2);
            h = h.div_ceil(2);
        }
        PyramidLayout {
            levels,
            total_floats: offset,
        }
    }
}

/// Box units → clip space: the camera's millimetre matrix after the codec's box transform
/// (mm = origin + scale · unit).
pub fn box_to_clip(view_proj_mm: &Mat4, origin_mm: [f32; 3], scale_mm: f32) -> Mat4 {
    *view_proj_mm
        * Mat4::from_translation(Vec3::from(origin_mm))
        * Mat4::from_scale(Vec3::splat(scale_mm))
}

/// The frustum planes of `box_to_clip` as the shader reads them.
pub fn planes(box_to_clip: &Mat4) -> [[f32; 4]; 6] {
    model::frustum_planes(box_to_clip).map(|p| p.to_array())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pyramid_layout_halves_to_one_texel() {
        let p = PyramidLayout::new(5, 3);
        assert_eq!(
            p.levels,
            vec![(5, 3, 0), (3, 2, 15), (2, 1, 21), (1, 1, 23)]
        );
        assert_eq!(p.total_floats, 24);
        assert_eq!(PyramidLayout::new(1920, 1080).levels.len(), 12);
        assert!(PyramidLayout::new(32768, 32768).levels.len() <= MAX_PYRAMID_LEVELS);
    }

    #[test]
    fn glsl_params_fields_match() {
        let glsl = include_str!("../../../../shaders/compute_common.glsl");
        let start = glsl
            .find("struct ComputeParams {")
            .expect("struct in compute_common.glsl");
        let body = &glsl[start..start + glsl[start..].find("};").expect("struct end")];
        let names: Vec<&str> = body
            .lines()
            .skip(1)
            .filter_map(|l| l.split(';').next())
            .filter_map(|d| d.split_whitespace().nth(1))
            .map(|n| n.split('[').next().unwrap_or(n))
            .collect();
        assert_eq!(
            names,
            [
                "box_to_clip",
                "planes",
                "viewport",
                "fiblet_count",
                "points_per_fiblet",
                "block_words",
                "segment_bits",
                "radius",
                "mode",
                "pyramid_levels",
                "max_step",
                "level_offset",
                "blocks_address",
                "pad_"
            ]
        );
    }
}
