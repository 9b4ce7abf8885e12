//! `fiblet synth`: make a synthetic brain-like tractogram (fiblet-synth) and stream it to a
//! file, chunk by chunk, so memory stays bounded whatever the size.

use std::path::{Path, PathBuf};
use std::time::Instant;

use fiblet_codec::{BoxTransform, EncodeReport, EncodedChunk, Encoder, StreamParams};
use fiblet_format::fiblet_file::{FibletMeta, FibletWriter, SpatialHeaderJson};
use fiblet_format::{Format, Meta, SpatialHeader, Tractogram, TractogramWriter, WriteOptions};
use fiblet_synth::{Preset, SynthParams};

use crate::cli_error::CliError;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output file; the format comes from the extension (.fiblet, .fiblet.zst, .tck, .trk,
    /// .vtk, .trx; `-`: a .tck on standard output).
    #[arg(short = 'o', long = "output", value_name = "OUT")]
    pub output: PathBuf,
    /// Number of fibers [default: 100000].
    #[arg(long, value_name = "N", conflicts_with = "segments")]
    pub fibers: Option<u64>,
    /// Make about this many segments instead of a fiber count (the paper: 2.6e9 at 0.1 mm ≈ 3 M
    /// fibers). Accepts scientific notation.
    #[arg(long, value_name = "N", value_parser = parse_count)]
    pub segments: Option<u64>,
    /// Constant step between points, in mm (at most 2).
    #[arg(
        long,
        value_name = "MM",
        default_value_t = 0.1,
        allow_negative_numbers = true
    )]
    pub step: f64,
    /// Largest angle between consecutive segments, in degrees [default: 90 × step / 1.25, the
    /// MRtrix3 rule for 1.25 mm voxels, within 1°..60°].
    #[arg(long = "max-angle", value_name = "DEG", allow_negative_numbers = true)]
    pub max_angle: Option<f64>,
    /// Tracker imitated: ifod (jitter within the angle bound every step) or sdstream (smooth).
    #[arg(long, value_name = "NAME", default_value = "ifod")]
    pub preset: String,
    /// Random seed; the same seed gives the same bytes whatever --threads.
    #[arg(long, value_name = "S", default_value_t = 0)]
    pub seed: u64,
    /// Worker threads [default: all cores].
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// .fiblet output: codec mode, paper or best. Paper is the default here because it encodes
    /// about 20 times faster than best's beam search, which paper-scale tractograms need.
    #[arg(long, value_name = "MODE", default_value = "paper")]
    pub mode: String,
    /// .fiblet output, best mode: beam width of the encoder's search (1 = greedy, fastest)
    /// [default: the codec's].
    #[arg(long, value_name = "N")]
    pub beam: Option<u16>,
    /// Overwrite the output if it exists.
    #[arg(short = 'f', long)]
    pub force: bool,
    /// Print nothing on success.
    #[arg(short, long)]
    pub quiet: bool,
}

/// Counts like `2.6e9` or `3000000`.
fn parse_count(s: &str) -> Result<u64, String> {
    if let Ok(n) = s.parse::<u64>() {
        return Ok(n);
    }
    match s.parse::<f64>() {
        Ok(v) if (0.0..1.8e19).contains(&v) && v.fract() == 0.0 => Ok(v as u64),
        _ => Err(format!("{s:?} is not a whole, non-negative count")),
    }
}

const DEFAULT_FIBERS: u64 = 100_000;

