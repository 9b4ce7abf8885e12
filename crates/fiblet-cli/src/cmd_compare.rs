//! `fiblet compare A B [--json]`: point error between two tractograms of the same topology
//! (same streamline count and points per streamline), e.g. an input and its fiblet round trip.
//! Both files are read side by side, chunk by chunk, so memory does not grow with them: the
//! mean and max are exact, the p99 comes from a histogram within 0.1 % of the exact value.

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
    /// From a histogram of 1024 bins per octave: at most 0.1 % above the exact p99.
    pub p99_um: f64,
    pub max_um: f64,
    /// Streamline holding the largest error (None when there are no points).
    pub worst_streamline: Option<u64>,
    /// Index of that point within its streamline.
    pub worst_point: Option<u64>,
}

fn input_error(e: FormatError) -> CliError {
    match e {
        e @ FormatError::Io { .. } => CliError::environment(e),
        e @ FormatError::Parameter { .. } => CliError::usage(e.to_string()),
        e => CliError::bad_input(e),
    }
}

/// Histogram bins per octave of the error (p99 within 2^-10 ≈ 0.1 % above the exact value).
const BINS_PER_OCTAVE_LOG2: u32 = 10;
/// Errors below 2^-30 µm share the first bin above zero; from 2^40 µm on, the last.
const MIN_EXP: i64 = -30;
const OCTAVES: usize = 70;

/// Point errors accumulated streamline by streamline: exact count, mean, max and worst point;
/// p99 from a histogram of 1024 bins per octave, so that memory does not grow with the input.
pub struct ErrorStats {
    sum: f64,
    max: f64,
    worst: Option<(u64, u64)>,
    points: u64,
    streamlines: u64,
    /// Bin 0: exact zeros; last bin: infinite (a NaN point counts as the worst error).
    hist: Vec<u64>,
}

impl Default for ErrorStats {
    fn default() -> Self {
        ErrorStats {
            sum: 0.0,
            max: -1.0,
            worst: None,
            points: 0,
            streamlines: 0,
            hist: vec![0; (OCTAVES << BINS_PER_OCTAVE_LOG2) + 2],
        }
    }
}

impl ErrorStats {
    /// The bin of `e` µm: its float's exponent and first 10 mantissa bits.
    fn bin(e: f64) -> usize {
        if e <= 0.0 {
            return 0;
        }
        let last = (OCTAVES << BINS_PER_OCTAVE_LOG2) + 1;
        if !e.is_finite() {
            return last;
        }
        let bits = e.to_bits() >> (52 - BINS_PER_OCTAVE_LOG2);
        let first = ((MIN_EXP + 1023) as u64) << BINS_PER_OCTAVE_LOG2;
        (bits.saturating_sub(first) as usize + 1).min(last - 1)
    }

    /// Upper edge (µm) of bin `i` ≥ 1.
    fn bin_top(i: usize) -> f64 {
        let first = ((MIN_EXP + 1023) as u64) << BINS_PER_OCTAVE_LOG2;
        f64::from_bits((first + i as u64) << (52 - BINS_PER_OCTAVE_LOG2))
    }

    /// One streamline of A against the same streamline of B (same length).
    pub fn add_streamline(&mut self, a: &[[f32; 3]], b: &[[f32; 3]]) {
        for (j, (p, q)) in a.iter().zip(b).enumerate() {
            let e = (0..3)
                .map(|k| (p[k] as f64 - q[k] as f64).powi(2))
                .sum::<f64>()
                .sqrt()
                * 1000.0;
            // a NaN point is the worst possible error, not a silently ignored one
            let e = if e.is_nan() { f64::INFINITY } else { e };
            self.sum += e;
            if e > self.max {
                self.max = e;
                self.worst = Some((self.streamlines, j as u64));
            }
            self.hist[Self::bin(e)] += 1;
        }
        self.points += a.len() as u64;
        self.streamlines += 1;
    }

