//! `fiblet bench codec [IN...] [--json F]`: bytes per point, error and throughput of every codec
//! mode and setting, with baselines (raw f32, f16, 16-bit grid + 2nd-order deltas + zstd, and
//! the same deltas' order-0 entropy as a bound).
//! A benchmark, not a test: numbers depend on the machine and its load.

use crate::cli_error::CliError;
use fiblet_codec::{
    decode_parallel_prefix, decode_sequential, encode, resample, CodecError, EncodeParams,
    Irregular, Mode,
};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Tractograms to measure (any format `fiblet` reads); none: a built-in synthetic set.
    pub inputs: Vec<PathBuf>,
    /// Also write all rows as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Threads for encode and decode (default 1: per-core throughput).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Only the default paper and best settings, the fast best search and the baselines.
    #[arg(long)]
    pub quick: bool,
}

/// One measured setting on one input.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    pub input: String,
    pub setting: String,
    pub points: u64,
    pub bytes_per_point: f64,
    pub mean_um: f64,
    pub p99_um: f64,
    pub max_um: f64,
    /// Points per second; None for baselines without a timed encoder.
    pub encode_pts_per_s: Option<f64>,
    pub decode_pts_per_s: Option<f64>,
    /// Decode in the GPU's parallel-prefix order (subgroup width 32), emulated on the CPU.
    pub decode_prefix32_pts_per_s: Option<f64>,
    /// Resampling applied first (input step not constant), with its own error in µm.
    pub resampled_max_um: Option<f64>,
}

fn settings(quick: bool) -> Vec<(String, EncodeParams)> {
    let mut v = vec![
        ("paper N60".to_string(), EncodeParams::paper()),
        ("best (default)".to_string(), EncodeParams::best()),
        ("best fast (beam 2)".to_string(), EncodeParams::best_fast()),
    ];
    if quick {
        return v;
    }
    for n in [12u16, 32, 124] {
        v.push((
            format!("best N{n}"),
            EncodeParams {
                points_per_fiblet: n,
                ..EncodeParams::best()
            },
        ));
    }
    v.push((
        "paper N124".into(),
        EncodeParams {
            points_per_fiblet: 124,
            ..EncodeParams::paper()
        },
    ));
    for k in [1u16, 2, 8] {
        v.push((
            format!("best beam {k}"),
            EncodeParams {
                beam_width: k,
                ..EncodeParams::best()
            },
        ));
    }
    v.push((
        "best compander off".into(),
        EncodeParams {
            compander_gamma: 1.0,
            ..EncodeParams::best()
        },
    ));
    v.push((
        "best compander 2.0".into(),
        EncodeParams {
            compander_gamma: 2.0,
            ..EncodeParams::best()
        },
    ));
    v.push((
        "best one cap".into(),
        EncodeParams {
            per_fiblet_caps: false,
            ..EncodeParams::best()
        },
    ));
    v.push((
        "best no cap search".into(),
        EncodeParams {
            cap_search: 0,
            ..EncodeParams::best()
        },
    ));
    v
}

fn err_um(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    (0..3)
        .map(|k| (a[k] as f64 - b[k] as f64).powi(2))
        .sum::<f64>()
        .sqrt()
        * 1000.0
}

fn stats(a: &[[f32; 3]], b: &[[f32; 3]]) -> (f64, f64, f64) {
    let mut e: Vec<f64> = a.iter().zip(b).map(|(p, q)| err_um(p, q)).collect();
    if e.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    let max = e.iter().cloned().fold(0.0, f64::max);
    let k = ((e.len() as f64 * 0.99).ceil() as usize).clamp(1, e.len()) - 1;
    let p99 = *e.select_nth_unstable_by(k, f64::total_cmp).1;
    (mean, p99, max)
}

/// f32 → IEEE half → f32, round to nearest (the precision TRX's float16 positions keep).
fn via_f16(x: f32) -> f32 {
    if !x.is_finite() || x == 0.0 {
        return x;
    }
    let a = x.abs();
    if a > 65504.0 {
        return f32::INFINITY.copysign(x);
    }
    // 11 significant bits; below 2⁻¹⁴ the spacing is fixed (subnormals)
    let e = a.log2().floor().max(-14.0);
    let ulp = (e - 10.0).exp2();
    ((a / ulp).round_ties_even() * ulp).copysign(x)
}

