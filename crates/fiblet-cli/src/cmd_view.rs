//! `fiblet view` and `fiblet demo`: the desktop viewer (crates/fiblet-viewer) with the render
//! options applied; where no display exists, one line says so and a headless turntable sheet
//! (eight views around the data) is written instead.

use std::path::PathBuf;

use fiblet_gpu::colormap::ColorMap;
use fiblet_gpu::criteria::Compare;
use fiblet_viewer::{ColourSource, Filters, Look, Shading, ViewError, ViewOptions};

use crate::cli_error::CliError;
use crate::cmd_render::{parse_culling, parse_pipeline, parse_size};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Tractograms (tck, trk, vtk, trx, fft, fiblet); none opens the built-in synthetic demo.
    pub files: Vec<PathBuf>,
    /// Window size, WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x800")]
    pub size: String,
    /// Camera angle around the superior axis, degrees (0: seen from the left).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub azimuth: f32,
    /// Camera angle above the axial plane, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub elevation: f32,
    /// Magnification (1: the whole tractogram fits the view).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    pub zoom: f32,
    /// Orthographic view instead of perspective.
    #[arg(long)]
    pub orthographic: bool,
    /// Start from this camera (the JSON of `render --camera` or of the viewer).
    #[arg(long = "camera")]
    pub camera: Option<PathBuf>,
    #[command(flatten)]
    pub look: crate::look::LookArgs,
    #[command(flatten)]
    pub select: crate::look::SelectArgs,
    /// auto (the fastest on the device), compute, mesh or mesh-serial.
    #[arg(long, default_value = "auto")]
    pub pipeline: String,
    /// none, frustum, two-pass or paper.
    #[arg(long, default_value = "two-pass")]
    pub culling: String,
    /// Save the first fully drawn frame (every file opened) as a PNG.
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// Size of the screenshot, WIDTHxHEIGHT (rendered offscreen; default: the window's).
    #[arg(long = "screenshot-size")]
    pub screenshot_size: Option<String>,
    /// Save the camera of that frame as JSON.
    #[arg(long = "save-camera")]
    pub save_camera: Option<PathBuf>,
    /// Print what pixel X,Y of that frame shows, as JSON on standard output.
    #[arg(long)]
    pub pick: Option<String>,
    /// Close the window once the screenshot and pick are done.
    #[arg(long)]
    pub exit: bool,
    /// The side panel at start: on or off (the overlay's button shows it again).
    #[arg(long, default_value = "on", value_parser = crate::cmd_render::on_off, action = clap::ArgAction::Set)]
    pub panel: bool,
    /// Use the first Vulkan device whose name contains this.
    #[arg(long)]
    pub device: Option<String>,
    /// Overwrite an existing screenshot or camera file.
    #[arg(short, long)]
    pub force: bool,
}

fn look(args: &crate::look::LookArgs) -> Result<Look, CliError> {
    let shading = Shading::parse(&args.shading).ok_or_else(|| {
        CliError::usage(format!(
            "--shading {:?}: expected illuminated, orientation, endpoints, fiber, solid or colormap",
            args.shading
        ))
    })?;
    let colormap = ColorMap::parse(&args.colormap).ok_or_else(|| {
        CliError::usage(format!(
            "--colormap {:?}: expected viridis, magma, grey or coolwarm",
            args.colormap
        ))
    })?;
    let colour_by = match args.color_by.as_deref() {
        None | Some("length") => ColourSource::Length,
        Some("distance") => ColourSource::Distance,
        Some(p) => ColourSource::Property(p.to_string()),
    };
    let range = match &args.range {
        Some(r) => {
            let v: Vec<f32> = r.split(',').filter_map(|t| t.trim().parse().ok()).collect();
            if v.len() != 2 {
                return Err(CliError::usage(format!("--range {r:?}: expected A,B")));
            }
            Some((v[0], v[1]))
        }
        None => None,
    };
    if args.distance_to.is_some() || args.x_ray {
        return Err(CliError::usage(
            "--distance-to and --x-ray are render options the viewer does not take yet",
        ));
    }
    Ok(Look {
        shading,
        colormap,
        colour_by,
        range,
        reversed: args.reverse,
        options: args.options()?,
    })
}

fn filters(select: &crate::look::SelectArgs) -> Result<Filters, CliError> {
    if select.near.len() > 1 || select.where_.len() > 1 || !select.through.is_empty() {
        return Err(CliError::usage(
            "the viewer takes one --near and one --where (and no --through); render takes more",
        ));
    }
    let near = match select.near.first() {
        Some(s) => {
            let v: Vec<f32> = s.split(',').filter_map(|t| t.trim().parse().ok()).collect();
            if v.len() != 4 || v[3] <= 0.0 {
                return Err(CliError::usage(format!("--near {s:?}: expected X,Y,Z,R")));
            }
            Some(([v[0], v[1], v[2]], v[3]))
        }
        None => None,
    };
    let property = match select.where_.first() {
        Some(s) => Some(
            Compare::parse_condition(s)
                .ok_or_else(|| CliError::usage(format!("--where {s:?}: expected PROP>=V")))?,
        ),
        None => None,
    };
    Ok(Filters {
        min_length: select.min_length,
        max_length: select.max_length,
        near,
        property,
    })
}