    pub fn finish(&self) -> Comparison {
        let n = self.points;
        let p99 = if n == 0 {
            0.0
        } else {
            let k = ((n as f64 * 0.99).ceil() as u64).clamp(1, n);
            let mut seen = 0u64;
            let mut at = 0;
            for (i, &c) in self.hist.iter().enumerate() {
                seen += c;
                if seen >= k {
                    at = i;
                    break;
                }
            }
            match at {
                0 => 0.0,
                i if i == self.hist.len() - 1 => f64::INFINITY,
                i => Self::bin_top(i).min(self.max),
            }
        };
        Comparison {
            streamlines: self.streamlines,
            points: n,
            mean_um: if n == 0 { 0.0 } else { self.sum / n as f64 },
            p99_um: p99,
            max_um: self.max.max(0.0),
            worst_streamline: self.worst.map(|w| w.0),
            worst_point: self.worst.map(|w| w.1),
        }
    }
}

/// A tractogram's streamlines one by one, read chunk by chunk (bounded memory for `.tck`,
/// `.trk` and `.fiblet`).
struct Streamlines {
    reader: fiblet_format::TractogramReader,
    chunk: Option<fiblet_format::Tractogram>,
    next: usize,
}

impl Streamlines {
    fn open(path: &Path) -> Result<Streamlines, CliError> {
        Ok(Streamlines {
            reader: fiblet_format::TractogramReader::open(path).map_err(input_error)?,
            chunk: None,
            next: 0,
        })
    }

    fn next(&mut self) -> Result<Option<&[[f32; 3]]>, CliError> {
        while self
            .chunk
            .as_ref()
            .is_none_or(|c| self.next >= c.n_streamlines())
        {
            match self.reader.next_chunk().map_err(input_error)? {
                Some(c) => {
                    self.chunk = Some(c);
                    self.next = 0;
                }
                None => return Ok(None),
            }
        }
        let i = self.next;
        self.next += 1;
        Ok(self.chunk.as_ref().map(|c| c.streamline(i)))
    }

    /// How many streamlines are left (reads them all).
    fn count_rest(&mut self) -> Result<u64, CliError> {
        let mut n = 0;
        while self.next()?.is_some() {
            n += 1;
        }
        Ok(n)
    }
}

/// Streams A and B side by side, streamline by streamline.
fn compare_files(a: &Path, b: &Path) -> Result<Comparison, CliError> {
    let (mut ra, mut rb) = (Streamlines::open(a)?, Streamlines::open(b)?);
    let mut stats = ErrorStats::default();
    let topology = |what: String| {
        CliError::bad_input(anyhow::anyhow!(
            "{} vs {}: different topology: {what}",
            a.display(),
            b.display()
        ))
    };
    loop {
        let i = stats.streamlines;
        match (ra.next()?, rb.next()?) {
            (Some(x), Some(y)) if x.len() == y.len() => stats.add_streamline(x, y),
            (Some(x), Some(y)) => {
                return Err(topology(format!(
                    "streamline {i} has {} points in A and {} in B",
                    x.len(),
                    y.len()
                )))
            }
            (None, None) => return Ok(stats.finish()),
            (Some(_), None) => {
                let na = i + 1 + ra.count_rest()?;
                return Err(topology(format!("A has {na} streamlines, B has {i}")));
            }
            (None, Some(_)) => {
                let nb = i + 1 + rb.count_rest()?;
                return Err(topology(format!("A has {i} streamlines, B has {nb}")));
            }
        }
    }
}

