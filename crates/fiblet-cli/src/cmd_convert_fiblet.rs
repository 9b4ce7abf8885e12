//! `fiblet convert IN OUT.fiblet`: compress a tractogram with fiblet-codec into the `.fiblet`
//! container, carrying its header, per-point and per-streamline data through, and report the
//! encoder's error (mean / p99 / max µm, worst streamline).
//!
//! `.tck` and `.trk` inputs stream in two passes (measure, then encode chunk by chunk through
//! `fiblet_codec::Encoder` into `FibletWriter`), so memory stays bounded by a chunk plus the
//! per-fiber table, and the result equals `fiblet_codec::encode` on the whole file. Other
//! formats (whose readers hold the whole file anyway) and `--resample` go through `encode`.

use std::path::Path;
use std::sync::Arc;

use fiblet_codec::{
    encode, BoxTransform, CodecError, EncodeParams, EncodeReport, EncodedChunk, Encoder,
};
use fiblet_format::fiblet_file::{
    write_fiblet_at_level, FibletMeta, FibletWriter, SpatialHeaderJson,
};
use fiblet_format::{Format, FormatError, SpatialHeader, TractogramReader};
use fiblet_gpu::encode::{encode_chunk, EncodeError, GpuEncoder};
use fiblet_gpu::Context;
use serde_json::json;

use crate::cli_error::CliError;
use crate::cmd_convert::{byte_progress, Args};
use crate::cmd_info::input_error;

pub(crate) fn codec_params(args: &Args) -> Result<EncodeParams, CliError> {
    let mut p = match args.mode() {
        "best" => EncodeParams::best(),
        "paper" => EncodeParams::paper(),
        other => {
            return Err(CliError::usage(format!(
                "--mode {other:?}: expected best or paper"
            )))
        }
    };
    p.points_per_fiblet = args.points_per_fiblet();
    if let Some(beam) = args.beam {
        p.beam_width = beam;
    }
    if let Some(um) = args.max_error {
        if !(um.is_finite() && um > 0.0) {
            return Err(CliError::usage(format!(
                "--max-error {um}: give a positive bound in µm"
            )));
        }
        if args.encoder.as_deref() == Some("gpu") {
            return Err(CliError::usage(
                "--max-error runs on the CPU encoder only (it checks every decoder order and \
                 searches further where a fiblet misses the bound): drop --encoder gpu",
            ));
        }
        p.max_error = Some(um);
    }
    p.irregular = match args.irregular_step.as_deref() {
        None | Some("refuse") => fiblet_codec::Irregular::Refuse,
        Some("encode") => fiblet_codec::Irregular::Encode,
        Some(other) => {
            return Err(CliError::usage(format!(
                "--irregular-step {other:?}: expected refuse or encode"
            )))
        }
    };
    Ok(p)
}

/// How finely the input's coordinates are known: every coordinate a float16 (a float16-position
/// TRX, or a file made from one) or not (float32), and the largest magnitude.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Precision {
    all_f16: bool,
    max_abs: f32,
}

impl Default for Precision {
    fn default() -> Self {
        Precision {
            all_f16: true,
            max_abs: 0.0,
        }
    }
}

impl Precision {
    pub(crate) fn add(&mut self, points: &[[f32; 3]]) {
        for p in points {
            for &x in p {
                if !x.is_finite() {
                    continue;
                }
                self.max_abs = self.max_abs.max(x.abs());
                self.all_f16 &= is_f16(x);
            }
        }
    }

    /// Half the spacing of the grid the coordinates lie on (mm): float16's at the largest
    /// magnitude, or 0 for float32 data.
    pub(crate) fn half_cell_mm(&self) -> f32 {
        if !self.all_f16 || self.max_abs == 0.0 {
            return 0.0;
        }
        // float16: 11 significant bits
        let e = self.max_abs.log2().floor();
        0.5 * (e - 10.0).exp2()
    }
}

/// Whether `x` is exactly a float16 value.
fn is_f16(x: f32) -> bool {
    let a = x.abs();
    if a == 0.0 {
        return true;
    }
    if a > 65504.0 {
        return false;
    }
    if a < 6.103_515_6e-5 {
        // float16 subnormals: multiples of 2^-24
        return (a * 16_777_216.0).fract() == 0.0;
    }
    x.to_bits() & 0x1fff == 0
}

