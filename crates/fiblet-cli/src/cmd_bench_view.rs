//! `fiblet bench view`: the viewer's window frame (raster, shading, blit, egui), offscreen,
//! against `bench render`'s frame on the same scene, card and run. A benchmark, not a test.

use std::path::PathBuf;

use fiblet_viewer::bench::{median_after_first, BenchOptions};

use crate::cli_error::CliError;
use crate::cmd_render::{parse_culling, parse_size, write_file};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A .fiblet (make one with `fiblet synth`).
    pub input: PathBuf,
    #[arg(long, default_value_t = 315)]
    pub frames: u32,
    /// Degrees the camera turns per frame.
    #[arg(long, default_value_t = 1.14)]
    pub step_deg: f32,
    #[arg(long, default_value = "1920x1080")]
    pub size: String,
    #[arg(long, default_value_t = 10.0, allow_hyphen_values = true)]
    pub elevation: f32,
    #[arg(long, default_value = "two-pass")]
    pub culling: String,
    #[arg(long)]
    pub device: Option<String>,
    /// Writes every frame's times as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(short, long)]
    pub force: bool,
}

pub fn run(args: Args) -> Result<(), CliError> {
    if args.frames < 2 {
        return Err(CliError::usage("--frames must be at least 2"));
    }
    let options = BenchOptions {
        frames: args.frames,
        step_deg: args.step_deg,
        size: parse_size(&args.size)?,
        elevation: args.elevation,
        culling: parse_culling(&args.culling)?,
        device: args.device.clone(),
    };
    let r = fiblet_viewer::bench::run(&args.input, &options).map_err(|e| match e {
        fiblet_viewer::ViewError::Input(m) => CliError::bad_input(anyhow::anyhow!(m)),
        fiblet_viewer::ViewError::Gpu(g) => crate::cmd_render::gpu_error(g),
        other => CliError::environment(other),
    })?;
    let (v, b) = (
        median_after_first(&r.viewer_ms),
        median_after_first(&r.render_ms),
    );
    println!(
        "{} segments, {}, {} frames at {}° on {}, {} culling",
        r.segments, args.size, args.frames, args.step_deg, r.device, args.culling
    );
    println!("frame                                        median ms (after the first)");
    println!("bench render (raster)                        {b:10.3}");
    println!("viewer window (raster+shading+blit+egui)     {v:10.3}");
    println!(
        "difference                                   {:10.3}",
        v - b
    );
    if let Some(path) = &args.json {
        let report = serde_json::json!({
            "device": r.device,
            "segments": r.segments,
            "size": args.size,
            "frames": args.frames,
            "culling": args.culling,
            "median_after_first_ms": { "render": b, "viewer": v },
            "viewer_ms": r.viewer_ms,
            "render_ms": r.render_ms,
        });
        write_file(path, report.to_string().as_bytes(), args.force)?;
    }
    Ok(())
}
