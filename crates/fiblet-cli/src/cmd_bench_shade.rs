//! `fiblet bench shade`: what the shading effects, a criterion and a cut cost, on the compute
//! backend over the paper's rotating camera. Benchmarks, not tests.
//!
//! Three orbits with two-pass culling: every fiber; a restrictive criterion (the longest tenth
//! of the fibers, lengths from the fiber table); two restrictive cuts (a 40 mm cube kept at the
//! centre, and a 10 mm axial slab, which the orbit sees nearly edge-on). After each frame of the first orbit the G-buffer is shaded with every effect
//! set in turn, each between its own timestamps. Medians over the frames after the first.

use std::path::PathBuf;

use fiblet_gpu::camera::Camera;
use fiblet_gpu::compute::{ComputeRasterizer, Culling};
use fiblet_gpu::gbuffer::GBuffer;
use fiblet_gpu::interact::{Cut, CutShape, Remove};
use fiblet_gpu::shade::{ShadeOptions, Shader};

use crate::cli_error::CliError;
use crate::cmd_render::{gpu_error, load_source, open_device, parse_size, write_file, Source};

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
    #[arg(long)]
    pub device: Option<String>,
    /// Writes the results as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(short, long)]
    pub force: bool,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(args: Args) -> Result<(), CliError> {
    let (width, height) = parse_size(&args.size)?;
    if args.frames < 2 {
        return Err(CliError::usage("--frames must be at least 2"));
    }
    let Source::Fiblets(enc) = load_source(Some(&args.input), false)? else {
        return Err(CliError::usage("bench shade reads a .fiblet"));
    };
    let fibers = enc.fibers().into_owned();
    let ctx = open_device(args.device.as_deref())?;
    let gbuffer = GBuffer::new(&ctx, width, height).map_err(gpu_error)?;
    let shader = Shader::new(&ctx, width, height).map_err(gpu_error)?;
    let scene = crate::cmd_render::upload(&enc, &ctx, gbuffer.bytes())?;
    let scale = enc.header().box_transform.scale_mm;
    let lengths: Vec<f32> = fibers
        .iter()
        .map(|f| f.point_count.saturating_sub(1) as f32 * f.step * scale)
        .collect();
    drop(enc);
    let mut sorted = lengths.clone();
    sorted.sort_by(f32::total_cmp);
    let p90 = sorted.get(sorted.len() * 9 / 10).copied().unwrap_or(0.0);
    let (lo, hi) = scene.bounds;
    let cz = (lo[2] + hi[2]) * 0.5;
    let base = ShadeOptions::default();
    let effects: Vec<(&str, ShadeOptions)> = vec![
        ("orientation", base),
        (
            "illuminated",
            ShadeOptions {
                lighting: true,
                ..base
            },
        ),
        ("ssao", ShadeOptions { ssao: true, ..base }),
        ("fxaa", ShadeOptions { fxaa: true, ..base }),
        (
            "depth-cue",
            ShadeOptions {
                depth_cue: true,
                ..base
            },
        ),
        (
            "illuminated+ssao+fxaa",
            ShadeOptions {
                lighting: true,
                ssao: true,
                fxaa: true,
                ..base
            },
        ),
    ];
    let mut rasterizer = ComputeRasterizer::new(&ctx, &scene, &gbuffer).map_err(gpu_error)?;
    let mut report = serde_json::Map::new();
    report.insert("device".into(), ctx.info.name.clone().into());
    report.insert("size".into(), args.size.clone().into());
    report.insert("segments".into(), scene.segment_count.into());
    report.insert("frames".into(), args.frames.into());
    println!(
        "{} segments, {}×{}, {} frames at {}° on {}",
        scene.segment_count, width, height, args.frames, args.step_deg, ctx.info.name
    );
    let c = [0, 1, 2].map(|k| (lo[k] + hi[k]) * 0.5);
    let runs: [(&str, Vec<Cut>, bool); 4] = [
        ("all fibers", Vec::new(), false),
        ("length >= p90 (a tenth of the fibers)", Vec::new(), true),
        (
            "40 mm cube kept at the centre",
            vec![Cut::new(
                CutShape::aabb(c.map(|v| v - 20.0), c.map(|v| v + 20.0)),
                Remove::Outside,
            )],
            false,
        ),
        (
            "10 mm axial slab",
            vec![Cut::new(
                CutShape::Slab {
                    normal: [0.0, 0.0, 1.0],
                    offset: -cz,
                    half_width: 5.0,
                },
                Remove::Outside,
            )],
            false,
        ),
    ];
    for (name, cuts, criterion) in runs {
        let i = rasterizer.interaction_mut();
        i.set_cuts(&cuts).map_err(gpu_error)?;
        let states: Vec<u32> = lengths
            .iter()
            .map(|&l| u32::from(criterion && l < p90) * fiblet_gpu::interact::FIBER_HIDDEN)
            .collect();
        i.set_states(&states).map_err(gpu_error)?;
        rasterizer.forget_previous_frame();
        let mut raster_ms = Vec::new();
        let mut segments = Vec::new();
        let mut shade_ms: Vec<Vec<f64>> = vec![Vec::new(); effects.len()];
        for k in 0..args.frames {
            let cam = Camera::orbit(
                lo,
                hi,
                width,
                height,
                k as f32 * args.step_deg,
                args.elevation,
                1.0,
            );
            let f = rasterizer
                .render_camera(&scene, &gbuffer, &cam, Culling::TwoPass)
                .map_err(gpu_error)?;
            if k == 0 {
                continue;
            }
            raster_ms.push(f.gpu_ms);
            segments.push(f.counters.segments as f64);
            if !criterion && cuts.is_empty() {
                for (slot, (_, look)) in shade_ms.iter_mut().zip(&effects) {
                    let ms = shader
                        .shade_timed(&gbuffer, &cam, look, Some(rasterizer.interaction()))
                        .map_err(gpu_error)?;
                    slot.push(ms);
                }
            }
        }
        let r = median(&mut raster_ms);
        let seg = median(&mut segments);
        println!("{name}: raster {r:.3} ms median, {seg:.0} segments drawn");
        let mut entry = serde_json::Map::new();
        entry.insert("raster_ms_median".into(), r.into());
        entry.insert("segments_median".into(), seg.into());
        if !criterion && cuts.is_empty() {
            let mut sh = serde_json::Map::new();
            let plain = median(&mut shade_ms[0].clone());
            for ((effect, _), v) in effects.iter().zip(shade_ms.iter_mut()) {
                let m = median(v);
                println!(
                    "  shading {effect}: {m:.3} ms median ({:+.3} ms over orientation)",
                    m - plain
                );
                sh.insert((*effect).into(), m.into());
            }
            entry.insert("shade_ms_median".into(), sh.into());
        }
        report.insert(name.into(), entry.into());
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&serde_json::Value::Object(report))
            .map_err(|e| CliError::environment(anyhow::anyhow!("JSON: {e}")))?;
        write_file(path, text.as_bytes(), args.force)?;
    }
    Ok(())
}
