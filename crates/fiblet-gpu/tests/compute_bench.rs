//! Benchmark of the compute backend beside the mesh and plain-lines pipelines, on synthetic
//! tractograms made in place (the paper's protocol: 0.1 mm step, camera turning 1.14° a frame).
//! Ignored by default (it asserts nothing about speed); on the GPU machine:
//!
//! ```text
//! FIBLET_VALIDATION=0 FIBLET_BENCH_SEGMENTS=0.43e9,2.6e9 compute_bench-<hash> --ignored --nocapture
//! ```
//!
//! Environment: `FIBLET_BENCH_SEGMENTS` (comma list, default 0.43e9), `FIBLET_BENCH_SIZE`
//! (default 1920x1080), `FIBLET_BENCH_FRAMES` (most frames per configuration, default 60),
//! `FIBLET_BENCH_SECONDS` (wall-time budget per configuration, default 6),
//! `FIBLET_BENCH_LINES_MAX` (largest scene also drawn as float32 lines, default 0.5e9 segments),
//! `FIBLET_BENCH_MESH_MAX` (largest scene also drawn by the mesh pipeline, default all),
//! `FIBLET_BENCH_OUT` (a file for the JSON lines).

#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

use std::time::Instant;

use fiblet_codec::{BoxTransform, Encoder, FiberEntry, StreamParams};
use fiblet_gpu::camera::Camera;
use fiblet_gpu::compute::{ComputeRasterizer, Culling};
use fiblet_gpu::raster::{self, MeshOptions, PipelineKind, Renderer};
use fiblet_gpu::scene::{FibletScene, LinesScene};
use fiblet_gpu::testing;

