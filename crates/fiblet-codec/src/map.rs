//! Direction coding: cap ↔ hemisphere map (with the radial compander), half-octahedral
//! quantisation, and the code → local rotation tables. Pure f64 maths; the tables are rounded to
//! f32 once, and those f32 values are what the bitstream defines (decoders never re-derive them).

use crate::{Mode, PAPER_FRAME_VECTOR};

/// Ratio = 1 − cos α of a cap of `cap_deg`.
pub(crate) fn cap_ratio(cap_deg: f64) -> f64 {
    1.0 - cap_deg.to_radians().cos()
}

/// Maps a unit local direction `d` (angle to X at most the cap) to the hemisphere x ≥ 0,
/// equal-area for γ = 1, with the radial compander (1 − x_cap) = Ratio·(1 − x_hemi)^γ.
/// Directions beyond the cap are clamped to its rim; the flag says so.
pub fn cap_map(d: [f64; 3], cap_deg: f64, gamma: f64) -> ([f64; 3], bool) {
    let ratio = cap_ratio(cap_deg);
    let perp2 = d[1] * d[1] + d[2] * d[2];
    let perp = perp2.sqrt();
    // 1 − d.x computed without cancellation for directions near X
    let one_minus_x = if d[0] > 0.0 {
        perp2 / (1.0 + d[0])
    } else {
        1.0 - d[0]
    };
    let mut t = one_minus_x / ratio;
    let clamped = t > 1.0;
    if clamped {
        t = 1.0;
    }
    let one_minus_h = if gamma == 1.0 { t } else { t.powf(1.0 / gamma) };
    let xh = 1.0 - one_minus_h;
    let s = (one_minus_h * (2.0 - one_minus_h)).max(0.0).sqrt();
    if perp > 0.0 {
        ([xh, s * d[1] / perp, s * d[2] / perp], clamped)
    } else if d[0] >= 0.0 {
        ([1.0, 0.0, 0.0], false)
    } else {
        // exactly backwards: any rim direction is as good as another
        ([xh, s, 0.0], clamped)
    }
}

/// Inverse of [`cap_map`]: a unit hemisphere vector to a unit direction within the cap.
pub fn cap_unmap(v: [f64; 3], cap_deg: f64, gamma: f64) -> [f64; 3] {
    let ratio = cap_ratio(cap_deg);
    let perp = (v[1] * v[1] + v[2] * v[2]).sqrt();
    if perp == 0.0 {
        return [1.0, 0.0, 0.0];
    }
    // 1 − x_hemi from the perpendicular part, stable near X
    let one_minus_h = if v[0] > 0.0 {
        perp * perp / (1.0 + v[0])
    } else {
        1.0 - v[0]
    };
    let one_minus_c = ratio * one_minus_h.powf(gamma);
    let xc = 1.0 - one_minus_c;
    let s = (one_minus_c * (2.0 - one_minus_c)).max(0.0).sqrt();
    [xc, s * v[1] / perp, s * v[2] / perp]
}

/// Half-octahedral code → unit hemisphere vector (METHOD §3).
pub fn octa_decode(code: u8) -> [f64; 3] {
    let q1 = (code & 15) as f64 / 7.5 - 1.0;
    let q2 = (code >> 4) as f64 / 7.5 - 1.0;
    let wy = (q1 + q2) / 2.0;
    let wz = (q1 - q2) / 2.0;
    let wx = 1.0 - wy.abs() - wz.abs();
    let n = (wx * wx + wy * wy + wz * wz).sqrt();
    [wx / n, wy / n, wz / n]
}

/// Unit hemisphere vector (x ≥ 0) → the nearest-rounding half-octahedral code (METHOD §2.6).
pub fn octa_encode(v: [f64; 3]) -> u8 {
    let (u, w) = octa_uv(v);
    u + 16 * w
}

pub(crate) fn octa_uv(v: [f64; 3]) -> (u8, u8) {
    let l1 = v[0].abs() + v[1].abs() + v[2].abs();
    let (qy, qz) = if l1 > 0.0 {
        (v[1] / l1, v[2] / l1)
    } else {
        (0.0, 0.0)
    };
    let u = (0.5 + 7.5 * (1.0 + qy + qz)).floor().clamp(0.0, 15.0) as u8;
    let w = (0.5 + 7.5 * (1.0 + qy - qz)).floor().clamp(0.0, 15.0) as u8;
    (u, w)
}

/// The local rotation whose first column is the unit direction `d` (row-major 3×3, f64).
/// Paper: columns [d, n(d × C), n(d × (d × C))]; best: the minimal rotation taking X to d.
pub fn rotation_for_direction(mode: Mode, d: [f64; 3]) -> [f64; 9] {
    match mode {
        Mode::Paper => {
            let c = PAPER_FRAME_VECTOR.map(|v| v as f64);
            let b = normalize(cross(d, c));
            let e = normalize(cross(d, b));
            [d[0], b[0], e[0], d[1], b[1], e[1], d[2], b[2], e[2]]
        }
        Mode::Best => {
            let h = 1.0 / (1.0 + d[0]);
            [
                d[0],
                -d[1],
                -d[2],
                d[1],
                1.0 - d[1] * d[1] * h,
                -d[1] * d[2] * h,
                d[2],
                -d[1] * d[2] * h,
                1.0 - d[2] * d[2] * h,
            ]
        }
    }
}

/// The 256-entry code → local rotation table of one cap (row-major 3×3 f32), as the bitstream
/// defines it: f64 maths rounded once to f32. A GPU may upload it as a lookup table.
pub fn rotation_table(mode: Mode, cap_deg: f32, gamma: f32) -> Vec<[f32; 9]> {
    (0..=255u8)
        .map(|code| {
            let d = cap_unmap(octa_decode(code), cap_deg as f64, gamma as f64);
            rotation_for_direction(mode, d).map(|v| v as f32)
        })
        .collect()
}

pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(crate) fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    if n > 0.0 {
        [a[0] / n, a[1] / n, a[2] / n]
    } else {
        [1.0, 0.0, 0.0]
    }
}
