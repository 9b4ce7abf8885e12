//! `fiblet bench encode [IN...] [--modes paper,best] [--encoders cpu,gpu] [--json F]`: encode
//! throughput of the CPU encoder and of the GPU's code search on the same input, in each mode,
//! chunk by chunk as `convert` streams it, where the GPU path's time goes (codec preparation,
//! upload, dispatch, download, codec check and report), and whether both made the same stream.
//! A benchmark, not a test: numbers depend on the machine and its load.

use std::path::PathBuf;
use std::time::Instant;

use fiblet_codec::{
    measure, plan_stream, resample, BoxTransform, CodecError, EncodeParams, EncodedChunk, Encoder,
    StreamParams,
};
use fiblet_gpu::encode::GpuEncoder;

use crate::cli_error::CliError;
use crate::cmd_render::{gpu_error, open_device};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Tractograms (any format `fiblet` reads); none: a synthetic one (`--synth-fibers`).
    pub inputs: Vec<PathBuf>,
    /// Tile each input this many times, for an input large enough to time steadily.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Tile each input at least as many times as it takes to hold this many points (paper
    /// mode).
    #[arg(long, default_value_t = 0)]
    pub min_points: u64,
    /// The same for best mode, whose CPU encoder is ~50× slower.
    #[arg(long, default_value_t = 0)]
    pub min_points_best: u64,
    /// Codec modes, comma-separated: paper (greedy), best (the default settings: caps per
    /// fiblet, cap search, beam 4), best-fast (beam 2, no cap search), best-wide (beam 8, two
    /// caps searched each way: the widest search the GPU keeps).
    #[arg(long, default_value = "paper,best")]
    pub modes: String,
    /// Points per chunk (chunks end at streamline boundaries), as `convert` streams; 4 M
    /// points keep the GPU's inputs within a 256 MB host-visible device heap.
    #[arg(long, default_value_t = 1 << 22)]
    pub chunk_points: usize,
    /// Encoders to time, comma-separated: cpu, gpu.
    #[arg(long, default_value = "cpu,gpu")]
    pub encoders: String,
    /// Threads of the CPU encoder and of the codec's side of the GPU path (default: all).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Runs per encoder; the fastest is reported.
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Synthetic streamlines when no input is given.
    #[arg(long, default_value_t = 100_000)]
    pub synth_fibers: u64,
    /// The first Vulkan device whose name contains this.
    #[arg(long)]
    pub device: Option<String>,
    /// Also write the rows as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One encoder on one input (its fastest run).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Row {
    pub input: String,
    pub mode: String,
    pub encoder: String,
    pub device: String,
    pub threads: usize,
    pub points: u64,
    pub chunks: usize,
    /// Wall time of the whole stream, in seconds, and its throughput.
    pub wall_s: f64,
    pub points_per_s: f64,
    /// The GPU path's parts (seconds, summed over chunks).
    pub prepare_s: f64,
    pub upload_s: f64,
    pub kernel_s: f64,
    pub download_s: f64,
    pub finish_s: f64,
    /// Points per second of the dispatch alone.
    pub kernel_points_per_s: f64,
    pub mean_error_um: f64,
    pub max_error_um: f64,
    pub bytes_per_point: f64,
    /// Blocks whose words differ from the CPU encoder's, and whether the fiber table and the
    /// report are the CPU encoder's exactly (both `None` for the CPU rows).
    pub blocks_differing_from_cpu: Option<u64>,
    pub same_table_and_report_as_cpu: Option<bool>,
}

struct Input {
    name: String,
    points: Vec<[f32; 3]>,
    offsets: Vec<u64>,
}

fn load(args: &Args) -> Result<Vec<Input>, CliError> {
    let mut inputs = Vec::new();
    if args.inputs.is_empty() {
        let params = fiblet_synth::SynthParams::new(args.synth_fibers, 0.5);
        let c = fiblet_synth::generate_range_par(&params, 0..args.synth_fibers)
            .map_err(|e| CliError::usage(e.to_string()))?;
        inputs.push(Input {
            name: format!("synthetic {} streamlines, 0.5 mm", args.synth_fibers),
            points: c.points,
            offsets: c.offsets,
        });
    }
    for path in &args.inputs {
        let t = fiblet_format::read(path)
            .map_err(|e| CliError::bad_input(anyhow::anyhow!("{}: {e}", path.display())))?;
        inputs.push(Input {
            name: path
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            points: t.points,
            offsets: t.offsets,
        });
    }
    Ok(inputs)
}