/// A codec error about the input names the input file; one about parameters is a usage error.
fn codec_error(input: &Path, e: CodecError) -> CliError {
    match e {
        CodecError::Parameter(_) => CliError::usage(e.to_string()),
        _ => CliError::bad_input(anyhow::anyhow!("{}: {e}", input.display())),
    }
}

/// Where the closed loop runs: the CPU encoder, or the GPU's with its device.
enum Backend {
    Cpu,
    Gpu(Arc<Context>),
}

fn backend(args: &Args, params: &EncodeParams) -> Result<Backend, CliError> {
    match args.encoder.as_deref().unwrap_or("auto") {
        "cpu" => Ok(Backend::Cpu),
        "gpu" => Ok(Backend::Gpu(crate::cmd_render::open_device(
            args.device.as_deref(),
        )?)),
        "auto" => Ok(auto_backend(args, params)),
        other => Err(CliError::usage(format!(
            "--encoder {other:?}: expected auto, cpu or gpu"
        ))),
    }
}

/// `--encoder auto`: the GPU's code search where it writes the same file faster, the CPU's
/// otherwise. A CPU device (lavapipe) runs best mode's search 3–5× slower than the CPU encoder
/// (BENCHMARKS.md, encoding on the GPU), so only a real GPU is taken; a bound (`--max-error`)
/// and beams wider than the GPU keeps run on the CPU. No usable device is no error here.
fn auto_backend(args: &Args, params: &EncodeParams) -> Backend {
    let beam = match params.mode {
        fiblet_codec::Mode::Paper => 1,
        fiblet_codec::Mode::Best => params.beam_width,
    };
    if params.max_error.is_some() || beam > fiblet_codec::OFFLOAD_MAX_BEAM {
        return Backend::Cpu;
    }
    let ctx = fiblet_gpu::Context::new(&fiblet_gpu::ContextDesc {
        device_name: args.device.clone(),
        validation: None,
        ..Default::default()
    });
    match ctx {
        Ok(ctx)
            if ctx.info.shader_float64
                && fiblet_gpu::map::device_type_rank(ctx.info.device_type) <= 2 =>
        {
            Backend::Gpu(ctx)
        }
        _ => Backend::Cpu,
    }
}

impl Backend {
    /// What ran the code search, for the report: `cpu`, or `gpu` and the device's name.
    fn label(&self) -> String {
        match self {
            Backend::Cpu => "cpu".into(),
            Backend::Gpu(ctx) => format!("gpu ({})", ctx.info.name),
        }
    }
}

/// The chunk encoder of a stream: `encoder`'s own loop, or the GPU's.
struct ChunkEncoder {
    encoder: Encoder,
    gpu: Option<GpuEncoder>,
}

impl ChunkEncoder {
    fn new(
        args: &Args,
        backend: &Backend,
        plan: fiblet_codec::StreamParams,
    ) -> Result<Self, CliError> {
        let encoder = Encoder::new(plan).map_err(|e| codec_error(&args.input, e))?;
        let gpu = match backend {
            Backend::Cpu => None,
            Backend::Gpu(ctx) => {
                // what the GPU search cannot run (a beam wider than it keeps) is a usage error
                let tables = encoder
                    .offload_tables()
                    .map_err(|e| CliError::usage(format!("--encoder gpu: {e}")))?;
                Some(GpuEncoder::new(ctx, tables).map_err(crate::cmd_render::gpu_error)?)
            }
        };
        Ok(ChunkEncoder { encoder, gpu })
    }

    fn encode(
        &mut self,
        args: &Args,
        points: &[[f32; 3]],
        offsets: &[u64],
        first: u64,
    ) -> Result<EncodedChunk, CliError> {
        match &self.gpu {
            None => self
                .encoder
                .encode_fibers(points, offsets, first)
                .map_err(|e| plan_error(args, e)),
            Some(gpu) => match encode_chunk(&mut self.encoder, gpu, points, offsets, first) {
                Ok((chunk, _)) => Ok(chunk),
                Err(EncodeError::Codec(e)) => Err(plan_error(args, e)),
                Err(EncodeError::Gpu(e)) => Err(crate::cmd_render::gpu_error(e)),
            },
        }
    }
}

