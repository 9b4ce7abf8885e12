//! `fiblet compare A B [--json]`: point error between two tractograms of the same topology
//! (same streamline count and points per streamline), e.g. an input and its fiblet round trip.

use crate::cli_error::CliError;
use fiblet_format::FormatError;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Reference tractogram.
    pub a: PathBuf,
    /// Tractogram to measure against A (same topology).
    pub b: PathBuf,
    /// Print the result as one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Point errors in µm between two tractograms of one topology.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Comparison {
    pub streamlines: u64,
    pub points: u64,
    pub mean_um: f64,
    pub p99_um: f64,
    pub max_um: f64,
    /// Streamline holding the largest error (None when there are no points).
    pub worst_streamline: Option<u64>,
    /// Index of that point within its streamline.
    pub worst_point: Option<u64>,
}

fn read(path: &Path) -> Result<(Vec<[f32; 3]>, Vec<u64>), CliError> {
    match fiblet_format::read(path) {
        Ok(t) => Ok((t.points, t.offsets)),
        Err(e @ FormatError::Io { .. }) => Err(CliError::environment(e)),
        Err(e @ FormatError::Parameter { .. }) => Err(CliError::usage(e.to_string())),
        Err(e) => Err(CliError::bad_input(e)),
    }
}

/// Compares two point sets of the same topology; an error names the first difference.
pub fn compare(a: (&[[f32; 3]], &[u64]), b: (&[[f32; 3]], &[u64])) -> Result<Comparison, String> {
    let (pa, oa) = a;
    let (pb, ob) = b;
    if oa.len() != ob.len() {
        return Err(format!(
            "different topology: A has {} streamlines, B has {}",
            oa.len().saturating_sub(1),
            ob.len().saturating_sub(1)
        ));
    }
    if let Some(i) = oa
        .windows(2)
        .zip(ob.windows(2))
        .position(|(x, y)| x[1] - x[0] != y[1] - y[0])
    {
        return Err(format!(
            "different topology: streamline {i} has {} points in A and {} in B",
            oa[i + 1] - oa[i],
            ob[i + 1] - ob[i]
        ));
    }
    if pa.len() != pb.len() {
        return Err(format!("A has {} points, B has {}", pa.len(), pb.len()));
    }
    let mut errs: Vec<f64> = Vec::with_capacity(pa.len());
    let mut sum = 0.0;
    let mut max = -1.0f64;
    let mut worst = None;
    for (i, (p, q)) in pa.iter().zip(pb).enumerate() {
        let e = (0..3)
            .map(|k| (p[k] as f64 - q[k] as f64).powi(2))
            .sum::<f64>()
            .sqrt()
            * 1000.0;
        // a NaN point is the worst possible error, not a silently ignored one
        let e = if e.is_nan() { f64::INFINITY } else { e };
        sum += e;
        if e > max {
            max = e;
            worst = Some(i as u64);
        }
        errs.push(e);
    }
    let p99 = if errs.is_empty() {
        0.0
    } else {
        let k = ((errs.len() as f64 * 0.99).ceil() as usize).clamp(1, errs.len()) - 1;
        *errs.select_nth_unstable_by(k, f64::total_cmp).1
    };
    let (worst_streamline, worst_point) = match worst {
        Some(i) => {
            // offsets are sorted: the streamline is the last one starting at or before i
            let s = oa.partition_point(|&o| o <= i) - 1;
            (Some(s as u64), Some(i - oa[s]))
        }
        None => (None, None),
    };
    Ok(Comparison {
        streamlines: oa.len().saturating_sub(1) as u64,
        points: pa.len() as u64,
        mean_um: if pa.is_empty() {
            0.0
        } else {
            sum / pa.len() as f64
        },
        p99_um: p99,
        max_um: max.max(0.0),
        worst_streamline,
        worst_point,
    })
}

pub fn run(args: Args) -> Result<(), CliError> {
    let a = read(&args.a)?;
    let b = read(&args.b)?;
    let c = compare((&a.0, &a.1), (&b.0, &b.1)).map_err(|e| {
        CliError::bad_input(anyhow::anyhow!(
            "{} vs {}: {e}",
            args.a.display(),
            args.b.display()
        ))
    })?;
    if args.json {
        let s = serde_json::to_string_pretty(&c).map_err(CliError::environment)?;
        println!("{s}");
    } else {
        println!("streamlines {}  points {}", c.streamlines, c.points);
        println!(
            "error µm: mean {:.3}  p99 {:.3}  max {:.3}",
            c.mean_um, c.p99_um, c.max_um
        );
        if let (Some(s), Some(p)) = (c.worst_streamline, c.worst_point) {
            println!("worst: streamline {s}, point {p}");
        }
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn measures_error_and_names_worst_streamline() {
        let a = vec![[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        let mut b = a.clone();
        b[2][1] += 0.003; // 3 µm on streamline 1, point 0
        let offs = vec![0u64, 2, 3];
        let c = compare((&a, &offs), (&b, &offs)).unwrap();
        assert!((c.max_um - 3.0).abs() < 0.01);
        assert_eq!(c.worst_streamline, Some(1));
        assert_eq!(c.worst_point, Some(0));
        assert!((c.mean_um - 1.0).abs() < 0.01);
        let other = vec![0u64, 1, 3];
        assert!(compare((&a, &offs), (&b, &other))
            .unwrap_err()
            .contains("streamline 0"));
    }
}
