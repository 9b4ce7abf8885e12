//! `fiblet convert IN OUT.fiblet`: compress a tractogram with fiblet-codec into the `.fiblet`
//! container, carrying its header, per-point and per-streamline data through, and report the
//! encoder's error (mean / p99 / max µm, worst streamline).
//!
//! The input is read whole (its float32 points in memory, 12 bytes a point); `fiblet synth`
//! shows the streaming path (chunks through `fiblet_codec::Encoder`) for data larger than RAM.

use std::path::Path;

use fiblet_codec::{encode, CodecError, EncodeParams};
use fiblet_format::fiblet_file::{write_fiblet, FibletMeta, SpatialHeaderJson};
use fiblet_format::{Format, FormatError};
use serde_json::json;

use crate::cli_error::CliError;
use crate::cmd_convert::Args;
use crate::cmd_info::input_error;

pub(crate) fn codec_params(args: &Args) -> Result<EncodeParams, CliError> {
    let mut p = match args.mode.as_str() {
        "best" => EncodeParams::best(),
        "paper" => EncodeParams::paper(),
        other => {
            return Err(CliError::usage(format!(
                "--mode {other:?}: expected best or paper"
            )))
        }
    };
    p.points_per_fiblet = args.points_per_fiblet;
    if let Some(beam) = args.beam {
        p.beam_width = beam;
    }
    Ok(p)
}

/// A codec error about the input names the input file; one about parameters is a usage error.
fn codec_error(input: &Path, e: CodecError) -> CliError {
    match e {
        CodecError::Parameter(_) => CliError::usage(e.to_string()),
        _ => CliError::bad_input(anyhow::anyhow!("{}: {e}", input.display())),
    }
}

pub(crate) fn compress(args: &Args) -> Result<(), CliError> {
    let params = codec_params(args)?;
    let (mut t, warnings) = fiblet_format::read_with_warnings(&args.input).map_err(input_error)?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    if let Some(step) = args.resample {
        let (points, offsets, r) = fiblet_codec::resample(&t.points, &t.offsets, step)
            .map_err(|e| codec_error(&args.input, e))?;
        eprintln!(
            "resampled to {step} mm: {} → {} points, resampling error mean {:.2} µm, max {:.2} µm \
             (streamline {})",
            r.points_in, r.points_out, r.mean_error_um, r.max_error_um, r.worst_fiber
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
    let enc = encode(&t.points, &t.offsets, &params).map_err(|e| match e {
        CodecError::StepNotConstant { .. } | CodecError::MixedSteps { .. } => {
            CliError::bad_input(anyhow::anyhow!(
                "{}: {e}; pass --resample STEP to compress it anyway",
                args.input.display()
            ))
        }
        other => codec_error(&args.input, other),
    })?;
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
    if r.flagged_count > 0 {
        eprintln!(
            "warning: {} streamlines flagged (degenerate, clamped turns or irregular step), e.g. \
             streamline {}",
            r.flagged_count,
            r.flagged.first().map(|f| f.fiber).unwrap_or(0)
        );
    }
    let meta = FibletMeta {
        source_format: Format::from_path(&args.input)
            .map(|f| f.name().to_string())
            .unwrap_or_default(),
        spatial: t.spatial.as_ref().map(SpatialHeaderJson::from),
        header: t.header.clone(),
        groups: t.groups.clone(),
    };
    write_fiblet(&args.output, &enc, meta, &t.point_data, &t.streamline_data).map_err(
        |e| match e {
            FormatError::Io { .. } => CliError::environment(e),
            _ => CliError::usage(e.to_string()),
        },
    )?;
    let summary = json!({
        "input": args.input.display().to_string(),
        "output": args.output.display().to_string(),
        "mode": args.mode,
        "points_per_fiblet": args.points_per_fiblet,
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
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
        std::fs::write(path, text + "\n")
            .map_err(|e| CliError::environment(anyhow::anyhow!("{}: {e}", path.display())))?;
    }
    if !args.quiet {
        eprintln!(
            "wrote {} ({} mode, {} streamlines, {:.3} bytes/point): error mean {:.2} µm, p99 {:.2} \
             µm, max {:.2} µm (streamline {})",
            args.output.display(),
            args.mode,
            r.fibers,
            r.bytes_per_point(),
            r.mean_error_um(),
            r.p99_error_um(),
            r.max_error_um,
            r.worst_fiber
        );
    }
    Ok(())
}

fn names<'a>(it: impl Iterator<Item = &'a str>) -> String {
    it.collect::<Vec<_>>().join(", ")
}