/// [`encode`] of the whole tractogram, its closed loop on `backend`.
fn encode_all(
    args: &Args,
    backend: &Backend,
    params: &EncodeParams,
    points: &[[f32; 3]],
    offsets: &[u64],
) -> Result<fiblet_codec::Encoded, CliError> {
    if let Backend::Cpu = backend {
        return encode(points, offsets, params).map_err(|e| plan_error(args, e));
    }
    let m = fiblet_codec::measure(points, offsets).map_err(|e| plan_error(args, e))?;
    let plan = fiblet_codec::plan_stream(params, &m, BoxTransform::around(points))
        .map_err(|e| plan_error(args, e))?;
    let mut enc = ChunkEncoder::new(args, backend, plan)?;
    let chunk = enc.encode(args, points, offsets, 0)?;
    Ok(fiblet_codec::Encoded {
        header: enc.encoder.header().clone(),
        blocks: chunk.blocks,
        fibers: chunk.fibers,
        report: chunk.report,
    })
}

pub(crate) fn compress(args: &Args) -> Result<(), CliError> {
    let params = codec_params(args)?;
    let backend = backend(args, &params)?;
    let streamable = matches!(
        Format::from_path(&args.input),
        Some(Format::Tck) | Some(Format::Trk)
    );
    // a bound may need the whole stream again at a shorter N: read the input once, whole
    if streamable && args.resample.is_none() && args.max_error.is_none() {
        return compress_streaming(args, &backend, &params);
    }
    let (mut t, warnings) = fiblet_format::read_with_warnings(&args.input).map_err(input_error)?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    if !t.group_data.is_empty() {
        let what: Vec<String> = t
            .group_data
            .iter()
            .map(|(g, a)| format!("{g}/{}", a.name))
            .collect();
        eprintln!(
            "warning: {}: .fiblet cannot hold per-group data yet; dropped: {}",
            args.output.display(),
            what.join(", ")
        );
    }
    if let Some(step) = args.resample {
        let (points, offsets, r) = fiblet_codec::resample(&t.points, &t.offsets, step)
            .map_err(|e| codec_error(&args.input, e))?;
        eprintln!(
            "resampled to {step} mm (end points kept, each streamline's own step within {:.2} % \
             of it): {} → {} points, resampling error (input points to the resampled \
             polyline) mean {:.2} µm, max {:.2} µm (streamline {})",
            100.0 * r.max_step_change,
            r.points_in,
            r.points_out,
            r.mean_error_um,
            r.max_error_um,
            r.worst_fiber
        );
        if !t.point_data.is_empty() {
            eprintln!(
                "warning: per-point data ({}) dropped: resampling moves the points",
                names(t.point_data.iter().map(|a| a.name.as_str()))
            );
            t.point_data.clear();
        }
        t.points = points;
        t.offsets = offsets;
    }
    let mut precision = Precision::default();
    precision.add(&t.points);
    let params = EncodeParams {
        coordinate_precision_mm: precision.half_cell_mm(),
        ..params
    };
    let enc = encode_all(args, &backend, &params, &t.points, &t.offsets)?;
    let r = &enc.report;
    if enc.header.point_count != t.points.len() as u64 && !t.point_data.is_empty() {
        eprintln!(
            "warning: the encoder kept {} of {} points; per-point data ({}) dropped",
            enc.header.point_count,
            t.points.len(),
            names(t.point_data.iter().map(|a| a.name.as_str()))
        );
        t.point_data.clear();
    }
    warn_flagged(r);
    let meta = meta_of(args, t.spatial.as_ref(), &t.header, &t.groups);
    write_fiblet_at_level(
        &args.output,
        &enc,
        meta,
        &t.point_data,
        &t.streamline_data,
        args.zstd_level,
    )
    .map_err(output_error)?;
    let bound = args.max_error.map(|um| BoundCost {
        bound_um: um,
        points_per_fiblet: enc.header.points_per_fiblet,
        unbounded_bytes: fiblet_codec::stream_bytes(&t.offsets, args.points_per_fiblet()),
    });
    finish_report(args, r, bound, &backend.label())
}

