//! `fiblet bench render`: the paper's protocol (a camera turning a fixed step per frame around
//! the tractogram), GPU timestamp time per frame and culling counters for each pipeline, as a
//! table and as JSON. Not a test: numbers depend on the machine.

use std::path::PathBuf;
use std::time::Instant;

use fiblet_gpu::backend::Backend;
use fiblet_gpu::camera::Camera;
use fiblet_gpu::compute::{ComputeRasterizer, Decode};
use fiblet_gpu::raster::{Culling, FrameStats, MeshOptions, PipelineKind, Renderer};
use fiblet_gpu::scene::{FibletScene, LinesScene};
use serde_json::json;

use crate::cli_error::CliError;
use crate::cmd_render::{
    bounds, compress, gpu_error, ids_bytes, load, load_source, on_off, open_device, parse_culling,
    parse_pipeline, parse_size, write_file, Source,
};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Tractogram (tck, trk, vtk, trx, fiblet); none: the built-in demo, or `--synth-fibers`.
    pub input: Option<PathBuf>,
    /// Generate this many synthetic fibers instead (streamed through the encoder, so that
    /// billions of segments need no float32 copy unless `lines` is benchmarked).
    #[arg(long)]
    pub synth_fibers: Option<u64>,
    /// Step of the synthetic fibers, mm (the paper: 0.1).
    #[arg(long, default_value_t = 0.1)]
    pub synth_step: f64,
    /// Codec mode for compressing: paper or best.
    #[arg(long, default_value = "paper")]
    pub mode: String,
    #[arg(long, default_value_t = 315)]
    pub frames: u32,
    /// Camera rotation per frame, degrees (the paper: 1.14).
    #[arg(long, default_value_t = 1.14)]
    pub step_deg: f32,
    #[arg(long, default_value = "1920x1080")]
    pub size: String,
    #[arg(long, default_value_t = 10.0, allow_hyphen_values = true)]
    pub elevation: f32,
    #[arg(long, default_value_t = 1.0)]
    pub zoom: f32,
    /// Comma-separated pipelines: mesh, mesh-serial, lines, compute. `NAME=SCHEME+SCHEME`
    /// runs that pipeline with those culling schemes instead of `--culling`'s (for instance
    /// `mesh-serial=none`, whose culled frames would only repeat the mesh pipeline's counts).
    #[arg(long, default_value = "mesh,mesh-serial,lines,compute")]
    pub pipeline: String,
    /// Comma-separated culling schemes: frustum, none, two-pass, paper (lines never culls).
    #[arg(long, default_value = "none,frustum,paper,two-pass")]
    pub culling: String,
    /// Far level of detail for the fiblet pipelines (mesh, mesh-serial, compute): on or off.
    #[arg(long, default_value = "off", value_parser = on_off, action = clap::ArgAction::Set)]
    pub lod: bool,
    /// Wall-clock budget per (pipeline, culling) run, seconds; frames stop when it is spent.
    #[arg(long, default_value_t = 60.0)]
    pub max_seconds: f64,
    /// Frames every run draws even past `--max-seconds`: the paper's and two-pass culling start
    /// without a previous frame and decode everything in their first one, so a slow pipeline
    /// needs at least 2 for one steady frame (`median_after_first_ms`).
    #[arg(long, default_value_t = 1)]
    pub min_frames: u32,
    /// Write the results as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write every frame's fiber-id buffer here (`<pipeline>-<culling>-<frame>.u32`).
    #[arg(long)]
    pub dump_ids: Option<PathBuf>,
    /// Also count, for the mesh and compute pipelines, the pixels whose fiber id differs from
    /// the same pipeline without culling, every frame (each frame is drawn a second time,
    /// without culling, into a second G-buffer; frame times stay those of the culled draw).
    #[arg(long)]
    pub wrong_pixels: bool,
    /// Comma-separated decodes for the compute pipeline, each run in turn: lanes per fiblet
    /// (powers of two up to the subgroup width; 1 decodes one fiblet per lane), auto (the
    /// default: one fiblet a lane without occlusion culling, the whole subgroup with it) or
    /// adaptive (per batch, one lane a fiblet or the whole subgroup, whichever is cheaper).
    #[arg(long)]
    pub compute_lanes: Option<String>,
    /// Use the first Vulkan device whose name contains this.
    #[arg(long)]
    pub device: Option<String>,
    /// Overwrite existing outputs.
    #[arg(short, long)]
    pub force: bool,
}

