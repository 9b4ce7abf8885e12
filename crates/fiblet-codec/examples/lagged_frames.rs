//! What a future bitstream with "lagged" frames would gain: a simulation, in f64, of best mode's
//! beam search with the frame that carries the cap following only a fraction β of each turn
//! (β = 1 is today's codec), on `.tck` files:
//!
//! `cargo run --release -p fiblet-codec --example lagged_frames -- [--betas 1,0.5,0.25]
//! [--max-fibers N] FILE.tck...`
//!
//! Each step's direction is `F · v(code)` (the code's direction in the cap around the frame's
//! axis), then the frame moves by `K(code)`, the rotation towards the code's direction by β of
//! its angle: a product of per-code matrices, so the GPU's parallel-prefix decode still applies.
//! With β < 1 the cap is centred on a running average of past directions instead of the last
//! one. Same caps, compander, sunflower codes, beam width (4) and candidates (7) as best mode;
//! the cap of each fiblet is chosen among three around its sharpest residual turn by mean square
//! plus max square error, as best mode does; anchors are exact (no 16-bit grid), so errors are a
//! little below the real codec's. The real best mode's numbers are printed alongside for
//! comparison. A design measurement, not a test and not the codec.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use fiblet_codec::{encode, rotation_table, EncodeParams, Irregular, Mode, BEST_CAPS_DEG};
use rayon::prelude::*;

type M3 = [[f64; 3]; 3];

const N: usize = 60;
const BEAM: usize = 4;
const CANDIDATES: usize = 7;

fn read_tck(path: &str) -> Vec<Vec<[f64; 3]>> {
    let bytes = std::fs::read(path).expect("read");
    let end = bytes.windows(4).position(|w| w == b"END\n").expect("END");
    let head = String::from_utf8_lossy(&bytes[..end]);
    let data: usize = head
        .lines()
        .find_map(|l| l.strip_prefix("file:"))
        .map(|v| v.trim().trim_start_matches('.').trim().parse().unwrap())
        .expect("file:");
    let mut fibers = vec![Vec::new()];
    for c in bytes[data..].chunks_exact(12) {
        let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().unwrap()) as f64;
        let p = [f(0), f(4), f(8)];
        if p[0].is_infinite() {
            break;
        }
        if p[0].is_nan() {
            fibers.push(Vec::new());
            continue;
        }
        fibers.last_mut().unwrap().push(p);
    }
    fibers.retain(|f| f.len() >= 2);
    fibers
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> [f64; 3] {
    let l = dot(a, a).sqrt();
    [a[0] / l, a[1] / l, a[2] / l]
}
fn mul(a: &M3, b: &M3) -> M3 {
    let mut m = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            m[r][c] = a[r][0] * b[0][c] + a[r][1] * b[1][c] + a[r][2] * b[2][c];
        }
    }
    m
}
fn apply(a: &M3, v: [f64; 3]) -> [f64; 3] {
    [dot(a[0], v), dot(a[1], v), dot(a[2], v)]
}
fn apply_t(a: &M3, v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[1][0] * v[1] + a[2][0] * v[2],
        a[0][1] * v[0] + a[1][1] * v[1] + a[2][1] * v[2],
        a[0][2] * v[0] + a[1][2] * v[1] + a[2][2] * v[2],
    ]
}

/// The rotation taking X to unit `d` about X × d (rows); well defined for d ≠ −X.
fn min_rotation(d: [f64; 3]) -> M3 {
    let (x, y, z) = (d[0], d[1], d[2]);
    if x < 0.0 {
        // turn the rotation of −d by π about its x axis
        let m = min_rotation([-x, -y, -z]);
        return [
            [-m[0][0], -m[0][1], m[0][2]],
            [-m[1][0], -m[1][1], m[1][2]],
            [-m[2][0], -m[2][1], m[2][2]],
        ];
    }
    let h = 1.0 / (1.0 + x);
    [
        [x, -y, -z],
        [y, 1.0 - y * y * h, -y * z * h],
        [z, -y * z * h, 1.0 - z * z * h],
    ]
}