/// The codec needs a constant step: an input without one is resampled to its mean step.
fn resample_if_needed(input: &mut Input) -> Result<(), CliError> {
    let m = measure(&input.points, &input.offsets).map_err(CliError::bad_input)?;
    let params = EncodeParams::paper();
    match plan_stream(&params, &m, BoxTransform::around(&input.points)) {
        Err(CodecError::StepNotConstant { .. }) | Err(CodecError::MixedSteps { .. }) => {
            let (p, o, r) = resample(&input.points, &input.offsets, m.mean_step_mm)
                .map_err(CliError::bad_input)?;
            eprintln!(
                "{}: step not constant, resampled to {:.4} mm (max {:.2} µm)",
                input.name, m.mean_step_mm, r.max_error_um
            );
            input.points = p;
            input.offsets = o;
            input.name += " (resampled)";
            Ok(())
        }
        other => other.map(|_| ()).map_err(CliError::bad_input),
    }
}

fn mode_params(mode: &str) -> Result<EncodeParams, CliError> {
    match mode {
        "paper" => Ok(EncodeParams::paper()),
        "best" => Ok(EncodeParams::best()),
        "best-fast" => Ok(EncodeParams::best_fast()),
        "best-wide" => Ok(EncodeParams {
            beam_width: 8,
            cap_search: 2,
            ..EncodeParams::best()
        }),
        other => Err(CliError::usage(format!(
            "--modes: {other:?} is not paper, best, best-fast or best-wide"
        ))),
    }
}

fn tile(input: &mut Input, times: usize) {
    if times <= 1 {
        return;
    }
    let (n, nf) = (input.points.len(), input.offsets.len() - 1);
    input.points.reserve(n * (times - 1));
    input.offsets.reserve(nf * (times - 1));
    for k in 1..times {
        input.points.extend_from_within(..n);
        let base = (k * n) as u64;
        for i in 1..=nf {
            let o = input.offsets[i] + base;
            input.offsets.push(o);
        }
    }
    input.name = format!("{} ×{times}", input.name);
}

/// Fiber ranges of at most `max_points` points each (a longer fiber is a chunk of its own).
fn chunks(offsets: &[u64], max_points: usize) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..offsets.len() {
        if (offsets[i] - offsets[start]) as usize > max_points && i - 1 > start {
            out.push(start..i - 1);
            start = i - 1;
        }
    }
    if start < offsets.len() - 1 {
        out.push(start..offsets.len() - 1);
    }
    out
}

struct Chunk<'a> {
    first: u64,
    points: &'a [[f32; 3]],
    offsets: Vec<u64>,
}

fn split<'a>(input: &'a Input, max_points: usize) -> Vec<Chunk<'a>> {
    chunks(&input.offsets, max_points)
        .into_iter()
        .map(|r| {
            let base = input.offsets[r.start];
            Chunk {
                first: r.start as u64,
                points: &input.points[base as usize..input.offsets[r.end] as usize],
                offsets: input.offsets[r.start..=r.end]
                    .iter()
                    .map(|o| o - base)
                    .collect(),
            }
        })
        .collect()
}

fn run_cpu(plan: &StreamParams, parts: &[Chunk]) -> Result<(Row, Vec<EncodedChunk>), CliError> {
    let mut enc = Encoder::new(plan.clone()).map_err(CliError::bad_input)?;
    let t = Instant::now();
    let mut out = Vec::with_capacity(parts.len());
    for c in parts {
        out.push(
            enc.encode_fibers(c.points, &c.offsets, c.first)
                .map_err(CliError::bad_input)?,
        );
    }
    let row = Row {
        wall_s: t.elapsed().as_secs_f64(),
        ..Row::default()
    };
    Ok((row, out))
}

