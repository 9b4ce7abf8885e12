//! Which backend draws a fiblet scene, and the default for the device at hand.
//!
//! Both fiblet backends fill the same G-buffer, so every shading, cut, criterion and pick works
//! whichever draws; they differ in speed. Measured (BENCHMARKS.md): on the H100 and H200 the
//! compute rasterizer draws 2.57 G segments in 13–18 ms a frame where the task + mesh pipeline
//! is capped near 1 G segments/s by the card's graphics stages; on lavapipe (`fiblet bench
//! render`, the built-in tractogram) compute is faster too. Compute needs 64-bit buffer atomics;
//! a device without them gets the mesh pipeline, or the float32 lines without mesh shaders.

use crate::context::DeviceInfo;
use crate::raster::{Culling, PipelineKind};

/// A pipeline: one of the hardware-raster ones or the compute rasterizer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Backend {
    Raster(PipelineKind),
    Compute,
}

impl Backend {
    /// Every backend, fastest first on the cards we measured.
    pub const ALL: [Backend; 4] = [
        Backend::Compute,
        Backend::Raster(PipelineKind::Mesh),
        Backend::Raster(PipelineKind::MeshSerial),
        Backend::Raster(PipelineKind::Lines),
    ];

    pub fn name(self) -> &'static str {
        match self {
            Backend::Raster(k) => k.name(),
            Backend::Compute => "compute",
        }
    }

    /// `compute`, `mesh`, `mesh-serial` or `lines`.
    pub fn parse(s: &str) -> Option<Backend> {
        match s.trim() {
            "compute" => Some(Backend::Compute),
            other => PipelineKind::parse(other).map(Backend::Raster),
        }
    }

    /// Whether this backend draws fiblets (and so has cuts, criteria and per-fiber colours).
    pub fn draws_fiblets(self) -> bool {
        self != Backend::Raster(PipelineKind::Lines)
    }

    /// Whether `device` can run this backend.
    pub fn available_on(self, device: &DeviceInfo) -> bool {
        match self {
            Backend::Compute => device.buffer_int64_atomics,
            Backend::Raster(PipelineKind::Lines) => true,
            Backend::Raster(_) => device.mesh_shader,
        }
    }

    /// The fastest fiblet backend `device` has (see the module note), else the lines.
    pub fn fastest_for(device: &DeviceInfo) -> Backend {
        Backend::ALL
            .into_iter()
            .find(|b| b.available_on(device))
            .unwrap_or(Backend::Raster(PipelineKind::Lines))
    }
}

impl Culling {
    /// Every scheme, in the order a menu lists them.
    pub const ALL: [Culling; 4] = [
        Culling::None,
        Culling::Frustum,
        Culling::TwoPass,
        Culling::Paper,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Culling::None => "none",
            Culling::Frustum => "frustum",
            Culling::TwoPass => "two-pass",
            Culling::Paper => "paper",
        }
    }

    /// `none`, `frustum`, `two-pass` or `paper`.
    pub fn parse(s: &str) -> Option<Culling> {
        Culling::ALL.into_iter().find(|c| c.name() == s.trim())
    }
}