pub fn run(mut args: Args) -> Result<(), CliError> {
    crate::stdio::input(&mut args.a)?;
    crate::stdio::input(&mut args.b)?;
    crate::args_check::input(&args.a)?;
    crate::args_check::input(&args.b)?;
    let c = compare_files(&args.a, &args.b)?;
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

    /// Two point sets of the same topology, in memory: what `compare_files` streams.
    fn compare(a: (&[[f32; 3]], &[u64]), b: (&[[f32; 3]], &[u64])) -> Result<Comparison, String> {
        let (pa, oa) = a;
        let (pb, ob) = b;
        if oa.len() != ob.len() {
            return Err(format!(
                "different topology: A has {} streamlines, B has {}",
                oa.len().saturating_sub(1),
                ob.len().saturating_sub(1)
            ));
        }
        let mut stats = ErrorStats::default();
        for (i, (x, y)) in oa.windows(2).zip(ob.windows(2)).enumerate() {
            let (sa, sb) = (
                pa.get(x[0] as usize..x[1] as usize),
                pb.get(y[0] as usize..y[1] as usize),
            );
            match (sa, sb) {
                (Some(sa), Some(sb)) if sa.len() == sb.len() => stats.add_streamline(sa, sb),
                _ => {
                    return Err(format!(
                        "different topology: streamline {i} has {} points in A and {} in B",
                        x[1].saturating_sub(x[0]),
                        y[1].saturating_sub(y[0])
                    ))
                }
            }
        }
        Ok(stats.finish())
    }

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

    /// The histogram's p99 is at or above the exact one and within 0.1 % of it, over errors
    /// spanning nine decades; zeros and NaN points land in their own bins.
    #[test]
    fn p99_is_within_a_bin_of_the_exact_one() {
        let n = 20_000usize;
        let a: Vec<[f32; 3]> = vec![[0.0; 3]; n];
        // errors from 1e-4 to 1e5 µm, spread log-uniformly, in a scrambled order
        let b: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let t = ((i * 7919) % n) as f64 / n as f64;
                [(1e-7 * 10f64.powf(9.0 * t)) as f32, 0.0, 0.0]
            })
            .collect();
        let offs = vec![0u64, 5000, 12000, n as u64];
        let c = compare((&a, &offs), (&b, &offs)).unwrap();
        let mut e: Vec<f64> = b.iter().map(|p| p[0] as f64 * 1000.0).collect();
        e.sort_by(f64::total_cmp);
        let exact = e[(n as f64 * 0.99).ceil() as usize - 1];
        assert!(
            c.p99_um >= exact && c.p99_um <= exact * (1.0 + 1.0 / 1024.0),
            "p99 {} against exact {exact}",
            c.p99_um
        );
        assert_eq!(c.max_um, e[n - 1]);
        assert!((c.mean_um - e.iter().sum::<f64>() / n as f64).abs() < 1e-9 * c.mean_um);
        // all equal: p99 is the max, zero stays zero, a NaN point is infinitely wrong
        let same = compare((&a, &offs), (&a, &offs)).unwrap();
        assert_eq!((same.p99_um, same.max_um, same.mean_um), (0.0, 0.0, 0.0));
        let mut nan = a.clone();
        for p in nan.iter_mut().take(300) {
            p[0] = f32::NAN;
        }
        let c = compare((&a, &offs), (&nan, &offs)).unwrap();
        assert!(c.p99_um.is_infinite() && c.max_um.is_infinite());
        assert_eq!(c.worst_streamline, Some(0));
    }

    /// Files are compared streamline by streamline across chunk boundaries (a `.tck` of more
    /// points than one chunk), with the same numbers as the whole-array comparison, and a
    /// missing streamline is named with both counts.
    #[test]
    fn files_compare_chunk_by_chunk() {
        use fiblet_format::{Tractogram, TractogramWriter, WriteOptions};
        let dir = tempfile::tempdir().unwrap();
        let mut ta = Tractogram::new();
        let mut tb = Tractogram::new();
        let len = 3000;
        let n = fiblet_format::CHUNK_POINTS / len * 2 + 7;
        for s in 0..n {
            let pa: Vec<[f32; 3]> = (0..len).map(|i| [i as f32 * 0.5, s as f32, 0.0]).collect();
            let pb: Vec<[f32; 3]> = pa
                .iter()
                .enumerate()
                .map(|(i, p)| [p[0], p[1], ((s * len + i) % 97) as f32 * 1e-5])
                .collect();
            ta.push_streamline(&pa);
            tb.push_streamline(&pb);
        }
        let write = |t: &Tractogram, name: &str| {
            let p = dir.path().join(name);
            let meta = fiblet_format::Meta::of(fiblet_format::Format::Tck, t);
            let mut w = TractogramWriter::create(&p, &meta, &WriteOptions::default()).unwrap();
            w.write_chunk(t).unwrap();
            w.finish().unwrap();
            p
        };
        let (fa, fb) = (write(&ta, "a.tck"), write(&tb, "b.tck"));
        let got = compare_files(&fa, &fb).unwrap();
        let want = compare((&ta.points, &ta.offsets), (&tb.points, &tb.offsets)).unwrap();
        assert_eq!(got, want);
        assert_eq!(got.streamlines, n as u64);
        let mut short = ta.clone();
        short.offsets.pop();
        short
            .points
            .truncate(*short.offsets.last().unwrap() as usize);
        let fs = write(&short, "short.tck");
        let e = compare_files(&fa, &fs).unwrap_err().to_string();
        assert!(
            e.contains(&format!("A has {n} streamlines, B has {}", n - 1)),
            "{e}"
        );
    }
}
