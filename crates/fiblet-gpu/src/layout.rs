//! GPU data layouts mirrored from `shaders/common.glsl`, with size and offset asserts.

use bytemuck::{Pod, Zeroable};

/// Bits of [`FrameParams::flags`] (low 16 bits; the high 16 hold the codec mode byte).
pub const FLAG_FRUSTUM_CULL: u32 = 1;
pub const FLAG_CAPTURE: u32 = 2;
pub const FLAG_LOD: u32 = 4;

/// Indices into the counters buffer.
pub const COUNTER_TESTED: usize = 0;
pub const COUNTER_CULLED_FRUSTUM: usize = 1;
pub const COUNTER_CULLED_OCCLUSION: usize = 2;
pub const COUNTER_CULLED_LOD: usize = 3;
pub const COUNTER_DECODED: usize = 4;
pub const COUNTER_SEGMENTS: usize = 5;
/// Fiblets removed before decode by cuts and per-fiber criteria (compute backend and mesh).
pub const COUNTER_CULLED_CUT: usize = 8;

/// `FrameParams` of common.glsl (std430).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct FrameParams {
    pub view_proj: [[f32; 4]; 4],
    pub view: [[f32; 4]; 4],
    pub box_: [f32; 4],
    pub viewport: [f32; 4],
    pub cull: [f32; 4],
    pub fiblet_count: u32,
    pub points_per_fiblet: u32,
    pub flags: u32,
    pub prefix_width: u32,
    pub fiber_count: u32,
    pub block_words: u32,
    pub sphere_radius_mm: f32,
    /// Largest fiber step δ (mm): the two-pass culling boxes.
    pub max_step_mm: f32,
    /// Device address of the block array (low, high 32 bits).
    pub blocks_address: [u32; 2],
    /// Device address of the float32 points (lines pipeline).
    pub points_address: [u32; 2],
}

const _: () = assert!(std::mem::size_of::<FrameParams>() == 224);
const _: () = assert!(std::mem::offset_of!(FrameParams, blocks_address) == 208);
const _: () = assert!(std::mem::offset_of!(FrameParams, box_) == 128);
const _: () = assert!(std::mem::offset_of!(FrameParams, cull) == 160);
const _: () = assert!(std::mem::offset_of!(FrameParams, fiblet_count) == 176);
const _: () = assert!(std::mem::offset_of!(FrameParams, sphere_radius_mm) == 200);

/// The parameter block of shade.comp.glsl (std430).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ShadeParams {
    pub clip_to_eye: [[f32; 4]; 4],
    pub view: [[f32; 4]; 4],
    pub solid: [f32; 4],
    pub background: [f32; 4],
    pub highlight: [f32; 4],
    pub key_light: [f32; 4],
    pub viewport: [f32; 4],
    pub ao: [f32; 4],
    pub cue: [f32; 4],
    pub colour_mode: u32,
    pub lighting: u32,
    pub ssao: u32,
    pub depth_cue: u32,
    pub fiber_count: u32,
    pub points_on: u32,
    pub point_bytes: [u32; 2],
    pub fiber_offsets: [u32; 2],
    pub byte_colours: [u32; 2],
}

const _: () = assert!(std::mem::size_of::<ShadeParams>() == 288);

#[cfg(test)]
mod tests {
    /// The GLSL struct lists the same fields in the same order as the Rust one.
    #[test]
    fn glsl_frame_params_fields_match() {
        let glsl = include_str!("../../../shaders/common.glsl");
        let start = glsl
            .find("struct FrameParams {")
            .expect("struct in common.glsl");
        let body = &glsl[start..start + glsl[start..].find("};").expect("struct end")];
        let names: Vec<&str> = body
            .lines()
            .skip(1)
            .filter(|l| !l.trim_start().starts_with("//"))
            .filter_map(|l| l.split(';').next())
            .filter_map(|d| d.split_whitespace().nth(1))
            .collect();
        assert_eq!(
            names,
            [
                "view_proj",
                "view",
                "box",
                "viewport",
                "cull",
                "fiblet_count",
                "points_per_fiblet",
                "flags",
                "prefix_width",
                "fiber_count",
                "block_words",
                "sphere_radius_mm",
                "max_step_mm",
                "blocks_address",
                "points_address"
            ]
        );
    }
}
