//! `fiblet convert IN OUT [-f] [--reference FILE] [--quiet]`: format by extension, streamed
//! chunk by chunk for tck/trk inputs, written to a temporary file and renamed on success.
//! A `.fiblet` output is compressed with fiblet-codec (`--mode`, `--points-per-fiblet`,
//! `--resample`, `--report`), and a `.fiblet.zst` output is that file compressed at rest with
//! zstd (`--zstd-level`); a `.fiblet` or `.fiblet.zst` input is decoded like any other format.

use crate::cli_error::CliError;
use crate::cmd_info::input_error;
use fiblet_format::{Format, FormatError, TractogramReader, TractogramWriter, WriteOptions};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Input tractogram (.tck, .trk, .vtk, .trx, .fiblet, .fiblet.zst, .fft; `-`: a .tck on
    /// standard input); never modified.
    pub input: PathBuf,
    /// Output path; the extension picks the format (`-`: a .tck on standard output).
    pub output: PathBuf,
    /// Overwrite OUT if it exists.
    #[arg(short, long)]
    pub force: bool,
    /// Spatial reference for outputs that need one (.trk, .trx) when the input has none:
    /// a NIfTI image (.nii, .nii.gz), an MRtrix image (.mif, .mif.gz) or a tractogram with a
    /// header (.trk, .trx).
    #[arg(long, value_name = "FILE")]
    pub reference: Option<PathBuf>,
    /// With --reference: streamlines outside the reference's volume are an error (exit 2)
    /// instead of a warning (DIPY refuses such files; scilpy warns).
    #[arg(long)]
    pub strict_reference: bool,
    /// Write .vtk as ASCII instead of BINARY.
    #[arg(long)]
    pub vtk_ascii: bool,
    /// No progress bar.
    #[arg(short, long)]
    pub quiet: bool,
    /// Codec mode for a .fiblet output: best (lower error; the default) or paper (the
    /// paper's encoding, faster to encode). From a .fiblet to a .fiblet or .fiblet.zst, any
    /// codec option re-encodes; without one the container is copied or packed as it is.
    #[arg(long)]
    pub mode: Option<String>,
    /// Points per fiblet for a .fiblet output: a multiple of 4 from 12 to 124 [default: 60].
    #[arg(long)]
    pub points_per_fiblet: Option<u16>,
    /// Best mode: partial code sequences kept by the beam search (1 = greedy, faster).
    #[arg(long)]
    pub beam: Option<u16>,
    /// Resample every streamline to this constant step (mm) before compressing; needed for
    /// tractograms whose step is not constant (iFOD2, resampled or compressed files).
    #[arg(long, value_name = "MM", allow_negative_numbers = true)]
    pub resample: Option<f32>,
    /// A streamline whose step is not constant (beyond the tolerance and the coordinates'
    /// precision): refuse (the default, naming it) or encode it as it is, its larger error
    /// reported.
    #[arg(long, value_name = "refuse|encode")]
    pub irregular_step: Option<String>,
    /// A guaranteed bound (µm) on every decoded point's distance to its input point, for every
    /// decoder (CPU sequential and f64, GPU subgroup orders with a float32 margin), checked by
    /// the encoder; fiblets are shortened (fresh anchors) where needed, the bytes per point
    /// paid for it reported; a streamline that cannot be held is an error naming it and the
    /// bound reachable. Reads the whole input (no two-pass streaming); CPU encoder only.
    #[arg(long, value_name = "UM")]
    pub max_error: Option<f64>,
    /// Write the encoder's error report (JSON) here.
    #[arg(long, value_name = "F.json")]
    pub report: Option<PathBuf>,
    /// Where a .fiblet output's code search runs: auto (the default: the GPU's where a
    /// Vulkan GPU, not a CPU rasterizer such as lavapipe, with 64-bit floats is present and
    /// the settings run there, i.e. no --max-error and beams up to 8; else the CPU's), cpu, or
    /// gpu (both modes, beams up to 8; the codec still measures, checks and reports, and the
    /// file is the CPU encoder's, byte for byte).
    #[arg(long, value_name = "auto|cpu|gpu")]
    pub encoder: Option<String>,
    /// With --encoder gpu: the first Vulkan device whose name contains this.
    #[arg(long)]
    pub device: Option<String>,
    /// zstd level (1-22) of a .fiblet.zst output, an archive of the .fiblet compressed at rest
    /// (read back like a .fiblet; 9 unless given).
    #[arg(long, value_name = "LEVEL", allow_negative_numbers = true)]
    pub zstd_level: Option<i32>,
}

fn format_arg(p: &Path, role: &str) -> Result<Format, CliError> {
    Format::from_path(p).ok_or_else(|| {
        CliError::usage(format!(
            "{role} {}: unknown extension (expected .tck, .trk, .vtk, .trx, .fiblet or .fiblet.zst)",
            p.display()
        ))
    })
}

