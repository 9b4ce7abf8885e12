//! fiblet-viewer: the desktop viewer of tractograms. A winit window with an egui interface;
//! the picture comes from fiblet-gpu (every fiber drawn from compressed fiblets, shaded from
//! the G-buffer), egui is painted on the same Vulkan device.
//!
//! [`run`] opens the window on the files of [`ViewOptions`] (the built-in synthetic
//! tractogram when there are none), applies the options (camera, backend, shading, cuts,
//! criteria) and, for scripting, saves a screenshot of the first fully drawn frame and exits.
//! [`display_available`] says whether a window can be opened at all; the `fiblet` command
//! falls back to a headless picture where it cannot.

#![forbid(unsafe_code)]

mod app;
pub mod bench;
pub mod camera;
mod files;
pub mod loading;
mod overlay_textures;
pub mod scene;
mod ui;

use std::path::PathBuf;

use fiblet_gpu::backend::Backend;
use fiblet_gpu::interact::Cut;
use fiblet_gpu::raster::Culling;

pub use scene::{ColourSource, Filters, Look, Shading};

/// Everything `fiblet view` can ask of the window from the command line.
#[derive(Clone, Debug)]
pub struct ViewOptions {
    /// Tractograms to open (tck, trk, vtk, trx, fft, fiblet); none: the synthetic demo.
    pub files: Vec<PathBuf>,
    /// Window size in pixels.
    pub size: (u32, u32),
    pub azimuth: f32,
    pub elevation: f32,
    pub zoom: f32,
    pub orthographic: bool,
    /// A camera JSON (`fiblet render --camera`'s or the viewer's own) to start from.
    pub camera: Option<PathBuf>,
    /// None: the fastest backend on the device.
    pub backend: Option<Backend>,
    pub culling: Culling,
    /// The look of every tractogram opened.
    pub look: Look,
    pub filters: Filters,
    pub cuts: Vec<Cut>,
    /// Fibers to select in the first tractogram (0-based).
    pub select: Vec<u32>,
    /// Save the first fully drawn frame here (PNG), at `screenshot_size` or the window's.
    pub screenshot: Option<PathBuf>,
    pub screenshot_size: Option<(u32, u32)>,
    /// Also save the camera of that frame as JSON.
    pub save_camera: Option<PathBuf>,
    /// Pick pixel (x, y) of the first fully drawn frame and print what it hits on standard
    /// output as JSON.
    pub pick: Option<(u32, u32)>,
    /// Close once the screenshot and pick are done.
    pub exit: bool,
    /// Show the side panel at start (it can be shown and hidden from the overlay).
    pub panel: bool,
    /// Use the first Vulkan device whose name contains this.
    pub device: Option<String>,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            files: Vec::new(),
            size: (1280, 800),
            azimuth: 0.0,
            elevation: 0.0,
            zoom: 1.0,
            orthographic: false,
            camera: None,
            backend: None,
            culling: Culling::TwoPass,
            look: Look::default(),
            filters: Filters::default(),
            cuts: Vec::new(),
            select: Vec::new(),
            screenshot: None,
            screenshot_size: None,
            save_camera: None,
            pick: None,
            exit: false,
            panel: true,
            device: None,
        }
    }
}

/// Why the viewer could not run or stopped.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// No display to open a window on.
    #[error("no display to open a window on ({0})")]
    NoDisplay(String),
    #[error(transparent)]
    Gpu(#[from] fiblet_gpu::GpuError),
    /// A file given on the command line could not be opened (the window reports the others).
    #[error("{0}")]
    Input(String),
    #[error("writing {path}: {message}")]
    Output { path: PathBuf, message: String },
    #[error("the window system failed: {0}")]
    Window(String),
}

/// Whether a window can be opened here (an X11 or Wayland display on Linux).
pub fn display_available() -> bool {
    if cfg!(target_os = "linux") {
        std::env::var_os("DISPLAY").is_some_and(|d| !d.is_empty())
            || std::env::var_os("WAYLAND_DISPLAY").is_some_and(|d| !d.is_empty())
    } else {
        true
    }
}

/// Every click on a fiber prints what it hit as one line of JSON on standard output (the
/// tractogram, fiber index, length, properties, the point under the cursor), for scripts.
///
/// Opens the window and runs until it is closed (or, with `exit`, until the scripted
/// screenshot and pick are done).
pub fn run(options: ViewOptions) -> Result<(), ViewError> {
    if !display_available() {
        return Err(ViewError::NoDisplay(
            "neither DISPLAY nor WAYLAND_DISPLAY is set".into(),
        ));
    }
    app::run(options)
}