/// The data to draw: fiblets always, float32 points when `lines` is benchmarked and they fit.
struct Data {
    encoded: fiblet_codec::Encoded,
    points: Option<(Vec<[f32; 3]>, Vec<u64>)>,
    lines_refused: Option<String>,
    bounds: ([f32; 3], [f32; 3]),
    segments: u64,
}

fn codec_params(mode: &str) -> Result<fiblet_codec::EncodeParams, CliError> {
    let mut p = match mode {
        "paper" => fiblet_codec::EncodeParams::paper(),
        "best" => fiblet_codec::EncodeParams::best(),
        other => {
            return Err(CliError::usage(format!(
                "--mode {other:?}: expected paper or best"
            )))
        }
    };
    p.irregular = fiblet_codec::Irregular::Encode;
    Ok(p)
}

fn synthesize(
    fibers: u64,
    step: f64,
    mode: &str,
    keep_points_up_to: u64,
) -> Result<Data, CliError> {
    let params = fiblet_synth::SynthParams::new(fibers, step);
    let env = fiblet_synth::envelope();
    let bx = fiblet_codec::BoxTransform::around(&[env.min, env.max]);
    let stream = match mode {
        "paper" => fiblet_codec::StreamParams::paper(bx, step as f32, params.max_angle_deg as f32),
        "best" => {
            let mut s = fiblet_codec::StreamParams::best(bx);
            s.irregular = fiblet_codec::Irregular::Encode;
            s
        }
        other => {
            return Err(CliError::usage(format!(
                "--mode {other:?}: expected paper or best"
            )))
        }
    };
    let mut encoder = fiblet_codec::Encoder::new(stream).map_err(CliError::environment)?;
    let mut blocks = Vec::new();
    let mut table = Vec::new();
    let mut report = fiblet_codec::EncodeReport::default();
    // reserved from the expected size, so that growing does not need twice the memory
    let expected_points =
        (fibers as f64 * (fiblet_synth::PAPER_MEAN_LENGTH_MM / step + 1.0) * 1.1) as u64;
    let mut points: Vec<[f32; 3]> = Vec::new();
    if keep_points_up_to > 0 && expected_points * 12 <= keep_points_up_to {
        points.reserve(expected_points as usize);
    }
    let mut offsets = vec![0u64];
    let mut keep = keep_points_up_to > 0;
    let mut refused = None;
    let mut segments = 0u64;
    let started = Instant::now();
    fiblet_synth::for_each_chunk_ordered(&params, 8192, Ok::<_, anyhow::Error>, |chunk| {
        let enc = encoder.encode_fibers(&chunk.points, &chunk.offsets, chunk.first_fiber)?;
        segments += chunk.segments();
        blocks.extend_from_slice(&enc.blocks);
        table.extend_from_slice(&enc.fibers);
        report.merge(&enc.report);
        if keep {
            if (points.len() + chunk.points.len()) as u64 * 12 > keep_points_up_to {
                keep = false;
                refused = Some(format!(
                    "float32 points exceed the device budget of {keep_points_up_to} bytes"
                ));
                points = Vec::new();
                offsets = vec![0];
            } else {
                let base = points.len() as u64;
                points.extend_from_slice(&chunk.points);
                offsets.extend(chunk.offsets[1..].iter().map(|o| o + base));
            }
        }
        Ok(())
    })
    .map_err(CliError::environment)?;
    eprintln!(
        "synthesized and encoded {fibers} fibers, {segments} segments in {:.1} s ({:.3} B/point)",
        started.elapsed().as_secs_f64(),
        report.bytes_per_point()
    );
    let header = encoder.header().clone();
    Ok(Data {
        encoded: fiblet_codec::Encoded {
            header,
            blocks,
            fibers: table,
            report,
        },
        points: keep.then_some((points, offsets)),
        lines_refused: refused,
        bounds: (env.min, env.max),
        segments,
    })
}

