//! `fiblet extract`: writes the fibers chosen by ids, or by the criteria and cuts `render`
//! takes (a fiber is written whole when the criteria keep it and at least one of its points
//! survives every cut), with their per-point and per-streamline data, in any format.

use std::path::PathBuf;

use anyhow::Context as _;

use crate::cli_error::CliError;

#[derive(clap::Args, Debug)]
pub struct Args {
    pub input: PathBuf,
    pub output: PathBuf,
    /// Fibers by index, 0-based: 3,17,40-45 (with criteria and cuts: those of them kept).
    #[arg(long)]
    pub ids: Option<String>,
    #[command(flatten)]
    pub select: crate::look::SelectArgs,
    #[arg(short, long)]
    pub force: bool,
}

pub fn run(args: Args) -> Result<(), CliError> {
    if args.output.exists() && !args.force {
        return Err(CliError::usage(format!(
            "{} exists; pass -f to overwrite",
            args.output.display()
        )));
    }
    let t = crate::look::host_tractogram(Some(&args.input))?;
    let n = t.offsets.len() - 1;
    let mut crit = args.select.criteria(&t)?;
    if let Some(ids) = &args.ids {
        crit.ids = Some(crate::look::parse_ids(ids, n)?);
    }
    let cuts = args.select.cuts()?;
    let keep = fiblet_gpu::criteria::visible_fibers(&t.points, &t.offsets, &crit, &cuts);
    let out = fiblet_format::open::subset(&t, &keep);
    let name = args.output.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".fiblet") {
        let enc = crate::cmd_render::compress(&out.points, &out.offsets)?;
        fiblet_format::fiblet_file::write_fiblet(
            &args.output,
            &enc,
            Default::default(),
            &out.point_data,
            &out.streamline_data,
        )
        .with_context(|| format!("writing {}", args.output.display()))
        .map_err(CliError::environment)?;
    } else {
        for w in fiblet_format::write(&args.output, &out, &Default::default())
            .with_context(|| format!("writing {}", args.output.display()))
            .map_err(CliError::environment)?
        {
            eprintln!("warning: {w}");
        }
    }
    eprintln!(
        "{}: {} of {n} fibers, {} points",
        args.output.display(),
        out.offsets.len() - 1,
        out.points.len()
    );
    Ok(())
}