/// What a bound (`--max-error`) cost: the N the encoder settled on, and the bytes the
/// requested N would have taken without the bound (the same fibers; bytes depend only on N).
struct BoundCost {
    bound_um: f64,
    points_per_fiblet: u16,
    unbounded_bytes: u64,
}

fn plan_error(args: &Args, e: CodecError) -> CliError {
    match e {
        CodecError::StepNotConstant {
            fiber,
            min_mm,
            max_mm,
            spread,
            tolerance,
        } => CliError::bad_input(anyhow::anyhow!(
            "{}: streamline {fiber} has segment lengths from {min_mm} to {max_mm} mm (spread \
             {spread:.3}, beyond the tolerance {tolerance} and the coordinates' precision); the \
             codec needs a constant step: pass --resample STEP to resample it, or \
             --irregular-step encode to encode it as it is (larger error, reported)",
            args.input.display()
        )),
        CodecError::MixedSteps {
            fiber,
            fiber_step_mm,
            global_step_mm,
        } => CliError::bad_input(anyhow::anyhow!(
            "{}: paper mode needs one step for the whole tractogram, but streamline {fiber} has \
             step {fiber_step_mm} mm against {global_step_mm} mm; use --mode best (a step per \
             streamline), --resample STEP, or --irregular-step encode",
            args.input.display()
        )),
        other => codec_error(&args.input, other),
    }
}

fn warn_flagged(r: &EncodeReport) {
    if r.flagged_count > 0 {
        eprintln!(
            "warning: {} streamlines flagged (degenerate, clamped turns or irregular step), e.g. \
             streamline {}",
            r.flagged_count,
            r.flagged.first().map(|f| f.fiber).unwrap_or(0)
        );
    }
}

fn output_error(e: FormatError) -> CliError {
    match e {
        FormatError::Io { .. } => CliError::environment(e),
        _ => CliError::usage(e.to_string()),
    }
}

fn meta_of(
    args: &Args,
    t_spatial: Option<&SpatialHeader>,
    header: &[(String, String)],
    groups: &[(String, Vec<u32>)],
) -> FibletMeta {
    FibletMeta {
        source_format: Format::from_path(&args.input)
            .map(|f| f.name().to_string())
            .unwrap_or_default(),
        spatial: t_spatial.map(SpatialHeaderJson::from),
        header: header.to_vec(),
        groups: groups.to_vec(),
    }
}