pub fn run(mut args: Args) -> Result<(), CliError> {
    crate::stdio::input(&mut args.input)?;
    crate::args_check::input(&args.input)?;
    let in_fmt = format_arg(&args.input, "input")?;
    // `-`: a .tck on standard output
    let out_fmt = if crate::stdio::is_std(&args.output) {
        Format::Tck
    } else {
        format_arg(&args.output, "output")?
    };
    let mut outs = vec![("output", args.output.as_path())];
    if let Some(report) = &args.report {
        outs.push(("--report", report.as_path()));
    }
    crate::outputs::check(&outs, &[args.input.as_path()], args.force)?;
    // checked before any encoding, which may take long
    if let Some(step) = args.resample {
        crate::args_check::positive("--resample", step)?;
    }
    if let Some(level) = args.zstd_level {
        fiblet_format::fiblet_file::check_archive_level(&args.output, level)
            .map_err(|e| CliError::usage(format!("--zstd-level: {e}")))?;
    }
    args.check_applicable(out_fmt)?;
    let reference = match &args.reference {
        Some(p) => Some(fiblet_format::read_reference(p).map_err(input_error)?),
        None => None,
    };
    let opts = WriteOptions {
        reference,
        vtk_ascii: args.vtk_ascii,
    };
    match (in_fmt, out_fmt) {
        (Format::Fiblet, Format::Fiblet) if !args.asks_to_encode() => repack(&args),
        (_, Format::Fiblet) => crate::cmd_convert_fiblet::compress(&args),
        _ => convert_files(&args, &opts),
    }
}

impl Args {
    /// The codec mode asked for (best unless `--mode`).
    pub fn mode(&self) -> &str {
        self.mode.as_deref().unwrap_or("best")
    }

    /// Points per fiblet asked for (the codec's default unless `--points-per-fiblet`).
    pub fn points_per_fiblet(&self) -> u16 {
        self.points_per_fiblet
            .unwrap_or(fiblet_codec::EncodeParams::default().points_per_fiblet)
    }

    /// An option that does not apply to the chosen output is a usage error, the same way for
    /// each: the codec's options need a .fiblet output, --vtk-ascii a .vtk one, --reference a
    /// .trk or .trx one.
    fn check_applicable(&self, out: Format) -> Result<(), CliError> {
        let na = |option: &str, needs: &str| {
            Err(CliError::usage(format!(
                "{option} does not apply to {} (it applies to {needs} outputs)",
                self.output.display()
            )))
        };
        if out != Format::Fiblet {
            let codec = [
                ("--mode", self.mode.is_some()),
                ("--points-per-fiblet", self.points_per_fiblet.is_some()),
                ("--beam", self.beam.is_some()),
                ("--max-error", self.max_error.is_some()),
                ("--resample", self.resample.is_some()),
                ("--irregular-step", self.irregular_step.is_some()),
                ("--report", self.report.is_some()),
                ("--encoder", self.encoder.is_some()),
                ("--device", self.device.is_some()),
            ];
            if let Some((option, _)) = codec.iter().find(|(_, given)| *given) {
                return na(option, ".fiblet and .fiblet.zst");
            }
        }
        if self.vtk_ascii && out != Format::Vtk {
            return na("--vtk-ascii", ".vtk");
        }
        if self.strict_reference && self.reference.is_none() {
            return Err(CliError::usage("--strict-reference needs --reference FILE"));
        }
        if self.reference.is_some() && !matches!(out, Format::Trk | Format::Trx) {
            return na("--reference", ".trk and .trx");
        }
        Ok(())
    }

    /// Whether any option of the encoder was given (then a .fiblet input is re-encoded).
    fn asks_to_encode(&self) -> bool {
        self.mode.is_some()
            || self.points_per_fiblet.is_some()
            || self.beam.is_some()
            || self.max_error.is_some()
            || self.resample.is_some()
            || self.irregular_step.is_some()
            || self.report.is_some()
            || self.encoder.is_some()
            || self.device.is_some()
    }
}

/// `.fiblet` to `.fiblet` or `.fiblet.zst` (and back) without an encoder option: the same
/// container, copied or (un)packed byte for byte; re-encoding would add the codec's error again.
fn repack(args: &Args) -> Result<(), CliError> {
    let file = fiblet_format::fiblet_file::FibletFile::open(&args.input).map_err(input_error)?;
    file.write_container(&args.output, args.zstd_level)
        .map_err(output_error)?;
    if !args.quiet {
        eprintln!(
            "wrote {} (the container of {}, not re-encoded: pass --mode to re-encode)",
            args.output.display(),
            args.input.display()
        );
    }
    Ok(())
}

/// A progress bar on stderr over the bytes of an input (hidden with `--quiet`).
pub(crate) fn byte_progress(quiet: bool, total: u64, msg: String) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::with_draw_target(
        Some(total),
        indicatif::ProgressDrawTarget::stderr(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} [{bar:30}] {bytes}/{total_bytes} ({bytes_per_sec}, {eta})",
    ) {
        b.set_style(style.progress_chars("=> "));
    }
    b.set_message(msg);
    b
}