pub fn run(args: Args) -> Result<(), CliError> {
    // `-`: a .tck on standard output
    let stdout = crate::stdio::is_std(&args.output).then_some(Format::Tck);
    let format = stdout
        .or_else(|| Format::from_path(&args.output))
        .ok_or_else(|| {
            CliError::usage(format!(
                "{}: unknown extension; expected .fiblet, .tck, .trk, .vtk or .trx",
                args.output.display()
            ))
        })?;
    crate::outputs::check(&[("output", &args.output)], &[], args.force)?;
    if args.beam.is_some() && format != Format::Fiblet {
        return Err(CliError::usage(format!(
            "--beam does not apply to {} (it applies to .fiblet and .fiblet.zst outputs)",
            args.output.display()
        )));
    }
    let preset: Preset = args
        .preset
        .parse()
        .map_err(|e: fiblet_synth::SynthError| CliError::usage(e.to_string()))?;
    let mut params = SynthParams {
        preset,
        seed: args.seed,
        ..SynthParams::new(args.fibers.unwrap_or(DEFAULT_FIBERS), args.step)
    };
    if let Some(angle) = args.max_angle {
        params.max_angle_deg = angle;
    }
    params
        .validate()
        .map_err(|e| CliError::usage(e.to_string()))?;
    let mut builder = fiblet_synth::rayon::ThreadPoolBuilder::new();
    if let Some(n) = args.threads {
        if n == 0 {
            return Err(CliError::usage("--threads must be at least 1"));
        }
        builder = builder.num_threads(n);
    }
    let pool = builder.build().map_err(|e| {
        CliError::environment(anyhow::anyhow!("starting {:?} threads: {e}", args.threads))
    })?;
    pool.install(|| {
        if let Some(target) = args.segments {
            params.fibers = params
                .fibers_for_segments(target)
                .map_err(|e| CliError::usage(e.to_string()))?;
        }
        let start = Instant::now();
        let made = match format {
            Format::Fiblet => write_fiblet(&args, &params)?,
            _ => write_tractogram(&args.output, format, &params, args.quiet)?,
        };
        if !args.quiet {
            let secs = start.elapsed().as_secs_f64();
            eprintln!(
                "{}: {} fibers, {} points ({} segments) at {} mm, max angle {:.3}°, {}, seed {}; {:.1} s, {:.1} M points/s",
                args.output.display(),
                params.fibers,
                made.points,
                made.points - params.fibers,
                params.step_mm,
                params.max_angle_deg,
                params.preset.name(),
                params.seed,
                secs,
                made.points as f64 / secs.max(1e-9) / 1e6
            );
        }
        Ok(())
    })
}

struct Made {
    points: u64,
}

/// Fibers written so far, on stderr (hidden with --quiet; indicatif draws nothing when stderr
/// is not a terminal).
fn progress(params: &SynthParams, quiet: bool, output: &Path) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(params.fibers),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} [{bar:30}] {pos}/{len} fibers ({per_sec}, {eta})",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(format!("making {}", output.display()));
    bar
}

/// The header keys MRtrix3 writes for its trackers, so `tckinfo` and `fiblet info` show how
/// the file was made.
fn header(params: &SynthParams) -> Vec<(String, String)> {
    let method = match params.preset {
        Preset::Ifod => "iFOD1",
        Preset::SdStream => "SD_STREAM",
    };
    vec![
        ("generator".into(), "fiblet synth".into()),
        ("method".into(), format!("{method} (synthetic)")),
        ("step_size".into(), format!("{}", params.step_mm)),
        ("max_angle".into(), format!("{}", params.max_angle_deg)),
        ("seed".into(), format!("{}", params.seed)),
        ("synth_fibers".into(), format!("{}", params.fibers)),
    ]
}

/// A 1.25 mm RAS grid covering the envelope, for formats that need a reference (.trk, .trx).
fn spatial() -> SpatialHeader {
    let env = fiblet_synth::envelope();
    let vox = 1.25f64;
    let mut dims = [0u32; 3];
    let mut affine = [[0f64; 4]; 4];
    for k in 0..3 {
        dims[k] = ((env.max[k] - env.min[k]) as f64 / vox).ceil() as u32 + 1;
        affine[k][k] = vox;
        affine[k][3] = env.min[k] as f64;
    }
    affine[3][3] = 1.0;
    SpatialHeader::from_affine(affine, dims)
}

/// Points per chunk handed to writers: big enough to amortise per-chunk costs, small enough
/// that a batch of them per thread stays within a few hundred MiB.
fn chunk_fibers(params: &SynthParams) -> u64 {
    let points_per_fiber = fiblet_synth::PAPER_MEAN_LENGTH_MM / params.step_mm;
    ((1u64 << 20) as f64 / points_per_fiber).clamp(16.0, 65536.0) as u64
}

