//! The crate's error type: whose fault a failure is, and what to do about it.

use ash::vk;

/// Everything that can go wrong between the tractogram and the image.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// The Vulkan loader library (libvulkan.so.1) is missing.
    #[error(
        "no Vulkan loader found ({0}); install `libvulkan1` plus a driver: \
         `mesa-vulkan-drivers` (lavapipe, CPU) or the NVIDIA driver"
    )]
    NoLoader(String),
    /// The loader works but reports no usable device.
    #[error(
        "no Vulkan device found; install a driver: `mesa-vulkan-drivers` (lavapipe, CPU) \
         or the NVIDIA driver"
    )]
    NoDevice,
    /// `--device NAME` matched nothing.
    #[error("no Vulkan device named like {wanted:?}; available: {available:?}")]
    DeviceNotFound {
        wanted: String,
        available: Vec<String>,
    },
    /// The device lacks a feature a pipeline needs.
    #[error("device {device:?} lacks {feature}")]
    MissingFeature { device: String, feature: String },
    /// A Vulkan call failed.
    #[error("{call} failed: {result}")]
    Vulkan {
        call: &'static str,
        result: vk::Result,
    },
    /// Device memory allocation failed.
    #[error("allocating {what}: {source}")]
    Alloc {
        what: String,
        source: gpu_allocator::AllocationError,
    },
    /// The scene does not fit the device's memory.
    #[error(
        "{what} needs {needed} bytes of device memory but the device has {budget} bytes \
         (after render targets); render a subset or use a larger GPU"
    )]
    OverBudget {
        what: String,
        needed: u64,
        budget: u64,
    },
    /// The validation layers reported problems (only with FIBLET_VALIDATION=1).
    #[error("Vulkan validation reported {} message(s): {}", .0.len(), .0.join(" | "))]
    Validation(Vec<String>),
    /// A caller passed something inconsistent (API misuse, not bad data).
    #[error("invalid parameter: {0}")]
    Parameter(String),
    /// The tractogram could not be turned into GPU data.
    #[error("scene: {0}")]
    Scene(String),
}

impl GpuError {
    /// The device was lost (driver reset, GPU fault): everything on it must be made again.
    pub fn is_device_lost(&self) -> bool {
        matches!(
            self,
            GpuError::Vulkan {
                result: vk::Result::ERROR_DEVICE_LOST,
                ..
            }
        )
    }

    /// Wraps a `vk::Result` from the named call.
    pub fn vk(call: &'static str) -> impl FnOnce(vk::Result) -> GpuError {
        move |result| GpuError::Vulkan { call, result }
    }
}

pub type Result<T, E = GpuError> = std::result::Result<T, E>;