fn run_gpu(
    gpu: &GpuEncoder,
    plan: &StreamParams,
    parts: &[Chunk],
) -> Result<(Row, Vec<EncodedChunk>), CliError> {
    let mut enc = Encoder::new(plan.clone()).map_err(CliError::bad_input)?;
    let mut row = Row::default();
    let t = Instant::now();
    let mut out = Vec::with_capacity(parts.len());
    for c in parts {
        let s = Instant::now();
        let job = enc
            .prepare_offload(c.points, &c.offsets, c.first)
            .map_err(CliError::bad_input)?;
        row.prepare_s += s.elapsed().as_secs_f64();
        let (result, timing) = gpu.run(&job.jobs, c.points).map_err(gpu_error)?;
        row.upload_s += timing.upload_s;
        row.kernel_s += timing.kernel_s;
        row.download_s += timing.download_s;
        let s = Instant::now();
        out.push(
            enc.finish_offload(job, &result)
                .map_err(CliError::bad_input)?,
        );
        row.finish_s += s.elapsed().as_secs_f64();
    }
    row.wall_s = t.elapsed().as_secs_f64();
    Ok((row, out))
}

/// Blocks whose words differ, and whether tables and reports are equal.
fn differences(a: &[EncodedChunk], b: &[EncodedChunk], words: usize) -> (u64, bool) {
    let mut blocks = 0u64;
    let mut same = a.len() == b.len();
    for (x, y) in a.iter().zip(b) {
        blocks += x
            .blocks
            .chunks(words)
            .zip(y.blocks.chunks(words))
            .filter(|(p, q)| p != q)
            .count() as u64;
        blocks += x.blocks.len().abs_diff(y.blocks.len()) as u64 / words as u64;
        same &= x.fibers == y.fibers && x.report == y.report;
    }
    (blocks, same)
}

pub fn run(args: Args) -> Result<(), CliError> {
    if let Some(t) = args.threads {
        if t == 0 {
            return Err(CliError::usage("--threads must be at least 1"));
        }
        // the codec's parallel loops use rayon's global pool, sized on first use
        std::env::set_var("RAYON_NUM_THREADS", t.to_string());
    }
    let encoders: Vec<&str> = args.encoders.split(',').map(str::trim).collect();
    if let Some(bad) = encoders.iter().find(|e| !matches!(**e, "cpu" | "gpu")) {
        return Err(CliError::usage(format!(
            "--encoders: {bad:?} is not cpu or gpu"
        )));
    }
    let ctx = if encoders.contains(&"gpu") {
        Some(open_device(args.device.as_deref())?)
    } else {
        None
    };
    let mut rows = Vec::new();
    let modes: Vec<&str> = args.modes.split(',').map(str::trim).collect();
    for m in &modes {
        mode_params(m)?;
    }
    for mut base in load(&args)? {
        resample_if_needed(&mut base)?;
        for &mode in &modes {
            let mut input = Input {
                name: base.name.clone(),
                points: base.points.clone(),
                offsets: base.offsets.clone(),
            };
            let n = input.points.len().max(1) as u64;
            let min_points = if mode == "paper" {
                args.min_points
            } else {
                args.min_points_best
            };
            tile(&mut input, args.repeat.max(min_points.div_ceil(n) as usize));
            let m = measure(&input.points, &input.offsets).map_err(CliError::bad_input)?;
            let plan = plan_stream(&mode_params(mode)?, &m, BoxTransform::around(&input.points))
                .map_err(CliError::bad_input)?;
            bench_mode(&args, &ctx, &encoders, &input, mode, &plan, &mut rows)?;
        }
    }
    Ok(())
}