fn options(args: &Args) -> Result<ViewOptions, CliError> {
    let backend = match args.pipeline.trim() {
        "auto" => None,
        p => {
            let b = parse_pipeline(p)?;
            if !b.draws_fiblets() {
                return Err(CliError::usage(
                    "--pipeline lines: the viewer draws fiblets (compute, mesh or mesh-serial)",
                ));
            }
            Some(b)
        }
    };
    let select: Vec<u32> = match &args.look.select {
        Some(s) => crate::look::parse_ids(s, usize::MAX)?,
        None => Vec::new(),
    };
    let pick = match &args.pick {
        Some(p) => {
            let v: Vec<u32> = p.split(',').filter_map(|t| t.trim().parse().ok()).collect();
            if v.len() != 2 {
                return Err(CliError::usage(format!("--pick {p:?}: expected X,Y")));
            }
            Some((v[0], v[1]))
        }
        None => None,
    };
    Ok(ViewOptions {
        files: args.files.clone(),
        size: parse_size(&args.size)?,
        azimuth: args.azimuth,
        elevation: args.elevation,
        zoom: args.zoom,
        orthographic: args.orthographic,
        camera: args.camera.clone(),
        backend,
        culling: parse_culling(&args.culling)?,
        look: look(&args.look)?,
        filters: filters(&args.select)?,
        cuts: args.select.cuts()?,
        select,
        screenshot: args.screenshot.clone(),
        screenshot_size: args
            .screenshot_size
            .as_deref()
            .map(parse_size)
            .transpose()?,
        save_camera: args.save_camera.clone(),
        pick,
        exit: args.exit,
        panel: args.panel,
        device: args.device.clone(),
    })
}

/// Where no window can open: eight views around the data in one PNG.
fn headless_sheet(args: &Args) -> Result<(), CliError> {
    let out = args
        .screenshot
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join("fiblet-turntable.png"));
    let (tw, th) = (480u32, 360u32);
    let (cols, rows) = (4u32, 2u32);
    let mut sheet = vec![0u8; (tw * cols * th * rows * 4) as usize];
    let input = match args.files.as_slice() {
        [] => None,
        [one] => Some(one.clone()),
        _ => {
            return Err(CliError::usage(
                "without a display, view draws one tractogram (give one file)",
            ))
        }
    };
    for k in 0..cols * rows {
        let render = crate::cmd_render::Args {
            input: input.clone(),
            output: out.clone(),
            size: format!("{tw}x{th}"),
            azimuth: args.azimuth + 45.0 * k as f32,
            elevation: args.elevation.max(10.0),
            zoom: args.zoom,
            look: args.look.clone(),
            select: args.select.clone(),
            pipeline: args.pipeline.clone(),
            culling: "frustum".into(),
            lod: false,
            ids: None,
            camera: None,
            device: args.device.clone(),
            force: true,
        };
        let look = args.look.options()?;
        let d = crate::cmd_render::draw(&render, false)?;
        let shader =
            fiblet_gpu::shade::Shader::new(&d.ctx, tw, th).map_err(crate::cmd_render::gpu_error)?;
        let rgba = shader
            .shade(
                &d.renderer.gbuffer,
                &d.camera,
                &look,
                d.interaction.as_ref(),
            )
            .map_err(crate::cmd_render::gpu_error)?;
        let (cx, cy) = (k % cols, k / cols);
        for y in 0..th {
            let src = (y * tw * 4) as usize;
            let dst = (((cy * th + y) * tw * cols + cx * tw) * 4) as usize;
            sheet[dst..dst + (tw * 4) as usize]
                .copy_from_slice(&rgba[src..src + (tw * 4) as usize]);
        }
    }
    let png = fiblet_gpu::shade::encode_png(tw * cols, th * rows, &sheet)
        .map_err(crate::cmd_render::gpu_error)?;
    crate::outputs::write_bytes(&out, &png)?;
    eprintln!(
        "fiblet: no display, so no window; wrote a turntable of 8 views to {}",
        out.display()
    );
    Ok(())
}

pub fn run(args: Args) -> Result<(), CliError> {
    let options = options(&args)?;
    for path in [&args.screenshot, &args.save_camera].into_iter().flatten() {
        if path.exists() && !args.force {
            return Err(CliError::usage(format!(
                "{} exists; pass -f to overwrite",
                path.display()
            )));
        }
    }
    if !fiblet_viewer::display_available() {
        return headless_sheet(&args);
    }
    // the window saves screenshots as they are asked for, not when it closes
    fiblet_format::output::commit_deferred().map_err(CliError::environment)?;
    fiblet_viewer::run(options).map_err(|e| match e {
        ViewError::Input(m) => CliError::bad_input(anyhow::anyhow!(m)),
        ViewError::Gpu(g) => crate::cmd_render::gpu_error(g),
        other => CliError::environment(other),
    })
}

/// `fiblet demo`: the viewer on the built-in synthetic tractogram.
pub fn demo(mut args: Args) -> Result<(), CliError> {
    args.files.clear();
    run(args)
}