fn format_error(e: fiblet_format::FormatError) -> CliError {
    // Writing our own output: anything but a parameter problem is the environment's.
    match e {
        fiblet_format::FormatError::Parameter { .. } => CliError::usage(e.to_string()),
        other => CliError::environment(other),
    }
}

fn write_tractogram(
    path: &Path,
    format: Format,
    params: &SynthParams,
    quiet: bool,
) -> Result<Made, CliError> {
    let meta = Meta {
        format,
        spatial: format.needs_spatial_header().then(spatial),
        // Only .tck has free-text keys; the others would warn that they drop them.
        header: if format == Format::Tck {
            header(params)
        } else {
            Vec::new()
        },
        point_data: Vec::new(),
        streamline_data: Vec::new(),
    };
    let mut writer =
        TractogramWriter::create(path, &meta, &WriteOptions::default()).map_err(format_error)?;
    let mut points = 0u64;
    let bar = progress(params, quiet, path);
    fiblet_synth::for_each_chunk_ordered(
        params,
        chunk_fibers(params),
        |chunk| {
            let mut t = Tractogram::new();
            t.points = chunk.points;
            t.offsets = chunk.offsets;
            Ok::<_, CliError>(t)
        },
        |t| {
            points += t.points.len() as u64;
            bar.inc(t.n_streamlines() as u64);
            writer.write_chunk(&t).map_err(format_error)
        },
    )?;
    let warnings = writer.finish().map_err(format_error)?;
    bar.finish_and_clear();
    if !quiet {
        for w in warnings {
            eprintln!("warning: {w}");
        }
    }
    Ok(Made { points })
}

impl From<fiblet_synth::SynthError> for CliError {
    fn from(e: fiblet_synth::SynthError) -> Self {
        CliError::usage(e.to_string())
    }
}

fn codec_params(mode: &str, params: &SynthParams) -> Result<StreamParams, CliError> {
    // The envelope is known before any fiber exists, so the box is fixed up front.
    let env = fiblet_synth::envelope();
    let box_transform = BoxTransform::around(&[env.min, env.max]);
    match mode {
        "best" => Ok(StreamParams::best(box_transform)),
        "paper" => Ok(StreamParams::paper(
            box_transform,
            params.step_mm as f32,
            params.max_angle_deg as f32,
        )),
        other => Err(CliError::usage(format!(
            "--mode {other:?}: expected best or paper"
        ))),
    }
}

/// Fibers per encoder call: the encoder parallelises over groups of fibers inside a call, so a
/// call holds a few groups per thread; raw points exist for one call at a time (≈ 20 MiB per
/// thread at 0.1 mm).
fn fibers_per_encode(params: &SynthParams) -> u64 {
    let threads = fiblet_synth::rayon::current_num_threads() as u64;
    let per_thread = (2048.0 * 0.1 / params.step_mm).clamp(256.0, 65536.0) as u64;
    threads.max(1) * per_thread
}

/// Generates and encodes the tractogram in order, handing each encoded chunk to `sink` while
/// the next one is being made (generation and encoding in parallel on the pool, the sink on
/// one thread beside them). Memory: one call's raw points plus two encoded chunks.
fn encode_stream(
    params: &SynthParams,
    stream: StreamParams,
    mut sink: impl FnMut(&EncodedChunk) -> Result<(), CliError> + Send,
) -> Result<(Encoder, EncodeReport), CliError> {
    let mut encoder = Encoder::new(stream).map_err(|e| CliError::usage(e.to_string()))?;
    let mut report = EncodeReport::default();
    let per_call = fibers_per_encode(params);
    let calls = params.fibers.div_ceil(per_call);
    let mut pending: Option<EncodedChunk> = None;
    for call in 0..=calls {
        let range =
            (call < calls).then(|| call * per_call..((call + 1) * per_call).min(params.fibers));
        let previous = pending.take();
        let (sunk, made) = fiblet_synth::rayon::join(
            || previous.as_ref().map_or(Ok(()), &mut sink),
            || -> Result<Option<EncodedChunk>, CliError> {
                let Some(range) = range else { return Ok(None) };
                let chunk = fiblet_synth::generate_range_par(params, range.clone())?;
                let encoded = encoder
                    .encode_fibers(&chunk.points, &chunk.offsets, range.start)
                    // Our own fibers have a constant step and bounded turns: a refusal is a bug
                    // or an impossible setting, reported as such.
                    .map_err(|e| {
                        CliError::environment(anyhow::anyhow!("encoding fibers {range:?}: {e}"))
                    })?;
                Ok(Some(encoded))
            },
        );
        sunk?;
        if let Some(c) = &previous {
            report.merge(&c.report);
        }
        pending = made?;
    }
    Ok((encoder, report))
}