/// The 16-bit grid of the tractogram's box (the fiblet anchors' grid): quantised coordinates
/// per point, and the points they stand for.
fn grid16(points: &[[f32; 3]]) -> (Vec<[i64; 3]>, Vec<[f32; 3]>) {
    let bx = fiblet_codec::BoxTransform::around(points);
    let q: Vec<[i64; 3]> = points
        .iter()
        .map(|p| {
            [0, 1, 2].map(|k| {
                (((p[k] - bx.origin_mm[k]) / bx.scale_mm).clamp(0.0, 1.0) as f64 * 65535.0).round()
                    as i64
            })
        })
        .collect();
    let back = q
        .iter()
        .map(|c| [0, 1, 2].map(|k| bx.origin_mm[k] + bx.scale_mm * (c[k] as f32 / 65535.0)))
        .collect();
    (q, back)
}

/// Per fiber: the first grid point, then the first difference, then second-order differences
/// (what a smooth fiber makes small), each coordinate a symbol.
fn delta2_symbols(q: &[[i64; 3]], offsets: &[u64]) -> Vec<i64> {
    let mut out = Vec::with_capacity(q.len() * 3);
    for w in offsets.windows(2) {
        let f = &q[w[0] as usize..w[1] as usize];
        for (i, c) in f.iter().enumerate() {
            for k in 0..3 {
                out.push(match i {
                    0 => c[k],
                    1 => c[k] - f[0][k],
                    _ => c[k] - 2 * f[i - 1][k] + f[i - 2][k],
                });
            }
        }
    }
    out
}

/// Bytes per point of the deltas under an ideal order-0 entropy coder (a lower bound for any
/// coder that sees symbols one at a time), with 6 bytes per streamline start.
fn delta2_entropy_bpp(symbols: &[i64], points: usize, fibers: usize) -> f64 {
    let mut counts = std::collections::HashMap::<i64, u64>::new();
    for &d in symbols {
        *counts.entry(d).or_default() += 1;
    }
    let n = symbols.len() as f64;
    let bits: f64 = counts
        .values()
        .map(|&c| -(c as f64) * (c as f64 / n).log2())
        .sum();
    (bits / 8.0 + 6.0 * fibers as f64) / points.max(1) as f64
}

/// The grid + second-order deltas as a file would hold them: the point count of each fiber
/// and every symbol as zigzag LEB128 varints, the whole stream through zstd at `level`.
fn delta2_zstd(q: &[[i64; 3]], offsets: &[u64], level: i32) -> Result<Vec<u8>, CliError> {
    let mut raw = Vec::with_capacity(q.len() * 4);
    let mut put = |v: u64| {
        let mut v = v;
        while v >= 0x80 {
            raw.push((v as u8) | 0x80);
            v >>= 7;
        }
        raw.push(v as u8);
    };
    put(offsets.len() as u64 - 1);
    for w in offsets.windows(2) {
        put(w[1] - w[0]);
    }
    for d in delta2_symbols(q, offsets) {
        put(((d << 1) ^ (d >> 63)) as u64);
    }
    zstd::bulk::compress(&raw, level).map_err(CliError::environment)
}

/// Inverse of [`delta2_zstd`]: the grid points back (timed by the benchmark as its decode).
fn delta2_unzstd(bytes: &[u8], capacity: usize) -> Result<Vec<[i64; 3]>, CliError> {
    let raw = zstd::bulk::decompress(bytes, capacity).map_err(CliError::environment)?;
    let mut at = 0usize;
    let mut get = || {
        let mut v = 0u64;
        let mut shift = 0;
        while let Some(&b) = raw.get(at) {
            at += 1;
            v |= u64::from(b & 0x7F) << shift;
            shift += 7;
            if b < 0x80 {
                break;
            }
        }
        v
    };
    let fibers = get() as usize;
    let counts: Vec<usize> = (0..fibers).map(|_| get() as usize).collect();
    let mut out = Vec::with_capacity(counts.iter().sum());
    for n in counts {
        let start = out.len();
        for i in 0..n {
            let mut c = [0i64; 3];
            for (k, ck) in c.iter_mut().enumerate() {
                let z = get();
                let d = (z >> 1) as i64 ^ -((z & 1) as i64);
                let prev: &[[i64; 3]] = &out[start..];
                *ck = match i {
                    0 => d,
                    1 => prev[0][k] + d,
                    _ => d + 2 * prev[i - 1][k] - prev[i - 2][k],
                };
            }
            out.push(c);
        }
    }
    Ok(out)
}