/// The unit vector at `beta` of the angle from X to `d`, same azimuth.
fn partial(d: [f64; 3], beta: f64) -> [f64; 3] {
    let th = d[0].clamp(-1.0, 1.0).acos();
    let s = (d[1] * d[1] + d[2] * d[2]).sqrt();
    if s < 1e-15 {
        return [1.0, 0.0, 0.0];
    }
    let b = beta * th;
    [b.cos(), b.sin() * d[1] / s, b.sin() * d[2] / s]
}

struct Cap {
    v: Vec<[f64; 3]>,
    k: Vec<M3>,
}

fn caps(beta: f64) -> Vec<Cap> {
    BEST_CAPS_DEG
        .iter()
        .map(|&c| {
            let lut = rotation_table(Mode::Best, c, fiblet_codec::BEST_COMPANDER_GAMMA);
            let v: Vec<[f64; 3]> = lut
                .iter()
                .map(|m| norm([m[0] as f64, m[3] as f64, m[6] as f64]))
                .collect();
            let k = v.iter().map(|&d| min_rotation(partial(d, beta))).collect();
            Cap { v, k }
        })
        .collect()
}

/// Angle between unit vectors, degrees.
fn angle(a: [f64; 3], b: [f64; 3]) -> f64 {
    dot(a, b).clamp(-1.0, 1.0).acos().to_degrees()
}

#[derive(Clone)]
struct Path {
    f: M3,
    o: [f64; 3],
    sum: f64,
    max: f64,
    errs: Vec<f64>,
}

/// Beam search of one block (points `t`, t.len() ≥ 3) with cap `cap`: squared errors per point.
fn block(cap: &Cap, t: &[[f64; 3]], step: f64) -> Path {
    let p1 = t[1];
    let f1 = min_rotation(norm(sub(t[1], t[0])));
    let mut beams = vec![Path {
        f: f1,
        o: [0.0; 3],
        sum: 0.0,
        max: 0.0,
        errs: vec![0.0, 0.0],
    }];
    for &target in &t[2..] {
        let mut cands: Vec<(f64, usize, usize)> = Vec::new();
        for (bi, b) in beams.iter().enumerate() {
            let cur = [p1[0] + b.o[0], p1[1] + b.o[1], p1[2] + b.o[2]];
            let want = norm(apply_t(&b.f, sub(target, cur)));
            let mut best: Vec<(f64, usize)> = cap
                .v
                .iter()
                .enumerate()
                .map(|(c, v)| (-dot(*v, want), c))
                .collect();
            best.select_nth_unstable_by(CANDIDATES - 1, |a, b| a.0.total_cmp(&b.0));
            for &(_, c) in &best[..CANDIDATES] {
                let d = apply(&b.f, cap.v[c]);
                let p = [
                    cur[0] + step * d[0],
                    cur[1] + step * d[1],
                    cur[2] + step * d[2],
                ];
                let e = sub(p, target);
                cands.push((b.sum + dot(e, e), bi, c));
            }
        }
        cands.sort_by(|a, b| a.0.total_cmp(&b.0));
        cands.truncate(BEAM);
        beams = cands
            .iter()
            .map(|&(sum, bi, c)| {
                let b = &beams[bi];
                let d = apply(&b.f, cap.v[c]);
                let o = [
                    b.o[0] + step * d[0],
                    b.o[1] + step * d[1],
                    b.o[2] + step * d[2],
                ];
                let e2 = sum - b.sum;
                let mut errs = b.errs.clone();
                errs.push(e2);
                Path {
                    f: mul(&b.f, &cap.k[c]),
                    o,
                    sum,
                    max: b.max.max(e2),
                    errs,
                }
            })
            .collect();
    }
    beams.swap_remove(0)
}