/// Every encoder on one input in one mode: a row each.
fn bench_mode(
    args: &Args,
    ctx: &Option<std::sync::Arc<fiblet_gpu::Context>>,
    encoders: &[&str],
    input: &Input,
    mode: &str,
    plan: &StreamParams,
    rows: &mut Vec<Row>,
) -> Result<(), CliError> {
    let threads = rayon::current_num_threads();
    {
        let parts = split(input, args.chunk_points.max(1));
        let words = fiblet_codec::block_words(plan.points_per_fiblet) as usize;
        let mut cpu_stream: Option<Vec<EncodedChunk>> = None;
        for &e in encoders {
            let gpu = match (ctx, e) {
                (Some(ctx), "gpu") => {
                    let probe = Encoder::new(plan.clone()).map_err(CliError::bad_input)?;
                    let tables = probe.offload_tables().map_err(CliError::bad_input)?;
                    Some(GpuEncoder::new(ctx, tables).map_err(gpu_error)?)
                }
                _ => None,
            };
            let mut best: Option<(Row, Vec<EncodedChunk>)> = None;
            for _ in 0..args.runs.max(1) {
                let r = match &gpu {
                    None => run_cpu(plan, &parts)?,
                    Some(g) => run_gpu(g, plan, &parts)?,
                };
                if best.as_ref().is_none_or(|b| r.0.wall_s < b.0.wall_s) {
                    best = Some(r);
                }
            }
            let Some((mut row, stream)) = best else {
                continue;
            };
            let mut report = fiblet_codec::EncodeReport::default();
            for c in &stream {
                report.merge(&c.report);
            }
            row.input = input.name.clone();
            row.mode = mode.to_string();
            row.encoder = e.to_string();
            row.device = match (ctx, e) {
                (Some(ctx), "gpu") => ctx.info.name.clone(),
                _ => format!("CPU, {threads} threads"),
            };
            row.threads = threads;
            row.points = input.points.len() as u64;
            row.chunks = parts.len();
            row.points_per_s = row.points as f64 / row.wall_s.max(1e-12);
            if row.kernel_s > 0.0 {
                row.kernel_points_per_s = row.points as f64 / row.kernel_s;
            }
            row.mean_error_um = report.mean_error_um();
            row.max_error_um = report.max_error_um;
            row.bytes_per_point = report.bytes_per_point();
            match (&cpu_stream, e) {
                (None, "cpu") => cpu_stream = Some(stream),
                (Some(cpu), "gpu") => {
                    let (blocks, same) = differences(cpu, &stream, words);
                    row.blocks_differing_from_cpu = Some(blocks);
                    row.same_table_and_report_as_cpu = Some(same);
                }
                _ => {}
            }
            let parts_text = if row.kernel_s > 0.0 {
                format!(
                    " (prepare {:.3}, upload {:.3}, kernel {:.3} = {:.1} M pts/s, download {:.3}, \
                     finish {:.3})",
                    row.prepare_s,
                    row.upload_s,
                    row.kernel_s,
                    row.kernel_points_per_s / 1e6,
                    row.download_s,
                    row.finish_s
                )
            } else {
                String::new()
            };
            let same_text = match row.blocks_differing_from_cpu {
                Some(b) => format!(
                    ", {b} blocks differ from the CPU's, table and report {}",
                    if row.same_table_and_report_as_cpu == Some(true) {
                        "equal"
                    } else {
                        "differ"
                    }
                ),
                None => String::new(),
            };
            println!(
                "{} | {} | {} ({}) | {} points in {} chunks | {:.1} M points/s, {:.3} s{parts_text} \
                 | mean {:.2} / max {:.2} µm{same_text}",
                row.input,
                row.mode,
                row.encoder,
                row.device,
                row.points,
                row.chunks,
                row.points_per_s / 1e6,
                row.wall_s,
                row.mean_error_um,
                row.max_error_um,
            );
            rows.push(row);
            if let Some(path) = &args.json {
                let text = serde_json::to_string_pretty(&*rows).unwrap_or_default();
                std::fs::write(path, text + "\n").map_err(|e| {
                    CliError::environment(anyhow::anyhow!("{}: {e}", path.display()))
                })?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_cover_every_fiber_once_within_the_point_budget() {
        let offsets = [0u64, 5, 10, 30, 31, 40, 100, 101];
        let c = chunks(&offsets, 20);
        assert_eq!(c, vec![0..2, 2..3, 3..5, 5..6, 6..7]);
        assert_eq!(chunks(&offsets, 1000), vec![0..7]);
    }

    #[test]
    fn tiling_repeats_points_and_shifts_offsets() {
        let mut i = Input {
            name: "t".into(),
            points: vec![[0.0; 3], [1.0; 3], [2.0; 3]],
            offsets: vec![0, 1, 3],
        };
        tile(&mut i, 3);
        assert_eq!(i.points.len(), 9);
        assert_eq!(i.offsets, vec![0, 1, 3, 4, 6, 7, 9]);
        assert_eq!(i.points[4], [1.0; 3]);
    }
}
