//! The committed SPIR-V of `shaders/` (built by `shaders/build.sh`; a test checks it is fresh).

pub const LINES_VERT: &[u8] = include_bytes!("../../../shaders/spv/lines.vert.spv");
pub const GBUFFER_FRAG: &[u8] = include_bytes!("../../../shaders/spv/gbuffer.frag.spv");
pub const GBUFFER_PERPRIM_FRAG: &[u8] =
    include_bytes!("../../../shaders/spv/gbuffer_perprim.frag.spv");
pub const FIBLET_TASK: &[u8] = include_bytes!("../../../shaders/spv/fiblet.task.spv");
pub const FIBLET_MESH: &[u8] = include_bytes!("../../../shaders/spv/fiblet.mesh.spv");
pub const FIBLET_SERIAL_MESH: &[u8] = include_bytes!("../../../shaders/spv/fiblet_serial.mesh.spv");
pub const SHADE_COMP: &[u8] = include_bytes!("../../../shaders/spv/shade.comp.spv");
pub const FXAA_COMP: &[u8] = include_bytes!("../../../shaders/spv/fxaa.comp.spv");
pub const COMPOSITE_COMP: &[u8] = include_bytes!("../../../shaders/spv/composite.comp.spv");
pub const DEPTH_PYRAMID_COMP: &[u8] = include_bytes!("../../../shaders/spv/depth_pyramid.comp.spv");
pub const COVERAGE_DILATE_COMP: &[u8] =
    include_bytes!("../../../shaders/spv/coverage_dilate.comp.spv");
pub const COVERAGE_REPROJECT_COMP: &[u8] =
    include_bytes!("../../../shaders/spv/coverage_reproject.comp.spv");