fn output_error(e: FormatError) -> CliError {
    match e {
        FormatError::Parameter { .. } => CliError::usage(e.to_string()),
        FormatError::Io { .. } => CliError::environment(e),
        _ => CliError::bad_input(e),
    }
}

/// Between-file formats: read chunks, write chunks, finish. Memory stays bounded for tck/trk
/// inputs into tck/trk outputs; vtk/trx sides are whole-file by layout.
fn convert_files(args: &Args, opts: &WriteOptions) -> Result<(), CliError> {
    let mut reader = TractogramReader::open(&args.input).map_err(input_error)?;
    if args.reference.is_some() && reader.meta().spatial.is_some() {
        eprintln!(
            "warning: {} has its own spatial header, which is kept; --reference is not used",
            args.input.display()
        );
    }
    let mut writer =
        TractogramWriter::create(&args.output, reader.meta(), opts).map_err(output_error)?;
    // the reference is used: its volume should hold the streamlines
    let mut in_volume = match (&opts.reference, reader.meta().spatial.is_some()) {
        (Some(r), false) => VolumeCheck::new(r),
        _ => None,
    };
    let bar = byte_progress(
        args.quiet,
        reader.progress().1,
        format!("converting {}", args.input.display()),
    );
    let mut streamlines = 0u64;
    while let Some(chunk) = reader.next_chunk().map_err(input_error)? {
        streamlines += chunk.n_streamlines() as u64;
        if let Some(v) = &mut in_volume {
            v.add(
                &chunk.points,
                &chunk.offsets,
                streamlines - chunk.n_streamlines() as u64,
            );
        }
        writer.write_chunk(&chunk).map_err(output_error)?;
        bar.set_position(reader.progress().0);
    }
    if let Some(v) = &in_volume {
        v.finish(args)?;
    }
    writer.set_groups(reader.groups());
    writer.set_group_data(reader.group_data());
    let mut warnings: Vec<String> = reader.warnings().iter().map(|w| w.to_string()).collect();
    let written = writer.finish().map_err(output_error)?;
    bar.finish_and_clear();
    warnings.extend(written.iter().map(|w| w.to_string()));
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    if !args.quiet {
        eprintln!(
            "wrote {} ({} streamlines)",
            args.output.display(),
            streamlines
        );
    }
    Ok(())
}

/// Whether the streamlines lie inside a reference's volume: every point's voxel coordinates
/// (voxel centres at integers) within [−0.5, dim − 0.5], as DIPY's bounding-box check has it.
struct VolumeCheck {
    ras_to_vox: [[f64; 4]; 4],
    dims: [u32; 3],
    outside_points: u64,
    first_outside: Option<u64>,
    lo: [f64; 3],
    hi: [f64; 3],
}

impl VolumeCheck {
    fn new(r: &fiblet_format::SpatialHeader) -> Option<Self> {
        Some(VolumeCheck {
            ras_to_vox: fiblet_format::space::invert_affine(&r.vox_to_ras)?,
            dims: r.dimensions,
            outside_points: 0,
            first_outside: None,
            lo: [f64::INFINITY; 3],
            hi: [f64::NEG_INFINITY; 3],
        })
    }

    fn add(&mut self, points: &[[f32; 3]], offsets: &[u64], first: u64) {
        for (i, w) in offsets.windows(2).enumerate() {
            for p in &points[w[0] as usize..w[1] as usize] {
                let q = [p[0] as f64, p[1] as f64, p[2] as f64];
                let v = fiblet_format::space::apply(&self.ras_to_vox, q);
                let mut outside = false;
                for (k, &x) in v.iter().enumerate() {
                    self.lo[k] = self.lo[k].min(x);
                    self.hi[k] = self.hi[k].max(x);
                    let top = self.dims[k] as f64 - 0.5 + 1e-3;
                    outside |= x.is_nan() || x < -0.5 - 1e-3 || x > top;
                }
                if outside {
                    self.outside_points += 1;
                    self.first_outside.get_or_insert(first + i as u64);
                }
            }
        }
    }

    fn finish(&self, args: &Args) -> Result<(), CliError> {
        let Some(first) = self.first_outside else {
            return Ok(());
        };
        let r = args.reference.as_deref().unwrap_or(Path::new(""));
        let msg = format!(
            "{}: {} points (the first in streamline {first}) lie outside the volume of the \
             reference {} (voxel coordinates from [{:.1}, {:.1}, {:.1}] to [{:.1}, {:.1}, {:.1}], \
             dimensions {}×{}×{}); DIPY refuses such a file",
            args.input.display(),
            self.outside_points,
            r.display(),
            self.lo[0],
            self.lo[1],
            self.lo[2],
            self.hi[0],
            self.hi[1],
            self.hi[2],
            self.dims[0],
            self.dims[1],
            self.dims[2]
        );
        if args.strict_reference {
            return Err(CliError::bad_input(anyhow::anyhow!("{msg}")));
        }
        eprintln!("warning: {msg} (--strict-reference makes this an error)");
        Ok(())
    }
}