/// Two streamed passes over a `.tck`/`.trk`: measure every fiber (bounding box, steps, turns),
/// plan the stream as `encode` would, then encode chunk by chunk straight into the file.
fn compress_streaming(
    args: &Args,
    backend: &Backend,
    params: &EncodeParams,
) -> Result<(), CliError> {
    let mut reader = TractogramReader::open(&args.input).map_err(input_error)?;
    let total = reader.progress().1;
    // two passes over the same bytes: the bar counts both
    let bar = byte_progress(args.quiet, 2 * total, String::new());
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    let mut parts = Vec::new();
    let mut precision = Precision::default();
    bar.set_message("measuring");
    while let Some(chunk) = reader.next_chunk().map_err(input_error)? {
        precision.add(&chunk.points);
        for p in &chunk.points {
            for k in 0..3 {
                if p[k].is_finite() {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        parts.push(
            fiblet_codec::measure(&chunk.points, &chunk.offsets)
                .map_err(|e| codec_error(&args.input, e))?,
        );
        bar.set_position(reader.progress().0);
    }
    for w in reader.warnings() {
        eprintln!("warning: {w}");
    }
    let meta = reader.meta().clone();
    let groups = reader.groups().to_vec();
    let measured = fiblet_codec::merge_measures(parts);
    let bounds = if lo[0] <= hi[0] {
        vec![lo, hi]
    } else {
        Vec::new()
    };
    let params = EncodeParams {
        coordinate_precision_mm: precision.half_cell_mm(),
        ..params.clone()
    };
    let plan = fiblet_codec::plan_stream(&params, &measured, BoxTransform::around(&bounds))
        .map_err(|e| plan_error(args, e))?;
    drop(measured);
    let mut encoder = ChunkEncoder::new(args, backend, plan)?;
    let mut writer = FibletWriter::create(
        &args.output,
        meta_of(args, meta.spatial.as_ref(), &meta.header, &groups),
        &meta.point_data,
        &meta.streamline_data,
    )
    .map_err(output_error)?;
    if let Some(level) = args.zstd_level {
        writer.set_archive_level(level).map_err(output_error)?;
    }
    let mut reader = TractogramReader::open(&args.input).map_err(input_error)?;
    let mut report = EncodeReport::default();
    let mut first = 0u64;
    bar.set_message("encoding");
    while let Some(chunk) = reader.next_chunk().map_err(input_error)? {
        let enc = encoder.encode(args, &chunk.points, &chunk.offsets, first)?;
        let kept: u64 = enc.fibers.iter().map(|f| f.point_count as u64).sum();
        if kept != chunk.points.len() as u64 && !chunk.point_data.is_empty() {
            return Err(CliError::bad_input(anyhow::anyhow!(
                "{}: the encoder kept {kept} of {} points of streamlines {first}..; their \
                 per-point data cannot be carried (convert to .tck first to drop it)",
                args.input.display(),
                chunk.points.len()
            )));
        }
        writer
            .write_chunk(&enc, &chunk.point_data, &chunk.streamline_data)
            .map_err(output_error)?;
        report.merge(&enc.report);
        first += chunk.n_streamlines() as u64;
        bar.set_position(total + reader.progress().0);
    }
    writer
        .finish(encoder.encoder.header(), &report)
        .map_err(output_error)?;
    bar.finish_and_clear();
    warn_flagged(&report);
    finish_report(args, &report, None, &backend.label())
}

fn finish_report(
    args: &Args,
    r: &EncodeReport,
    bound: Option<BoundCost>,
    encoder: &str,
) -> Result<(), CliError> {
    let mut summary = json!({
        "encoder": encoder,
        "input": args.input.display().to_string(),
        "output": args.output.display().to_string(),
        "mode": args.mode(),
        "points_per_fiblet": args.points_per_fiblet(),
        "fibers": r.fibers,
        "points": r.points,
        "blocks": r.blocks,
        "bytes": r.bytes,
        "bytes_per_point": r.bytes_per_point(),
        "mean_error_um": r.mean_error_um(),
        "p99_error_um": r.p99_error_um(),
        "max_error_um": r.max_error_um,
        "worst_streamline": r.worst_fiber,
        "clamped_codes": r.clamped_codes,
        "flagged_streamlines": r.flagged_count,
    });
    let points = r.points.max(1) as f64;
    if let Some(b) = &bound {
        let unbounded = b.unbounded_bytes as f64 / points;
        summary["max_error_bound_um"] = json!(b.bound_um);
        summary["checked_max_error_um"] = json!(r.checked_max_error_um);
        summary["points_per_fiblet"] = json!(b.points_per_fiblet);
        summary["bytes_per_point_without_bound"] = json!(unbounded);
        summary["bytes_per_point_paid_for_bound"] = json!(r.bytes_per_point() - unbounded);
    }
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
        crate::outputs::write_bytes(path, (text + "\n").as_bytes())?;
    }
    if !args.quiet {
        eprintln!(
            "wrote {} ({} mode, {} streamlines, {:.3} bytes/point): error mean {:.2} µm, p99 {:.2} \
             µm, max {:.2} µm (streamline {})",
            args.output.display(),
            args.mode(),
            r.fibers,
            r.bytes_per_point(),
            r.mean_error_um(),
            r.p99_error_um(),
            r.max_error_um,
            r.worst_fiber
        );
        if let Some(b) = &bound {
            let unbounded = b.unbounded_bytes as f64 / points;
            eprintln!(
                "bound {} µm held by every decoder (worst checked {:.3} µm, float32 margin \
                 included) at {} points per fiblet: {:.3} bytes/point, {:+.3} against {:.3} \
                 without the bound",
                b.bound_um,
                r.checked_max_error_um,
                b.points_per_fiblet,
                r.bytes_per_point(),
                r.bytes_per_point() - unbounded,
                unbounded
            );
        }
    }
    Ok(())
}

fn names<'a>(it: impl Iterator<Item = &'a str>) -> String {
    it.collect::<Vec<_>>().join(", ")
}
