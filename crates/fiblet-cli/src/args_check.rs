//! Checks of option values and outputs that run before a command does any work: an invalid
//! value is a usage error (exit 1) naming the option, never a silently odd result.

use std::path::Path;

use crate::cli_error::CliError;
use crate::cmd_render;

/// The largest image side `render` makes (Vulkan devices give at least 4096; lavapipe and most
/// desktop GPUs 16384 or more).
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// `value` must be a finite number.
pub fn finite(option: &str, value: f32) -> Result<(), CliError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(CliError::usage(format!(
            "{option} {value}: give a finite number"
        )))
    }
}

/// `value` must be a finite number above zero.
pub fn positive(option: &str, value: f32) -> Result<(), CliError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(CliError::usage(format!(
            "{option} {value}: give a finite number above 0"
        )))
    }
}

/// `WIDTHxHEIGHT`, each side from 1 to [`MAX_IMAGE_SIDE`].
pub fn image_size(s: &str) -> Result<(u32, u32), CliError> {
    let bad = || {
        CliError::usage(format!(
            "--size {s:?}: expected WIDTHxHEIGHT, e.g. 1920x1080"
        ))
    };
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if w == 0 || h == 0 {
        return Err(CliError::usage(format!(
            "--size {s}: width and height must be at least 1 pixel"
        )));
    }
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(CliError::usage(format!(
            "--size {s}: at most {MAX_IMAGE_SIDE} pixels a side (the image size limit)"
        )));
    }
    Ok((w, h))
}

/// Whether `path` ends in `.png` (any case).
fn is_png(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
}

/// An input file, checked the same way by every command: missing or a folder (other than a
/// TRX directory) is bad input (exit 2), an extension we do not read a usage error (exit 1).
pub fn input(path: &Path) -> Result<(), CliError> {
    if crate::stdio::is_std(path) {
        // the commands that read standard input replace `-` before this check
        return Err(CliError::usage(
            "-: standard input is not supported here (convert, info and compare read a .tck \
             from it); give a file name",
        ));
    }
    if !path.exists() {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "{}: no such file",
            path.display()
        )));
    }
    let format = fiblet_format::Format::from_path(path);
    if path.is_dir() && format != Some(fiblet_format::Format::Trx) {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "{} is a folder, not a tractogram file",
            path.display()
        )));
    }
    if format.is_none() {
        return Err(CliError::usage(format!(
            "input {}: unknown extension (expected .tck, .trk, .vtk, .trx, .fiblet, \
             .fiblet.zst or .fft)",
            path.display()
        )));
    }
    Ok(())
}

/// The values of `render`'s camera and image options, checked before any input is read.
pub fn render_values(args: &cmd_render::Args) -> Result<(), CliError> {
    if let Some(p) = &args.input {
        input(p)?;
    }
    image_size(&args.size)?;
    if args.pipeline.trim() == "lines" && args.culling.trim() != "frustum" {
        return Err(CliError::usage(format!(
            "--culling {} does not apply to --pipeline lines (float32 strips are drawn whole; \
             culling is for the fiblet pipelines: mesh, mesh-serial, compute)",
            args.culling.trim()
        )));
    }
    positive("--zoom", args.zoom)?;
    finite("--azimuth", args.azimuth)?;
    finite("--elevation", args.elevation)
}

/// Everything `render` can check before it reads its input or opens a device.
pub fn render_outputs(args: &cmd_render::Args) -> Result<(), CliError> {
    render_values(args)?;
    if !is_png(&args.output) && !crate::stdio::is_std(&args.output) {
        return Err(CliError::usage(format!(
            "output {}: render writes PNG images; give a .png name",
            args.output.display()
        )));
    }
    let mut outs = vec![("output", args.output.as_path())];
    if let Some(p) = &args.ids {
        outs.push(("--ids", p.as_path()));
    }
    if let Some(p) = &args.camera {
        outs.push(("--camera", p.as_path()));
    }
    let inputs: Vec<&Path> = args.input.as_deref().into_iter().collect();
    crate::outputs::check(&outs, &inputs, args.force)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_numbers() {
        assert_eq!(image_size("640x480").ok(), Some((640, 480)));
        for bad in ["0x0", "0x10", "10x0", "16385x10", "axb", "10"] {
            assert!(image_size(bad).is_err(), "{bad}");
        }
        for bad in [0.0, -2.0, f32::NAN, f32::INFINITY] {
            assert!(positive("--zoom", bad).is_err(), "{bad}");
        }
        assert!(positive("--zoom", 0.5).is_ok());
        assert!(finite("--azimuth", -30.0).is_ok());
        assert!(finite("--azimuth", f32::NAN).is_err());
    }
}
