//! Shared test helpers: smooth random fibers with a constant step.
#![allow(dead_code)]

/// A deterministic smooth fiber: constant step, turning at most `max_turn_deg` per step.
pub fn smooth_fiber(
    seed: u64,
    n: usize,
    step: f32,
    max_turn_deg: f32,
    start: [f32; 3],
) -> Vec<[f32; 3]> {
    let mut rng = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = || {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((rng >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let mut d = [next(), next(), next()];
    let nd = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
    d = [d[0] / nd, d[1] / nd, d[2] / nd];
    let mut p = [start[0] as f64, start[1] as f64, start[2] as f64];
    let mut out = Vec::with_capacity(n);
    let mut w = [0.0f64; 3];
    let k = (max_turn_deg as f64).to_radians();
    for _ in 0..n {
        out.push([p[0] as f32, p[1] as f32, p[2] as f32]);
        // smoothly varying curvature
        for c in &mut w {
            *c = 0.9 * *c + 0.1 * next();
        }
        let mut nd = [d[0] + k * w[0], d[1] + k * w[1], d[2] + k * w[2]];
        let l = (nd[0] * nd[0] + nd[1] * nd[1] + nd[2] * nd[2]).sqrt();
        nd = [nd[0] / l, nd[1] / l, nd[2] / l];
        d = nd;
        for c in 0..3 {
            p[c] += step as f64 * d[c];
        }
    }
    // re-snap to exact constant chord in f32 as well as possible
    out
}

/// One smooth fiber of each length in `lens`, from `seed`.
pub fn tractogram_of_lengths(
    seed: u64,
    lens: &[usize],
    step: f32,
    turn: f32,
) -> (Vec<[f32; 3]>, Vec<u64>) {
    let mut pts = Vec::new();
    let mut offs = vec![0u64];
    for (i, &n) in lens.iter().enumerate() {
        let h = seed
            .wrapping_add(i as u64)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let start = [
            ((h >> 8) % 40) as f32,
            ((h >> 16) % 40) as f32,
            ((h >> 24) % 40) as f32,
        ];
        pts.extend(smooth_fiber(h, n, step, turn, start));
        offs.push(pts.len() as u64);
    }
    (pts, offs)
}

pub fn tractogram(
    seed: u64,
    fibers: usize,
    len: std::ops::Range<usize>,
    step: f32,
    turn: f32,
) -> (Vec<[f32; 3]>, Vec<u64>) {
    let lens: Vec<usize> = (0..fibers)
        .map(|i| {
            let h = seed.wrapping_add(i as u64).wrapping_mul(0x9E3779B97F4A7C15);
            len.start + (h >> 33) as usize % (len.end - len.start).max(1)
        })
        .collect();
    tractogram_of_lengths(seed, &lens, step, turn)
}

pub fn errors_um(a: &[[f32; 3]], b: &[[f32; 3]]) -> (f64, f64) {
    let mut sum = 0.0;
    let mut max = 0.0f64;
    for (p, q) in a.iter().zip(b) {
        let e = (0..3)
            .map(|k| (p[k] as f64 - q[k] as f64).powi(2))
            .sum::<f64>()
            .sqrt()
            * 1000.0;
        sum += e;
        max = max.max(e);
    }
    (sum / a.len().max(1) as f64, max)
}

/// A tiny MRtrix .tck reader (Float32LE only), for measurements on peer tractograms.
pub fn read_tck(path: &std::path::Path) -> Option<(Vec<[f32; 3]>, Vec<u64>)> {
    let bytes = std::fs::read(path).ok()?;
    let end = bytes.windows(4).position(|w| w == b"END\n")?;
    let text = std::str::from_utf8(&bytes[..end]).ok()?;
    let mut offset = None;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("file:") {
            offset = rest
                .trim()
                .trim_start_matches('.')
                .trim()
                .parse::<usize>()
                .ok();
        }
        if let Some(rest) = line.strip_prefix("datatype:") {
            if rest.trim() != "Float32LE" {
                return None;
            }
        }
    }
    let data = &bytes[offset?..];
    let mut pts = Vec::new();
    let mut offs = vec![0u64];
    for c in data.chunks_exact(12) {
        let f = |o: usize| f32::from_le_bytes([c[o], c[o + 1], c[o + 2], c[o + 3]]);
        let p = [f(0), f(4), f(8)];
        if p[0].is_nan() {
            if *offs.last()? != pts.len() as u64 {
                offs.push(pts.len() as u64);
            }
        } else if p[0].is_infinite() {
            break;
        } else {
            pts.push(p);
        }
    }
    if *offs.last()? != pts.len() as u64 {
        offs.push(pts.len() as u64);
    }
    Some((pts, offs))
}