fn parse_cullings(list: &str) -> Result<Vec<Culling>, CliError> {
    list.split(',').map(parse_culling).collect()
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

pub fn run(args: Args) -> Result<(), CliError> {
    let (width, height) = parse_size(&args.size)?;
    let cullings = parse_cullings(&args.culling)?;
    let (kinds, culling_overrides): (Vec<Backend>, Vec<Option<Vec<Culling>>>) = args
        .pipeline
        .split(',')
        .map(|entry| match entry.split_once('=') {
            Some((name, schemes)) => Ok((
                parse_pipeline(name)?,
                Some(parse_cullings(&schemes.replace('+', ","))?),
            )),
            None => Ok((parse_pipeline(entry)?, None)),
        })
        .collect::<Result<Vec<_>, CliError>>()?
        .into_iter()
        .unzip();
    if args.frames == 0 {
        return Err(CliError::usage("--frames must be at least 1"));
    }
    if args.min_frames > args.frames {
        return Err(CliError::usage("--min-frames cannot exceed --frames"));
    }
    if let Some(j) = &args.json {
        if j.exists() && !args.force {
            return Err(CliError::usage(format!(
                "{} exists; pass -f to overwrite",
                j.display()
            )));
        }
    }
    let ctx = open_device(args.device.as_deref())?;
    let lod = args.lod;
    let mut renderer = Renderer::new(&ctx, width, height).map_err(gpu_error)?;
    renderer.set_far_lod(lod);
    let mut reference = if args.wrong_pixels {
        let mut r = Renderer::new(&ctx, width, height).map_err(gpu_error)?;
        r.set_far_lod(lod);
        Some(r)
    } else {
        None
    };
    let reference_bytes = reference.as_ref().map_or(0, |r| r.bytes());
    let budget = fiblet_gpu::scene::scene_budget(&ctx, renderer.bytes() + reference_bytes);
    let want_lines = kinds.contains(&Backend::Raster(PipelineKind::Lines));

    let data = match (args.synth_fibers, &args.input) {
        (Some(_), Some(_)) => {
            return Err(CliError::usage(
                "give either an input file or --synth-fibers, not both",
            ))
        }
        (Some(n), None) => synthesize(
            n,
            args.synth_step,
            &args.mode,
            if want_lines { budget } else { 0 },
        )?,
        // a .fiblet.zst is the .fiblet it holds
        (None, Some(path))
            if fiblet_format::Format::from_path(path) == Some(fiblet_format::Format::Fiblet) =>
        {
            // fiblets as stored; float32 points only when lines are measured
            let Source::Fiblets(fiblets) = load_source(Some(path), false)? else {
                unreachable!("load_source keeps a .fiblet compressed when not asked for points")
            };
            // Owned: the benchmark keeps the stream next to its float32 copy.
            let encoded = fiblet_codec::Encoded {
                header: fiblets.header().clone(),
                blocks: fiblets.blocks().into_owned(),
                fibers: fiblets.fibers().into_owned(),
                report: Default::default(),
            };
            drop(fiblets);
            let segments: u64 = encoded
                .fibers
                .iter()
                .map(|f| u64::from(f.point_count.saturating_sub(1)))
                .sum();
            let float_bytes = (segments + encoded.fibers.len() as u64) * 12;
            // Decoding float32 points that the card cannot hold would only exhaust host memory
            // (10 M fibers: 103 GB).
            let mut lines_refused = None;
            let points = if want_lines && float_bytes > budget {
                lines_refused = Some(format!(
                    "float32 points ({float_bytes} bytes) exceed the device budget of {budget} bytes"
                ));
                None
            } else if want_lines {
                match load_source(Some(path), true)? {
                    Source::Polylines(p, o, _) => Some((p, o)),
                    Source::Fiblets(_) => None,
                }
            } else {
                None
            };
            // Framed on the anchors, as `render` frames a .fiblet, whichever pipelines run.
            let b = fiblet_codec::anchor_bounds_mm(&encoded.header, &encoded.blocks)
                .unwrap_or_else(|| {
                    let o = encoded.header.box_transform.origin_mm;
                    let s = encoded.header.box_transform.scale_mm;
                    (o, o.map(|v| v + s))
                });
            Data {
                encoded,
                points,
                lines_refused,
                bounds: b,
                segments,
            }
        }
        (None, input) => {
            let (points, offsets) = load(input.as_deref())?;
            let encoded = if args.mode == "paper" {
                fiblet_codec::encode(&points, &offsets, &codec_params("paper")?)
                    .map_err(CliError::bad_input)?
            } else {
                compress(&points, &offsets)?
            };
            let segments = points.len() as u64 - (offsets.len() as u64 - 1);
            let b = bounds(&points);
            Data {
                encoded,
                points: Some((points, offsets)),
                lines_refused: None,
                bounds: b,
                segments,
            }
        }
    };
    let Data {
        encoded,
        points,
        lines_refused,
        bounds: (lo, hi),
        segments,
    } = data;

    println!(
        "device: {} ({} segments, {} fibers, {}×{}, {} frames at {}°/frame, ≤ {} s per run)",
        ctx.info.name,
        segments,
        encoded.fibers.len(),
        width,
        height,
        args.frames,
        args.step_deg,
        args.max_seconds
    );
    if let Some(dir) = &args.dump_ids {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError::environment(anyhow::Error::new(e).context("--dump-ids")))?;
    }

    let fiblets = if kinds
        .iter()
        .any(|k| *k != Backend::Raster(PipelineKind::Lines))
    {
        Some(
            FibletScene::new(
                &ctx,
                &encoded.header,
                &encoded.blocks,
                &encoded.fibers,
                renderer.bytes() + reference_bytes,
            )
            .map_err(gpu_error)?,
        )
    } else {
        None
    };
    drop(encoded);

    // rewritten after every run, so that a run stopped by a time limit keeps what it measured
    // (the check above already refused an existing file without -f)
    let fiblet_counts = fiblets.as_ref().map(|s| (s.fiber_count, s.fiblet_count));
    let device_name = ctx.info.name.clone();
    let save = |results: &[serde_json::Value]| -> Result<(), CliError> {
        let Some(path) = &args.json else {
            return Ok(());
        };
        let doc = json!({
            "device": device_name,
            "width": width,
            "height": height,
            "frames_requested": args.frames,
            "step_deg": args.step_deg,
            "far_lod": lod,
            "segments": segments,
            "fibers": fiblet_counts.map(|c| c.0),
            "fiblets": fiblet_counts.map(|c| c.1),
            "runs": results,
        });
        let text = serde_json::to_string_pretty(&doc)
            .map_err(|e| CliError::environment(anyhow::Error::new(e)))?;
        write_file(path, text.as_bytes(), true)
    };
    let mut results = Vec::new();
    println!(
        "{:<12} {:<8} {:>7} {:>10} {:>10} {:>12} {:>14} {:>9} {:>9}",
        "pipeline",
        "culling",
        "frames",
        "median ms",
        "p95 ms",
        "Gseg/s",
        "segments",
        "decoded",
        "B/seg"
    );
    let compute_lanes: Vec<Option<Decode>> = match &args.compute_lanes {
        None => vec![None],
        Some(list) => list
            .split(',')
            .map(|v| {
                Decode::parse(v).map(Some).ok_or_else(|| {
                    CliError::usage(format!(
                        "--compute-lanes: {v:?} is not auto, adaptive or a number"
                    ))
                })
            })
            .collect::<Result<_, _>>()?,
    };
    let plan: Vec<(Backend, Option<Decode>, &[Culling])> = kinds
        .iter()
        .zip(&culling_overrides)
        .flat_map(|(&k, own)| {
            let schemes = own.as_deref().unwrap_or(&cullings);
            match k {
                Backend::Compute => compute_lanes
                    .iter()
                    .map(|&l| (k, l, schemes))
                    .collect::<Vec<_>>(),
                _ => vec![(k, None, schemes)],
            }
        })
        .collect();
    for &(kind, lanes, cullings) in &plan {
        let name = match lanes {
            Some(Decode::Lanes(l)) => format!("{}:{l}", kind.name()),
            Some(Decode::PerScheme) => format!("{}:auto", kind.name()),
            Some(Decode::PerBatch) => format!("{}:adaptive", kind.name()),
            None => kind.name().to_string(),
        };
        let runs: Vec<Culling> = match kind {
            Backend::Raster(PipelineKind::Lines) => vec![Culling::None],
            Backend::Raster(_) | Backend::Compute => cullings.to_vec(),
        };
        let mut compute = match (kind, &fiblets) {
            (Backend::Compute, Some(scene)) => {
                let made = match lanes {
                    Some(d) => ComputeRasterizer::with_decode(&ctx, scene, &renderer.gbuffer, d),
                    None => ComputeRasterizer::new(&ctx, scene, &renderer.gbuffer),
                };
                match made {
                    Ok(mut c) => {
                        c.set_far_lod(lod);
                        Some(c)
                    }
                    Err(e) => {
                        println!("{:<12} not run: {e}", name);
                        results.push(json!({"pipeline": name, "error": e.to_string()}));
                        continue;
                    }
                }
            }
            _ => None,
        };
        if let (Backend::Raster(raster), Some(s)) = (kind, &fiblets) {
            let most = fiblet_gpu::limits::MAX_POINTS_PER_FIBLET;
            if raster != PipelineKind::Lines && s.points_per_fiblet > most {
                let why = format!(
                    "{} points per fiblet; the mesh shader decodes at most {most}",
                    s.points_per_fiblet
                );
                println!("{name:<12} not run: {why}");
                results.push(json!({"pipeline": name, "error": why}));
                continue;
            }
        }
        // the scene lives only while its pipeline is measured
        let lines_scene = if kind == Backend::Raster(PipelineKind::Lines) {
            match (&points, &lines_refused) {
                (Some((p, o)), _) => match LinesScene::new(&ctx, p, o, renderer.bytes()) {
                    Ok(s) => Some(s),
                    Err(e) => {
                        println!("{:<12} does not fit: {e}", name);
                        results.push(json!({"pipeline": name, "error": e.to_string()}));
                        continue;
                    }
                },
                (None, reason) => {
                    let why = reason.clone().unwrap_or_else(|| "no float32 points".into());
                    println!("{:<12} not run: {why}", name);
                    results.push(json!({"pipeline": name, "error": why}));
                    continue;
                }
            }
        } else {
            None
        };
        for culling in runs {
            // every run starts without a previous frame (the paper's coverage needs one)
            renderer.forget_previous_frame();
            if let Some(c) = compute.as_mut() {
                c.forget_previous_frame();
            }
            let started = Instant::now();
            let mut frames: Vec<FrameStats> = Vec::new();
            let mut wrong: Vec<u64> = Vec::new();
            for i in 0..args.frames {
                let cam = Camera::orbit(
                    lo,
                    hi,
                    width,
                    height,
                    i as f32 * args.step_deg,
                    args.elevation,
                    args.zoom,
                );
                let stats = match (kind, &lines_scene, &fiblets, &mut compute) {
                    (_, Some(s), _, _) => renderer.draw_lines(s, &cam),
                    (_, None, Some(s), Some(c)) => c
                        .render_camera(s, &renderer.gbuffer, &cam, culling)
                        .map(FrameStats::from),
                    (Backend::Raster(raster), None, Some(s), None) => renderer.draw_fiblets(
                        s,
                        &cam,
                        raster,
                        MeshOptions {
                            culling,
                            prefix_width: 0,
                        },
                        None,
                    ),
                    _ => unreachable!("a scene exists for every requested pipeline"),
                }
                .map_err(gpu_error)?;
                frames.push(stats);
                // without culling a frame is its own reference
                let reference = reference.as_mut().filter(|_| culling != Culling::None);
                if let (Some(s), Some(r)) = (&fiblets, reference) {
                    // the same pipeline without culling, into the reference G-buffer (the
                    // compute rasterizer keeps its culling state and decodes in the culled
                    // frame's rounding order: only culling can make a pixel differ)
                    let drawn = match (kind, &compute) {
                        (Backend::Raster(raster), _) if raster != PipelineKind::Lines => {
                            let none = MeshOptions {
                                culling: Culling::None,
                                prefix_width: 0,
                            };
                            r.draw_fiblets(s, &cam, raster, none, None)
                                .map_err(gpu_error)?;
                            true
                        }
                        (Backend::Compute, Some(c)) => {
                            c.render_unculled_as(s, &r.gbuffer, &cam.view_proj(), culling)
                                .map_err(gpu_error)?;
                            true
                        }
                        _ => false,
                    };
                    if drawn {
                        let want = r.gbuffer.read_fiber_ids().map_err(gpu_error)?;
                        let got = renderer.gbuffer.read_fiber_ids().map_err(gpu_error)?;
                        wrong.push(want.iter().zip(&got).filter(|(a, b)| a != b).count() as u64);
                    }
                }
                if let Some(dir) = &args.dump_ids {
                    let ids = renderer.gbuffer.read_fiber_ids().map_err(gpu_error)?;
                    let name = format!("{}-{}-{i:04}.u32", name, culling.name());
                    write_file(&dir.join(name), &ids_bytes(&ids), true)?;
                }
                if i + 1 >= args.min_frames && started.elapsed().as_secs_f64() > args.max_seconds {
                    break;
                }
            }
            let frame_ms: Vec<f64> = frames.iter().map(|f| f.gpu_ms).collect();
            let sorted = |v: &[f64]| {
                let mut v = v.to_vec();
                v.sort_by(|a, b| a.total_cmp(b));
                v
            };
            let ms = sorted(&frame_ms);
            let after_first = sorted(&frame_ms[1.min(frame_ms.len())..]);
            let n = frames.len() as f64;
            let mean =
                |f: &dyn Fn(&FrameStats) -> u64| frames.iter().map(f).sum::<u64>() as f64 / n;
            let segs = mean(&|f| f.segments);
            let decoded = mean(&|f| f.fiblets_decoded);
            let tested = mean(&|f| f.fiblets_tested);
            let median = percentile(&ms, 0.5);
            let scene_bytes = match (&lines_scene, &fiblets) {
                (Some(s), _) => s.bytes,
                (None, Some(s)) => s.bytes,
                _ => 0,
            };
            // the compute backend's visibility buffer etc. count as render targets
            let target_bytes = renderer.bytes() + compute.as_ref().map_or(0, |c| c.bytes());
            let bytes_per_segment = scene_bytes as f64 / segments.max(1) as f64;
            let culling_name = culling.name();
            println!(
                "{:<12} {:<8} {:>7} {:>10.2} {:>10.2} {:>12.3} {:>14.0} {:>8.1}% {:>9.3}",
                name,
                culling_name,
                frames.len(),
                median,
                percentile(&ms, 0.95),
                segs / (median * 1e-3) / 1e9,
                segs,
                if tested > 0.0 {
                    100.0 * decoded / tested
                } else {
                    100.0
                },
                bytes_per_segment
            );
            if !wrong.is_empty() {
                println!(
                    "{:<12} {:<8} wrong pixels against no culling: max {} per frame, mean {:.1}, \
                     {} of {} frames with any",
                    "",
                    "",
                    wrong.iter().max().copied().unwrap_or(0),
                    wrong.iter().sum::<u64>() as f64 / wrong.len() as f64,
                    wrong.iter().filter(|&&w| w > 0).count(),
                    wrong.len()
                );
            }
            results.push(json!({
                "pipeline": name,
                "lanes_per_fiblet": compute.as_ref().map(|c| c.lanes_for(culling)),
                "lanes_adaptive": compute.as_ref().map(|c| c.decode() == Decode::PerBatch),
                "culling": culling_name,
                "frames": frames.len(),
                "median_ms": median,
                "p95_ms": percentile(&ms, 0.95),
                "median_after_first_ms": (!after_first.is_empty())
                    .then(|| percentile(&after_first, 0.5)),
                "frame_ms": frame_ms,
                "segments_drawn_mean": segs,
                "fiblets_tested_mean": tested,
                "fiblets_decoded_mean": decoded,
                "culled_frustum_mean": mean(&|f| f.culled_frustum),
                "culled_occlusion_mean": mean(&|f| f.culled_occlusion),
                "culled_lod_mean": mean(&|f| f.culled_lod),
                "scene_bytes": scene_bytes,
                "bytes_per_segment": bytes_per_segment,
                "render_target_bytes": target_bytes,
                "wrong_pixels": (!wrong.is_empty()).then_some(&wrong),
            }));
            save(&results)?;
        }
    }
    save(&results)?;
    Ok(())
}