fn write_fiblet(args: &Args, params: &SynthParams) -> Result<Made, CliError> {
    let mut stream = codec_params(&args.mode, params)?;
    if let Some(beam) = args.beam {
        stream.beam_width = beam;
    }
    let meta = FibletMeta {
        source_format: "synth".into(),
        spatial: Some(SpatialHeaderJson::from(&spatial())),
        header: header(params),
        groups: Vec::new(),
    };
    let mut writer = FibletWriter::create(&args.output, meta, &[], &[]).map_err(format_error)?;
    let bar = progress(params, args.quiet, &args.output);
    let (encoder, report) = encode_stream(params, stream, |chunk| {
        bar.inc(chunk.fibers.len() as u64);
        writer.write_chunk(chunk, &[], &[]).map_err(format_error)
    })?;
    writer
        .finish(encoder.header(), &report)
        .map_err(format_error)?;
    bar.finish_and_clear();
    if !args.quiet {
        eprintln!(
            "{}: {} mode, {:.3} bytes/point, error mean {:.2} µm, max {:.2} µm",
            args.output.display(),
            args.mode,
            report.bytes_per_point(),
            report.mean_error_um(),
            report.max_error_um
        );
    }
    Ok(Made {
        points: encoder.header().point_count,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn args(line: &[&str]) -> Args {
        Cli::try_parse_from(std::iter::once("synth").chain(line.iter().copied()))
            .unwrap()
            .args
    }

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("fiblet-synth-cli-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn tck_has_the_requested_step_and_angle_and_same_bytes_for_1_and_2_threads() {
        let dir = scratch("tck");
        let one = dir.join("one.tck");
        let two = dir.join("two.tck");
        for (path, threads) in [(&one, "1"), (&two, "2")] {
            let p = path.to_str().unwrap();
            run(args(&[
                "-o",
                p,
                "--fibers",
                "300",
                "--step",
                "0.2",
                "--max-angle",
                "12",
                "--seed",
                "5",
                "--threads",
                threads,
                "--quiet",
            ]))
            .unwrap();
        }
        assert_eq!(std::fs::read(&one).unwrap(), std::fs::read(&two).unwrap());

        let t = fiblet_format::read(&one).unwrap();
        assert_eq!(t.n_streamlines(), 300);
        assert_eq!(t.header_value("step_size"), Some("0.2"));
        let m = fiblet_codec::measure(&t.points, &t.offsets).unwrap();
        // Constant to f32 rounding: every segment of every fiber, not just the mean.
        let tol = fiblet_synth::step_tolerance_mm() as f32 * 1.01;
        for f in &m.fibers {
            assert!(
                (f.min_step_mm - 0.2).abs() <= tol && (f.max_step_mm - 0.2).abs() <= tol,
                "{f:?}"
            );
        }
        assert!((m.mean_step_mm - 0.2).abs() <= tol);
        assert!(
            m.max_turn_deg <= 12.0 && m.max_turn_deg > 11.0,
            "{}",
            m.max_turn_deg
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn segments_target_and_other_formats() {
        let dir = scratch("formats");
        let trk = dir.join("s.trk");
        run(args(&[
            "-o",
            trk.to_str().unwrap(),
            "--segments",
            "2e5",
            "--step",
            "0.5",
            "--preset",
            "sdstream",
            "--quiet",
        ]))
        .unwrap();
        let t = fiblet_format::read(&trk).unwrap();
        let segments = (t.points.len() - t.n_streamlines()) as f64;
        assert!((segments - 2e5).abs() / 2e5 < 0.03, "{segments} segments");
        let vtk = dir.join("s.vtk");
        run(args(&[
            "-o",
            vtk.to_str().unwrap(),
            "--fibers",
            "20",
            "--quiet",
        ]))
        .unwrap();
        assert_eq!(fiblet_format::read(&vtk).unwrap().n_streamlines(), 20);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn refuses_overwrite_and_bad_flags_with_usage_errors() {
        let dir = scratch("refuse");
        let out = dir.join("x.tck");
        std::fs::write(&out, b"keep").unwrap();
        let p = out.to_str().unwrap();
        let code = |line: &[&str]| run(args(line)).unwrap_err().exit_code();
        assert_eq!(code(&["-o", p, "--fibers", "5"]), 1);
        assert_eq!(std::fs::read(&out).unwrap(), b"keep");
        run(args(&["-o", p, "--fibers", "5", "-f", "--quiet"])).unwrap();
        assert_ne!(std::fs::read(&out).unwrap(), b"keep");
        let fresh = dir.join("y.tck");
        let q = fresh.to_str().unwrap();
        assert_eq!(code(&["-o", q, "--step", "0"]), 1);
        assert_eq!(code(&["-o", q, "--max-angle", "100"]), 1);
        assert_eq!(code(&["-o", q, "--preset", "nope"]), 1);
        assert_eq!(code(&["-o", q, "--threads", "0"]), 1);
        assert_eq!(code(&["-o", dir.join("z.xyz").to_str().unwrap()]), 1);
        assert!(
            Cli::try_parse_from(["synth", "-o", q, "--fibers", "3", "--segments", "9"]).is_err()
        );
        assert!(!fresh.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn fiblet_output_reads_back_with_the_requested_step_and_angle() {
        let dir = scratch("fiblet");
        let out = dir.join("s.fiblet");
        run(args(&[
            "-o",
            out.to_str().unwrap(),
            "--fibers",
            "400",
            "--step",
            "0.2",
            "--max-angle",
            "10",
            "--mode",
            "paper",
            "--quiet",
        ]))
        .unwrap();
        let file = fiblet_format::fiblet_file::FibletFile::open(&out).unwrap();
        let t = file.to_tractogram().unwrap();
        assert_eq!(t.n_streamlines(), 400);
        let original = fiblet_synth::generate_range(
            &SynthParams {
                max_angle_deg: 10.0,
                ..SynthParams::new(400, 0.2)
            },
            0..400,
        )
        .unwrap();
        assert_eq!(t.offsets, original.offsets);
        let m = fiblet_codec::measure(&t.points, &t.offsets).unwrap();
        // Decoded: the codec's 16-bit anchors and quantised directions blur the step a little.
        assert!((m.mean_step_mm - 0.2).abs() < 0.002, "{}", m.mean_step_mm);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn encoded_stream_decodes_to_the_generated_fibers_whatever_the_threads() {
        let params = SynthParams::new(700, 0.25);
        let run_with = |threads: usize| {
            let pool = fiblet_synth::rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut blocks = Vec::new();
                let mut fibers = Vec::new();
                let mut next = 0;
                let (encoder, report) =
                    encode_stream(&params, codec_params("paper", &params).unwrap(), |c| {
                        assert_eq!(c.first_fiber, next);
                        next += c.fibers.len() as u64;
                        blocks.extend_from_slice(&c.blocks);
                        fibers.extend_from_slice(&c.fibers);
                        Ok(())
                    })
                    .unwrap();
                (encoder.header().clone(), blocks, fibers, report)
            })
        };
        let (header, blocks, fibers, report) = run_with(1);
        assert_eq!(run_with(2).1, blocks);
        assert_eq!(header.fiber_count, 700);
        assert_eq!(report.fibers, 700);
        let (points, offsets) = fiblet_codec::decode_sequential(&header, &blocks, &fibers).unwrap();
        let original = fiblet_synth::generate_range(&params, 0..700).unwrap();
        assert_eq!(offsets, original.offsets);
        let worst = points
            .iter()
            .zip(&original.points)
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0f32, f32::max))
            .fold(0f32, f32::max);
        // Paper-mode errors are tens of µm; a misplaced chunk would be off by centimetres.
        assert!(worst < 0.2, "worst decoded error {worst} mm");
    }
}
