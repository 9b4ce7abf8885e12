//! The committed SPIR-V of the compute rasterizer (`shaders/compute_*.glsl`, built by
//! `shaders/build.sh` with everything else; the stale-shader test covers them).

pub const COMPUTE_RASTER: &[u8] = include_bytes!("../../../../shaders/spv/compute_raster.comp.spv");
pub const COMPUTE_PYRAMID: &[u8] =
    include_bytes!("../../../../shaders/spv/compute_pyramid.comp.spv");
pub const COMPUTE_RESOLVE: &[u8] =
    include_bytes!("../../../../shaders/spv/compute_resolve.comp.spv");