#[derive(Debug)]
// Shown through Debug by `expect`.
struct BenchError(#[allow(dead_code)] String);

impl From<fiblet_synth::SynthError> for BenchError {
    fn from(e: fiblet_synth::SynthError) -> Self {
        BenchError(e.to_string())
    }
}

fn env_f64_list(name: &str, default: &str) -> Vec<f64> {
    std::env::var(name)
        .unwrap_or_else(|_| default.into())
        .split(',')
        .filter_map(|s| s.trim().parse::<f64>().ok())
        .collect()
}

fn env_num(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

struct Stream {
    header: fiblet_codec::StreamHeader,
    blocks: Vec<u32>,
    fibers: Vec<FiberEntry>,
    /// Float32 points and offsets when kept for the lines pipeline.
    lines: Option<(Vec<[f32; 3]>, Vec<u64>)>,
}

fn make_stream(target_segments: u64, keep_points: bool) -> Stream {
    let step = 0.1;
    let params = fiblet_synth::SynthParams::for_segments(target_segments, step).expect("synth");
    let env = fiblet_synth::envelope();
    let bt = BoxTransform::around(&[env.min, env.max]);
    let mut enc = Encoder::new(StreamParams::paper(
        bt,
        step as f32,
        params.max_angle_deg as f32,
    ))
    .expect("encoder");
    let mut blocks = Vec::new();
    let mut fibers = Vec::new();
    let mut points = Vec::new();
    let mut offsets = vec![0u64];
    fiblet_synth::for_each_chunk_ordered(&params, 1 << 16, Ok::<_, BenchError>, |chunk| {
        let out = enc
            .encode_fibers(&chunk.points, &chunk.offsets, chunk.first_fiber)
            .map_err(|e| BenchError(e.to_string()))?;
        blocks.extend_from_slice(&out.blocks);
        fibers.extend_from_slice(&out.fibers);
        if keep_points {
            let base = points.len() as u64;
            points.extend_from_slice(&chunk.points);
            offsets.extend(chunk.offsets[1..].iter().map(|o| o + base));
        }
        Ok(())
    })
    .expect("synthesis and encoding");
    Stream {
        header: enc.header().clone(),
        blocks,
        fibers,
        lines: keep_points.then_some((points, offsets)),
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

struct Run {
    ms: Vec<f64>,
    last: raster::FrameStats,
}

/// Frames of the paper's rotation until `frames` or `seconds` (at least 3 after one warm-up).
fn run(frames: usize, seconds: f64, mut frame: impl FnMut(usize) -> raster::FrameStats) -> Run {
    let _ = frame(0);
    let start = Instant::now();
    let mut ms = Vec::new();
    let mut last = raster::FrameStats::default();
    for f in 1..=frames {
        last = frame(f);
        ms.push(last.gpu_ms);
        if ms.len() >= 3 && start.elapsed().as_secs_f64() > seconds {
            break;
        }
    }
    Run { ms, last }
}

#[test]
#[ignore = "benchmark for the GPU machine: run with --ignored"]
fn compute_bench() {
    let Some(ctx) = testing::context() else {
        return;
    };
    let (w, h) = std::env::var("FIBLET_BENCH_SIZE")
        .ok()
        .and_then(|s| {
            let (a, b) = s.split_once('x')?;
            Some((a.parse().ok()?, b.parse().ok()?))
        })
        .unwrap_or((1920u32, 1080u32));
    let frames = env_num("FIBLET_BENCH_FRAMES", 60.0) as usize;
    let seconds = env_num("FIBLET_BENCH_SECONDS", 6.0);
    let lines_max = env_num("FIBLET_BENCH_LINES_MAX", 0.5e9) as u64;
    let mesh_max = env_num("FIBLET_BENCH_MESH_MAX", 1e18) as u64;
    let mut json = Vec::new();
    println!(
        "device: {} (subgroup {})",
        ctx.info.name, ctx.info.subgroup_size
    );
    println!(
        "| segments | pipeline | culling | frames | median ms | p95 ms | decoded % | G seg/s drawn | G seg/s scene | GB/s blocks |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for target in env_f64_list("FIBLET_BENCH_SEGMENTS", "0.43e9") {
        let target = target as u64;
        let t0 = Instant::now();
        let stream = make_stream(target, target <= lines_max);
        let made_s = t0.elapsed().as_secs_f64();
        let mut renderer = Renderer::new(&ctx, w, h).expect("renderer");
        let scene = FibletScene::new(
            &ctx,
            &stream.header,
            &stream.blocks,
            &stream.fibers,
            renderer.bytes(),
        )
        .expect("upload");
        let block_bytes = stream.blocks.len() as f64 * 4.0;
        eprintln!(
            "{} segments, {} fiblets, made in {made_s:.1} s, {:.2} GB of blocks",
            scene.segment_count,
            scene.fiblet_count,
            block_bytes / 1e9
        );
        let (lo, hi) = scene.bounds;
        let cam = |f: usize| Camera::orbit(lo, hi, w, h, f as f32 * 1.14, 0.0, 1.0);
        let compute = ComputeRasterizer::new(&ctx, &scene, &renderer.gbuffer).expect("compute");
        let (fiblet_count, segment_count) = (scene.fiblet_count, scene.segment_count);
        let mut report = |pipeline: &str, culling: &str, r: &Run| {
            let mut s = r.ms.clone();
            s.sort_by(f64::total_cmp);
            let med = percentile(&s, 0.5);
            let p95 = percentile(&s, 0.95);
            let decoded = 100.0 * r.last.fiblets_decoded as f64 / fiblet_count.max(1) as f64;
            let drawn = r.last.segments as f64 / med / 1e6;
            let whole = segment_count as f64 / med / 1e6;
            let gbs = block_bytes / med / 1e6;
            println!(
                "| {:.2} G | {pipeline} | {culling} | {} | {med:.2} | {p95:.2} | {decoded:.1} | {drawn:.2} | {whole:.2} | {gbs:.0} |",
                segment_count as f64 / 1e9,
                s.len()
            );
            json.push(format!(
                "{{\"device\":{:?},\"width\":{w},\"height\":{h},\"segments\":{},\"fiblets\":{},\"pipeline\":{pipeline:?},\"culling\":{culling:?},\"frames\":{},\"median_ms\":{med},\"p95_ms\":{p95},\"decoded_fiblets\":{},\"segments_drawn\":{},\"occlusion_culled\":{},\"frustum_culled\":{}}}",
                ctx.info.name,
                segment_count,
                fiblet_count,
                s.len(),
                r.last.fiblets_decoded,
                r.last.segments,
                r.last.culled_occlusion,
                r.last.culled_frustum
            ));
        };
        for (name, culling) in [
            ("none", Culling::None),
            ("frustum", Culling::Frustum),
            ("two-pass", Culling::TwoPass),
        ] {
            let r = run(frames, seconds, |f| {
                compute
                    .render(&scene, &renderer.gbuffer, &cam(f).view_proj(), culling)
                    .expect("compute frame")
                    .into()
            });
            report("compute", name, &r);
        }
        if ctx.info.mesh_shader && target <= mesh_max {
            for (name, culling) in [
                ("none", raster::Culling::None),
                ("frustum", raster::Culling::Frustum),
            ] {
                let options = MeshOptions {
                    culling,
                    prefix_width: 0,
                };
                let r = run(frames, seconds, |f| {
                    renderer
                        .draw_fiblets(&scene, &cam(f), PipelineKind::Mesh, options, None)
                        .expect("mesh frame")
                });
                report("mesh", name, &r);
            }
        }
        drop(compute);
        drop(scene);
        if let Some((points, offsets)) = &stream.lines {
            let lines = LinesScene::new(&ctx, points, offsets, renderer.bytes()).expect("lines");
            let r = run(frames, seconds, |f| {
                renderer.draw_lines(&lines, &cam(f)).expect("lines frame")
            });
            report("lines", "none", &r);
        }
    }
    if let Ok(path) = std::env::var("FIBLET_BENCH_OUT") {
        std::fs::write(path, json.join("\n") + "\n").expect("writing the JSON lines");
    }
}
