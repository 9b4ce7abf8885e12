//! fiblet-gpu: headless Vulkan rendering of tractograms, with fiblets decoded by mesh shaders.
//!
//! Open a device with [`Context::new`], upload a tractogram with [`scene::Scene`], draw it into
//! the shared [`gbuffer::GBuffer`] with one of the pipelines in [`raster`], shade it with
//! [`shade`], read back the fiber ids or the colours.
//!
//! What a person does with the picture works on that G-buffer, in both fiblet backends:
//! [`interact`] holds cuts (planes, slabs, boxes, closed meshes from [`surface`]) and one state
//! word per fiber (hidden by a [`criteria`] filter, selected, its colour from [`colormap`]);
//! [`shade::Shader`] lights, occludes, anti-aliases and highlights; [`pick`] names the fiber
//! under a pixel.
//!
//! [`encode`] runs the codec's paper-mode closed loop on the GPU, one block a thread.
//!
//! A window (feature `present`): [`present`] makes a surface and swapchain from raw window
//! handles and presents frames; [`overlay`] (feature `egui`) paints an egui interface over them
//! on the same device. Frames are recorded into the caller's command buffer
//! (`ComputeRasterizer::record_camera_frame`, `Shader::record`).
//!
//! Layout: the thin `unsafe` layer over ash lives in `context`, `buffer`, `image`, `pipeline`,
//! `command`, `present`, `overlay` and `timestamps` (every block with a `// SAFETY:` note); everything else is safe.

pub mod backend;
pub mod buffer;
pub mod camera;
pub mod colormap;
pub mod command;
pub mod composite;
pub mod compute;
pub mod context;
pub mod coverage;
pub mod cpu_raster;
pub mod criteria;
pub mod encode;
pub mod error;
pub mod gbuffer;
pub mod image;
pub mod interact;
pub mod layout;
pub mod limits;
pub mod map;
#[cfg(feature = "egui")]
pub mod overlay;
pub mod pick;
pub mod pipeline;
#[cfg(feature = "present")]
pub mod present;
pub mod raster;
pub mod scene;
pub mod shade;
pub mod shaders;
pub mod surface;
pub mod testing;
pub mod timestamps;

pub use ash::vk;
pub use context::{Context, ContextDesc, DeviceInfo};
pub use error::{GpuError, Result};