/// The built-in input: smooth random fibers with a constant step (simple, deterministic).
fn synthetic(step: f32, fibers: usize) -> (Vec<[f32; 3]>, Vec<u64>) {
    let mut rng = 0x2545F4914F6CDD1Du64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut pts = Vec::new();
    let mut offs = vec![0u64];
    for _ in 0..fibers {
        let len_mm = 20.0 + 60.0 * (next() + 1.0);
        let n = (len_mm / step as f64) as usize;
        let mut p = [next() * 50.0, next() * 50.0, next() * 40.0];
        let mut d = [next(), next(), next()];
        let mut w = [0.0f64; 3];
        for _ in 0..n {
            pts.push([p[0] as f32, p[1] as f32, p[2] as f32]);
            for c in &mut w {
                *c = 0.95 * *c + 0.05 * next();
            }
            // curvature radius of a few mm at most
            for k in 0..3 {
                d[k] += w[k] * step as f64 * 0.5;
            }
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
            for k in 0..3 {
                d[k] /= l;
                p[k] += step as f64 * d[k];
            }
        }
        offs.push(pts.len() as u64);
    }
    (pts, offs)
}

fn bench_input(
    name: &str,
    points: Vec<[f32; 3]>,
    offsets: Vec<u64>,
    quick: bool,
    rows: &mut Vec<Row>,
) -> Result<(), CliError> {
    let mut points = points;
    let mut offsets = offsets;
    let mut resampled = None;
    if let Err(CodecError::StepNotConstant { .. }) =
        encode(&points, &offsets, &EncodeParams::best())
    {
        let m = fiblet_codec::measure(&points, &offsets).map_err(CliError::bad_input)?;
        let (p, o, r) = resample(&points, &offsets, m.mean_step_mm).map_err(CliError::bad_input)?;
        eprintln!(
            "{name}: step not constant, resampled to {:.4} mm (max {:.2} µm)",
            m.mean_step_mm, r.max_error_um
        );
        points = p;
        offsets = o;
        resampled = Some(r.max_error_um);
    }
    let n = points.len() as u64;
    let fibers = offsets.len() as u64 - 1;
    let base = |setting: &str, bpp: f64, e: (f64, f64, f64)| Row {
        input: name.to_string(),
        setting: setting.to_string(),
        points: n,
        bytes_per_point: bpp,
        mean_um: e.0,
        p99_um: e.1,
        max_um: e.2,
        encode_pts_per_s: None,
        decode_pts_per_s: None,
        decode_prefix32_pts_per_s: None,
        resampled_max_um: resampled,
    };
    let offs_bytes = 8.0 * fibers as f64 / n.max(1) as f64;
    rows.push(base(
        "raw f32 (tck-like)",
        12.0 + offs_bytes,
        (0.0, 0.0, 0.0),
    ));
    let h: Vec<[f32; 3]> = points.iter().map(|p| p.map(via_f16)).collect();
    rows.push(base("float16 (TRX)", 6.0 + offs_bytes, stats(&points, &h)));
    let (grid, back) = grid16(&points);
    let grid_error = stats(&points, &back);
    let symbols = delta2_symbols(&grid, &offsets);
    rows.push(base(
        "grid16 + delta2 entropy",
        delta2_entropy_bpp(&symbols, points.len(), fibers as usize),
        grid_error,
    ));
    for level in [3, 19] {
        let t = Instant::now();
        let bytes = delta2_zstd(&grid, &offsets, level)?;
        let te = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let decoded = delta2_unzstd(&bytes, symbols.len() * 10 + offsets.len() * 10 + 16)?;
        let td = t.elapsed().as_secs_f64();
        if decoded != grid {
            return Err(CliError::environment(anyhow::anyhow!(
                "{name}: the grid + delta2 + zstd baseline does not decode to its input"
            )));
        }
        let mut row = base(
            &format!("grid16 + delta2 + zstd -{level}"),
            bytes.len() as f64 / n.max(1) as f64,
            grid_error,
        );
        row.encode_pts_per_s = Some(n as f64 / te);
        row.decode_pts_per_s = Some(n as f64 / td);
        rows.push(row);
    }
    for (setting, mut params) in settings(quick) {
        params.irregular = Irregular::Encode;
        let t = Instant::now();
        let enc = match encode(&points, &offsets, &params) {
            Ok(e) => e,
            Err(e) => {
                eprintln!("{name} {setting}: {e}");
                continue;
            }
        };
        let te = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let (dec, _) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers)
            .map_err(CliError::bad_input)?;
        let td = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let _ = decode_parallel_prefix(&enc.header, &enc.blocks, &enc.fibers, 32)
            .map_err(CliError::bad_input)?;
        let tp = t.elapsed().as_secs_f64();
        let mut row = base(&setting, enc.report.bytes_per_point(), stats(&points, &dec));
        row.encode_pts_per_s = Some(n as f64 / te.max(1e-9));
        row.decode_pts_per_s = Some(n as f64 / td.max(1e-9));
        row.decode_prefix32_pts_per_s = Some(n as f64 / tp.max(1e-9));
        debug_assert!(enc.header.mode == Mode::Paper || enc.header.mode == Mode::Best);
        rows.push(row);
    }
    Ok(())
}

