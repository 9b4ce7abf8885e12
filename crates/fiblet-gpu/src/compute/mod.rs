//! The compute rasterizer backend (`--pipeline compute`): every stage of drawing the lines in
//! compute shaders, which use all of a GPU's SMs where task, mesh and fragment shaders run on a
//! few (issue 7; `docs/compute-raster.md`).
//!
//! A frame:
//! 1. clear the visibility buffer (one 64-bit word per pixel, see [`pack`]) to all ones;
//! 2. pass 1 (`compute_raster.comp.glsl`): fiblets visible last frame, frustum-tested, are decoded
//!    (subgroup prefix product, as the mesh shader) and every segment is drawn with a short DDA,
//!    writing `depth << 34 | fiblet << s | segment` with a plain read and then `atomicMin`;
//! 3. the max depth pyramid of that depth (`compute_pyramid.comp.glsl`);
//! 4. pass 2: every fiblet is frustum- and occlusion-tested against the pyramid; its visibility
//!    bit is rewritten, and those that pass 1 did not draw are drawn now;
//! 5. resolve (`compute_resolve.comp.glsl`): the visibility buffer becomes the shared G-buffer
//!    (depth, fiber id + 1, tangent recomputed from the named segment), so shading, picking and
//!    everything after are those of the mesh pipeline.
//!
//! [`model`] is the same algorithm on the CPU, used to test the shaders and the culling argument.

pub mod model;
pub mod pack;
pub mod params;
mod raster;
pub mod shaders;
pub mod spirv;

pub use model::Culling;
pub use pack::{Packing, EMPTY};
pub use raster::{ComputeCounters, ComputeFrame, ComputeRasterizer, Decode};