/// Squared point errors of one fiber, each fiblet coded with the best of `options` (one cap
/// table set per β; a real stream would spend spare-byte bits on the choice).
fn fiber(options: &[(f64, Vec<Cap>)], f: &[[f64; 3]]) -> Vec<f64> {
    let step = (1..f.len())
        .map(|i| dot(sub(f[i], f[i - 1]), sub(f[i], f[i - 1])).sqrt())
        .sum::<f64>()
        / (f.len() - 1) as f64;
    let mut out = Vec::with_capacity(f.len());
    for t in f.chunks(N) {
        if t.len() < 3 {
            out.extend(std::iter::repeat_n(0.0, t.len()));
            continue;
        }
        let mut best: Option<(f64, Path)> = None;
        for (beta, caps) in options {
            // the sharpest residual turn against the lagged axis, plus a small margin
            let mut axis = norm(sub(t[1], t[0]));
            let mut need: f64 = 0.0;
            for j in 2..t.len() {
                let d = norm(sub(t[j], t[j - 1]));
                need = need.max(angle(axis, d));
                let rot = min_rotation(axis);
                let local = apply_t(&rot, d);
                axis = apply(&rot, partial(local, *beta));
            }
            let need = need + 0.5;
            let i = BEST_CAPS_DEG
                .iter()
                .position(|&c| c as f64 >= need)
                .unwrap_or(BEST_CAPS_DEG.len() - 1);
            for cap in &caps[i.saturating_sub(1)..=(i + 1).min(BEST_CAPS_DEG.len() - 1)] {
                let p = block(cap, t, step);
                let score = p.sum / t.len() as f64 + p.max;
                if best.as_ref().is_none_or(|b| score < b.0) {
                    best = Some((score, p));
                }
            }
        }
        out.extend(best.unwrap().1.errs);
    }
    out
}

fn main() {
    let mut betas = vec![1.0, 0.5, 0.25];
    let mut max_fibers = usize::MAX;
    let mut files = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--betas" => {
                betas = args
                    .next()
                    .unwrap()
                    .split(',')
                    .map(|v| v.parse().unwrap())
                    .collect()
            }
            "--max-fibers" => max_fibers = args.next().unwrap().parse().unwrap(),
            _ => files.push(a),
        }
    }
    for file in &files {
        let mut fibers = read_tck(file);
        fibers.truncate(max_fibers);
        let name = file.rsplit('/').next().unwrap_or(file);
        // the real codec, for reference
        let pts: Vec<[f32; 3]> = fibers
            .iter()
            .flatten()
            .map(|p| p.map(|v| v as f32))
            .collect();
        let mut offs = vec![0u64];
        for f in &fibers {
            offs.push(offs.last().unwrap() + f.len() as u64);
        }
        let enc = encode(
            &pts,
            &offs,
            &EncodeParams {
                irregular: Irregular::Encode,
                ..EncodeParams::best()
            },
        )
        .unwrap();
        println!(
            "{name}: {} fibers, {} points; the codec's best mode: mean {:.3} max {:.3} µm",
            fibers.len(),
            pts.len(),
            enc.report.mean_error_um(),
            enc.report.max_error_um
        );
        let all: Vec<(f64, Vec<Cap>)> = betas.iter().map(|&b| (b, caps(b))).collect();
        let mut runs: Vec<(String, Vec<usize>)> = (0..all.len())
            .map(|i| (format!("beta {:4.2}", all[i].0), vec![i]))
            .collect();
        runs.push(("best beta per fiblet".into(), (0..all.len()).collect()));
        let mut base = None;
        for (label, pick) in runs {
            let options: Vec<(f64, Vec<Cap>)> =
                pick.iter().map(|&i| (all[i].0, caps(all[i].0))).collect();
            let errs: Vec<f64> = fibers
                .par_iter()
                .flat_map_iter(|f| fiber(&options, f))
                .collect();
            let mean = errs.iter().map(|e| e.sqrt()).sum::<f64>() / errs.len() as f64 * 1000.0;
            let max = errs.iter().cloned().fold(0.0, f64::max).sqrt() * 1000.0;
            let b = *base.get_or_insert(mean);
            println!(
                "  simulated, {label}: mean {mean:7.3} max {max:7.3} µm ({:.2} of the first line's mean)",
                mean / b
            );
        }
    }
}