pub fn run(args: Args) -> Result<(), CliError> {
    if args.threads == 0 {
        return Err(CliError::usage("--threads must be at least 1"));
    }
    // the codec's parallel loops use rayon's global pool, sized on first use
    std::env::set_var("RAYON_NUM_THREADS", args.threads.to_string());
    let mut rows = Vec::new();
    if args.inputs.is_empty() {
        for step in [0.5f32, 0.1] {
            let (p, o) = synthetic(step, 2000);
            bench_input(
                &format!("synthetic step {step}"),
                p,
                o,
                args.quick,
                &mut rows,
            )?;
        }
    }
    for path in &args.inputs {
        let t = fiblet_format::read(path).map_err(|e| match e {
            fiblet_format::FormatError::Io { .. } => CliError::environment(e),
            other => CliError::bad_input(other),
        })?;
        bench_input(
            &path.display().to_string(),
            t.points,
            t.offsets,
            args.quick,
            &mut rows,
        )?;
    }
    println!(
        "{:<28} {:<26} {:>7} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9}",
        "input",
        "setting",
        "B/pt",
        "mean µm",
        "p99 µm",
        "max µm",
        "enc Mp/s",
        "dec Mp/s",
        "pfx Mp/s"
    );
    let m = |v: Option<f64>| {
        v.map(|x| format!("{:.2}", x / 1e6))
            .unwrap_or_else(|| "-".into())
    };
    for r in &rows {
        let input: String = r
            .input
            .chars()
            .rev()
            .take(28)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        println!(
            "{:<28} {:<26} {:>7.3} {:>8.3} {:>8.2} {:>8.2} {:>9} {:>9} {:>9}",
            input,
            r.setting,
            r.bytes_per_point,
            r.mean_um,
            r.p99_um,
            r.max_um,
            m(r.encode_pts_per_s),
            m(r.decode_pts_per_s),
            m(r.decode_prefix32_pts_per_s)
        );
    }
    if let Some(path) = &args.json {
        let s = serde_json::to_string_pretty(&rows).map_err(CliError::environment)?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, s)
            .map_err(|e| CliError::environment(anyhow::anyhow!("{}: {e}", tmp.display())))?;
        std::fs::rename(&tmp, path)
            .map_err(|e| CliError::environment(anyhow::anyhow!("{}: {e}", path.display())))?;
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn f16_keeps_eleven_bits() {
        assert_eq!(via_f16(1.0), 1.0);
        assert_eq!(via_f16(1.0 + 1.0 / 4096.0), 1.0);
        assert_eq!(via_f16(2049.0), 2048.0);
        assert!((via_f16(100.03) - 100.0).abs() < 1e-6);
    }

    #[test]
    fn grid_delta_zstd_round_trips_and_smooth_fibers_compress() {
        let (p, o) = synthetic(0.1, 30);
        let (grid, back) = grid16(&p);
        let (mean, _, max) = stats(&p, &back);
        // within half a grid cell per axis
        let cell_um = fiblet_codec::BoxTransform::around(&p).scale_mm as f64 / 65535.0 * 1e3;
        assert!(
            mean > 0.0 && max <= 0.5 * 3f64.sqrt() * cell_um * 1.001,
            "{mean} {max} µm"
        );
        let bytes = delta2_zstd(&grid, &o, 3).unwrap();
        assert_eq!(delta2_unzstd(&bytes, grid.len() * 40).unwrap(), grid);
        let bpp = bytes.len() as f64 / p.len() as f64;
        let bound = delta2_entropy_bpp(&delta2_symbols(&grid, &o), p.len(), o.len() - 1);
        // smooth fibers: second differences are small, far under the 6 bytes of the grid
        assert!(bpp < 3.0 && bound < bpp + 0.5, "{bpp} {bound}");
    }

    #[test]
    fn synthetic_has_constant_step() {
        let (p, o) = synthetic(0.5, 20);
        let m = fiblet_codec::measure(&p, &o).unwrap();
        assert!(m.worst_spread.map_or(0.0, |w| w.1) < 1e-3);
        assert!((m.mean_step_mm - 0.5).abs() < 1e-4);
    }
}
