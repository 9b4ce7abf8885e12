//! `fiblet pick`: the fiber under a pixel of the frame `render` would draw with the same
//! options: its index (0-based), length, per-streamline properties and nearest point in mm.

use std::path::PathBuf;

use crate::cli_error::CliError;
use crate::cmd_render::{self, gpu_error};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Tractogram (any format; none: the built-in synthetic one).
    pub input: Option<PathBuf>,
    /// Pixel PX,PY (0-based, rows from the top) of a frame of --size.
    #[arg(long)]
    pub at: String,
    #[arg(long, default_value = "1920x1080")]
    pub size: String,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub azimuth: f32,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub elevation: f32,
    #[arg(long, default_value_t = 1.0)]
    pub zoom: f32,
    /// mesh or compute.
    #[arg(long, default_value = "compute")]
    pub pipeline: String,
    #[arg(long, default_value = "frustum")]
    pub culling: String,
    #[command(flatten)]
    pub select: crate::look::SelectArgs,
    #[arg(long)]
    pub device: Option<String>,
    /// Prints JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<(), CliError> {
    let (px, py) = args
        .at
        .split_once(',')
        .and_then(|(x, y)| Some((x.trim().parse::<u32>().ok()?, y.trim().parse::<u32>().ok()?)))
        .ok_or_else(|| CliError::usage(format!("--at {:?}: expected PX,PY", args.at)))?;
    let (w, h) = cmd_render::parse_size(&args.size)?;
    if px >= w || py >= h {
        return Err(CliError::usage(format!(
            "--at {px},{py} lies outside the {w}×{h} frame"
        )));
    }
    let render = cmd_render::Args {
        input: args.input.clone(),
        output: PathBuf::new(),
        size: args.size.clone(),
        azimuth: args.azimuth,
        elevation: args.elevation,
        zoom: args.zoom,
        look: crate::look::LookArgs::plain(),
        select: args.select.clone(),
        pipeline: args.pipeline.clone(),
        culling: args.culling.clone(),
        lod: false,
        ids: None,
        camera: None,
        device: args.device.clone(),
        force: false,
    };
    let d = cmd_render::draw(&render, true)?;
    let ids = d.renderer.gbuffer.read_fiber_ids().map_err(gpu_error)?;
    let depth = d.renderer.gbuffer.read_depth().map_err(gpu_error)?;
    let t = d
        .host
        .as_ref()
        .ok_or_else(|| CliError::usage("picking needs the decoded tractogram"))?;
    let hit = fiblet_gpu::pick::pick(&d.camera, &ids, &depth, px, py, &t.points, &t.offsets);
    let Some(p) = hit else {
        if args.json {
            println!("{{\"fiber\": null}}");
        } else {
            println!("no fiber at {px},{py}");
        }
        return Ok(());
    };
    let f = p.fiber as usize;
    let (a, b) = (t.offsets[f] as usize, t.offsets[f + 1] as usize);
    let length = fiblet_gpu::criteria::fiber_lengths(&t.points[a..b], &[0, (b - a) as u64])[0];
    let props: Vec<(String, Vec<f32>)> = t
        .streamline_data
        .iter()
        .map(|d| {
            (
                d.name.clone(),
                d.data[f * d.columns..(f + 1) * d.columns].to_vec(),
            )
        })
        .collect();
    if args.json {
        let v = serde_json::json!({
            "fiber": p.fiber,
            "points": b - a,
            "length_mm": length,
            "pixel_point_mm": p.surface_mm,
            "nearest_point": p.nearest_point,
            "nearest_point_mm": p.nearest_mm,
            "properties": props.iter().map(|(n, v)| (n.clone(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
        });
        println!("{v}");
    } else {
        println!("fiber {} ({} points, {length:.2} mm)", p.fiber, b - a);
        println!(
            "nearest point {} at {:.3}, {:.3}, {:.3} mm",
            p.nearest_point, p.nearest_mm[0], p.nearest_mm[1], p.nearest_mm[2]
        );
        for (n, v) in props {
            println!("{n}: {v:?}");
        }
    }
    Ok(())
}
