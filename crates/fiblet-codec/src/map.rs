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
    cap_map_ratio(d, cap_ratio(cap_deg), gamma)
}

/// [`cap_map`] with the cap's Ratio computed once (the encoder's inner loop).
#[inline(always)]
pub(crate) fn cap_map_ratio(d: [f64; 3], ratio: f64, gamma: f64) -> ([f64; 3], bool) {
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

#[inline(always)]
pub(crate) fn octa_uv(v: [f64; 3]) -> (u8, u8) {
    let l1 = v[0].abs() + v[1].abs() + v[2].abs();
    let (qy, qz) = if l1 > 0.0 {
        (v[1] / l1, v[2] / l1)
    } else {
        (0.0, 0.0)
    };
    (
        cell(0.5 + 7.5 * (1.0 + qy + qz)),
        cell(0.5 + 7.5 * (1.0 + qy - qz)),
    )
}

/// The paper code (u, v) of the local direction `l` (any length, not normalised): the same
/// maths as `octa_uv(cap_map_ratio(l / |l|, ratio, gamma))` with the normalisations folded
/// (3 square roots and 2 divisions instead of 3 and 8). Rounding differs from that chain by a
/// few ulps, which moves a code only for a direction within ~1e-15 of a cell edge, where both
/// codes are equally near; the flag says the direction was beyond the cap.
#[inline(always)]
pub(crate) fn paper_uv(l: [f64; 3], ratio: f64, gamma: f64) -> (u8, u8, bool) {
    let p2 = l[1] * l[1] + l[2] * l[2];
    let n2 = l[0] * l[0] + p2;
    // zero (or NaN) length: the decoder's own direction, X
    if n2.is_nan() || n2 <= 0.0 || p2 == 0.0 && l[0] > 0.0 {
        return (8, 8, false);
    }
    let n = n2.sqrt();
    // 1 − cos(angle to X), without cancellation near X
    let mut t = if l[0] > 0.0 {
        p2 / (n * (n + l[0]) * ratio)
    } else {
        (1.0 - l[0] / n) / ratio
    };
    let clamped = t > 1.0;
    if clamped {
        t = 1.0;
    }
    let one_minus_h = if gamma == 1.0 { t } else { t.powf(1.0 / gamma) };
    let xh = (1.0 - one_minus_h).abs();
    let s = (one_minus_h * (2.0 - one_minus_h)).max(0.0).sqrt();
    if p2 == 0.0 {
        // exactly backwards: the rim direction (xh, s, 0)
        let qy = s / (xh + s);
        return (
            cell(0.5 + 7.5 * (1.0 + qy)),
            cell(0.5 + 7.5 * (1.0 + qy)),
            clamped,
        );
    }
    // q = V/‖V‖₁ with V = (xh, s·l1/P, s·l2/P), P = √p2: the factor 1/P cancels
    let k = s / (xh * p2.sqrt() + s * (l[1].abs() + l[2].abs()));
    let (qy, qz) = (k * l[1], k * l[2]);
    (
        cell(0.5 + 7.5 * (1.0 + qy + qz)),
        cell(0.5 + 7.5 * (1.0 + qy - qz)),
        clamped,
    )
}

/// ⌊x⌋ clamped to 0..=15. Truncation equals floor for x ≥ 0, and below 0 both clamp to 0
/// (NaN gives 0 either way); without SSE4.1 `floor` is a library call, truncation one instruction.
#[inline(always)]
fn cell(x: f64) -> u8 {
    (x as i64).clamp(0, 15) as u8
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
            let d = match mode {
                Mode::Paper => cap_unmap(octa_decode(code), cap_deg as f64, gamma as f64),
                Mode::Best => sunflower_direction(code, cap_deg as f64, gamma as f64),
            };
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

/// Best mode's code layout: a sunflower (Vogel) spiral in the equal-area disk, code 0 at the
/// centre (straight on), code 255 on the rim. Returns the disk point (radius ≤ 1).
pub fn sunflower_point(code: u8) -> (f64, f64) {
    let i = code as f64;
    let r = (i / 255.0).sqrt();
    let phi = i * std::f64::consts::PI * (3.0 - 5.0f64.sqrt());
    (r * phi.cos(), r * phi.sin())
}

/// Best mode: the unit local direction of `code` in a cap of `cap_deg` with compander γ:
/// 1 − x = Ratio·r^(2γ) for the code's disk radius r, azimuth of the disk point.
pub fn sunflower_direction(code: u8, cap_deg: f64, gamma: f64) -> [f64; 3] {
    let (x, y) = sunflower_point(code);
    let r2 = x * x + y * y;
    if r2 == 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let r = r2.sqrt();
    let one_minus = cap_ratio(cap_deg) * r2.powf(gamma);
    let perp = (one_minus * (2.0 - one_minus)).max(0.0).sqrt();
    [1.0 - one_minus, perp * x / r, perp * y / r]
}

/// Disk point of a unit local direction (inverse of [`sunflower_direction`] before the codes'
/// discretisation); the flag says the direction was beyond the cap and was clamped to the rim.
#[cfg(test)]
pub(crate) fn sunflower_disk(d: [f64; 3], ratio: f64, gamma: f64) -> (f64, f64, bool) {
    let perp2 = d[1] * d[1] + d[2] * d[2];
    let one_minus = if d[0] > 0.0 {
        perp2 / (1.0 + d[0])
    } else {
        1.0 - d[0]
    };
    disk_at(one_minus / ratio, d[0], perp2, gamma, |r| {
        let p = perp2.sqrt();
        (r * d[1] / p, r * d[2] / p)
    })
}

/// [`sunflower_disk`] of the local direction `l` (any length, not normalised), with the
/// normalisations folded (2 divisions instead of 7). Rounding differs from that chain by a few ulps, which
/// changes the nearest codes only at exact ties of disk distance.
#[inline(always)]
pub(crate) fn sunflower_disk_raw(l: [f64; 3], ratio: f64, gamma: f64) -> (f64, f64, bool) {
    let p2 = l[1] * l[1] + l[2] * l[2];
    let n2 = l[0] * l[0] + p2;
    // zero (or NaN) length: the decoder's own direction, X
    if n2.is_nan() || n2 <= 0.0 {
        return (0.0, 0.0, false);
    }
    let n = n2.sqrt();
    let t = if l[0] > 0.0 {
        p2 / (n * (n + l[0]) * ratio)
    } else {
        (1.0 - l[0] / n) / ratio
    };
    disk_at(t, l[0], p2, gamma, |r| {
        let k = r / p2.sqrt();
        (k * l[1], k * l[2])
    })
}

/// The disk point of a direction with `t` = (1 − x)/Ratio for its unit axial part x: `t`
/// beyond the rim is clamped to it (the flag), the radius is t^(1/(2γ)), and `place(r)` puts
/// the point at radius `r` in the direction's azimuth. Of the direction itself only the sign
/// of `x` and whether `perp2`, its squared off-axis part, is zero are needed: on the axis
/// there is no azimuth, so straight on is the centre and straight back the rim at azimuth 0.
/// Shared by `sunflower_disk` and `sunflower_disk_raw`, which differ only in how they scale
/// their input.
#[inline(always)]
fn disk_at(
    mut t: f64,
    x: f64,
    perp2: f64,
    gamma: f64,
    place: impl FnOnce(f64) -> (f64, f64),
) -> (f64, f64, bool) {
    let clamped = t > 1.0;
    if clamped {
        t = 1.0;
    }
    if perp2 == 0.0 {
        return if x >= 0.0 {
            (0.0, 0.0, false)
        } else {
            (1.0, 0.0, clamped)
        };
    }
    let r = if gamma == 1.0 {
        t.sqrt()
    } else {
        pow_unit(t, 0.5 / gamma)
    };
    let (u, v) = place(r);
    (u, v, clamped)
}

/// The data of [`pow_unit`], in the layout the GPU encoder reads it (`power[]` in
/// `shaders/encode_best.comp.glsl`): 1/cⱼ and ln cⱼ for the 64 centres cⱼ = 1 + (j + ½)/64 of
/// the mantissa's intervals, 2^(j/64), the ln(1 + u) and exp(r) series (lowest first), then
/// ln 2 / 64 and 64 / ln 2. Computed once from the library's f64 functions; both processors
/// read these very values.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PowTable {
    pub(crate) values: Vec<f64>,
}

pub(crate) const POW_INV_C: usize = 0;
pub(crate) const POW_LN_C: usize = 64;
pub(crate) const POW_EXP2: usize = 128;
pub(crate) const POW_LN_SERIES: usize = 192;
pub(crate) const POW_EXP_SERIES: usize = 199;
pub(crate) const POW_LN2_64: usize = 206;
pub(crate) const POW_INV_LN2_64: usize = 207;
pub(crate) const POW_TABLE_LEN: usize = 208;

impl PowTable {
    pub(crate) fn shared() -> &'static PowTable {
        static TABLE: std::sync::OnceLock<PowTable> = std::sync::OnceLock::new();
        TABLE.get_or_init(|| {
            let mut v = vec![0.0f64; POW_TABLE_LEN];
            for j in 0..64 {
                let c = 1.0 + (j as f64 + 0.5) / 64.0;
                v[POW_INV_C + j] = 1.0 / c;
                v[POW_LN_C + j] = c.ln();
                v[POW_EXP2 + j] = (j as f64 / 64.0).exp2();
            }
            // ln(1 + u) = u·Σ (−u)ⁱ/(i + 1), |u| < 1/128: u⁸/8 is below 1e-17
            for i in 0..7 {
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                v[POW_LN_SERIES + i] = sign / (i + 1) as f64;
            }
            // exp(r) = Σ rⁱ/i!, |r| ≤ ln2/128: r⁷/7! is below 1e-19
            let mut f = 1.0f64;
            for i in 0..7 {
                if i > 0 {
                    f *= i as f64;
                }
                v[POW_EXP_SERIES + i] = 1.0 / f;
            }
            v[POW_LN2_64] = std::f64::consts::LN_2 / 64.0;
            v[POW_INV_LN2_64] = std::f64::consts::LOG2_E * 64.0;
            PowTable { values: v }
        })
    }
}

/// Σ c[i]·xⁱ for 7 coefficients by Estrin's scheme, in this fixed tree: a short dependency
/// chain, and the same rounding on every processor that evaluates the same tree.
#[inline(always)]
fn estrin7(c: &[f64], x: f64) -> f64 {
    let x2 = x * x;
    let x4 = x2 * x2;
    let b0 = c[0] + c[1] * x;
    let b1 = c[2] + c[3] * x;
    let b2 = c[4] + c[5] * x;
    (b0 + b1 * x2) + (b2 + c[6] * x2) * x4
}

/// ⌊v⌋ for |v| < 2⁶³ by truncation (`floor` is a library call without SSE4.1); −0 comes out
/// as +0, which changes nothing where it is used.
#[inline(always)]
fn floor_small(v: f64) -> f64 {
    let t = v as i64 as f64;
    if t > v {
        t - 1.0
    } else {
        t
    }
}

/// tᵉ for t in [0, 1] and e in (0, 1], to ~1e-15, from additions, multiplications, a table and
/// truncation only, in a fixed order: every processor that rounds those correctly gets the
/// same bits, which lets the GPU encoder (`shaders/encode_best.comp.glsl`) choose best mode's
/// codes exactly as this one does (a library `pow` differs between CPU and GPU in the last
/// bits). ln t from the table's nearest interval centre and a short series, eᵉ·ˡⁿ ᵗ as
/// 2ⁿ·2^(j/64)·exp(r). Below 1e-300 it returns 0: such a radius is the disk's centre either way.
#[inline(always)]
pub(crate) fn pow_unit(t: f64, e: f64) -> f64 {
    if t.is_nan() {
        return t;
    }
    if t < 1e-300 {
        return 0.0;
    }
    if t >= 1.0 {
        return 1.0;
    }
    let v = &PowTable::shared().values;
    // t = m·2^k, m in [1, 2), j its interval of width 1/64
    let bits = t.to_bits();
    let k = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let j = ((bits >> 46) & 63) as usize;
    let u = m * v[POW_INV_C + j] - 1.0;
    let ln_t =
        k as f64 * (v[POW_LN2_64] * 64.0) + (v[POW_LN_C + j] + u * estrin7(&v[POW_LN_SERIES..], u));
    let y = e * ln_t;
    // y = (64n + i)·ln2/64 + r
    let q = floor_small(y * v[POW_INV_LN2_64] + 0.5);
    let r = y - q * v[POW_LN2_64];
    let qi = q as i64;
    let (n, i) = (qi >> 6, (qi & 63) as usize);
    // 2ⁿ, n in [−1000, 0]: a normal number, exact
    estrin7(&v[POW_EXP_SERIES..], r) * v[POW_EXP2 + i] * f64::from_bits(((n + 1023) as u64) << 52)
}

/// Candidate codes near any disk point: a 32×32 grid over [−1,1]², each cell listing the codes
/// nearest to its centre (enough to contain the nearest code of every point of the cell).
#[derive(Clone, Debug)]
pub(crate) struct SunflowerSearch {
    pub(crate) cells: Vec<[u8; SEARCH_K]>,
    /// The disk points of each cell's candidates, in the cell's order (no indirection).
    pub(crate) cell_x: Vec<[f64; SEARCH_K]>,
    pub(crate) cell_y: Vec<[f64; SEARCH_K]>,
}

pub(crate) const SEARCH_K: usize = 16;
pub(crate) const SEARCH_GRID: usize = 32;

impl SunflowerSearch {
    /// The table, built once per process (it depends on nothing but the code layout).
    pub(crate) fn shared() -> &'static SunflowerSearch {
        static TABLE: std::sync::OnceLock<SunflowerSearch> = std::sync::OnceLock::new();
        TABLE.get_or_init(SunflowerSearch::new)
    }

    fn new() -> SunflowerSearch {
        let pts: Vec<(f64, f64)> = (0..=255u8).map(sunflower_point).collect();
        let mut cells = Vec::with_capacity(SEARCH_GRID * SEARCH_GRID);
        for cy in 0..SEARCH_GRID {
            for cx in 0..SEARCH_GRID {
                let x = -1.0 + (cx as f64 + 0.5) * 2.0 / SEARCH_GRID as f64;
                let y = -1.0 + (cy as f64 + 0.5) * 2.0 / SEARCH_GRID as f64;
                let mut idx: Vec<u8> = (0..=255u8).collect();
                idx.sort_by(|&a, &b| {
                    let da = (pts[a as usize].0 - x).powi(2) + (pts[a as usize].1 - y).powi(2);
                    let db = (pts[b as usize].0 - x).powi(2) + (pts[b as usize].1 - y).powi(2);
                    da.total_cmp(&db).then(a.cmp(&b))
                });
                let mut c = [0u8; SEARCH_K];
                c.copy_from_slice(&idx[..SEARCH_K]);
                // by code: `nearest` breaks distance ties by position, which is then the code
                c.sort_unstable();
                cells.push(c);
            }
        }
        let cell_x = cells.iter().map(|c| c.map(|k| pts[k as usize].0)).collect();
        let cell_y = cells.iter().map(|c| c.map(|k| pts[k as usize].1)).collect();
        SunflowerSearch {
            cells,
            cell_x,
            cell_y,
        }
    }

    /// Writes the `out.len()` codes nearest to (x, y) among the cell's candidates, nearest first.
    pub(crate) fn nearest(&self, x: f64, y: f64, out: &mut [u8]) -> usize {
        let g = SEARCH_GRID as f64;
        let cx = (((x + 1.0) * 0.5 * g) as isize).clamp(0, SEARCH_GRID as isize - 1) as usize;
        let cy = (((y + 1.0) * 0.5 * g) as isize).clamp(0, SEARCH_GRID as isize - 1) as usize;
        let cell = cy * SEARCH_GRID + cx;
        let (cand, px, py) = (&self.cells[cell], &self.cell_x[cell], &self.cell_y[cell]);
        // the `n` smallest by (distance, code), in order: the first n of a full sort, found by
        // insertion into a short sorted list. A distance is a sum of squares (never −0), so for
        // all finite ones the order of the bit patterns is the order of the values; a NaN x or y
        // makes all 16 the same NaN. Ties keep the earlier position (strict comparisons), and the
        // cell's candidates are sorted by code: ties go to the smaller code.
        let n = out.len().min(SEARCH_K);
        if n == 0 {
            return 0;
        }
        let mut key = [0u64; SEARCH_K];
        for k in 0..SEARCH_K {
            key[k] = ((px[k] - x).powi(2) + (py[k] - y).powi(2)).to_bits();
        }
        let mut dk = [u64::MAX; SEARCH_K];
        let mut dc = [0u8; SEARCH_K];
        for k in 0..n {
            let e = key[k];
            let mut i = k;
            while i > 0 && e < dk[i - 1] {
                dk[i] = dk[i - 1];
                dc[i] = dc[i - 1];
                i -= 1;
            }
            dk[i] = e;
            dc[i] = cand[k];
        }
        for k in n..SEARCH_K {
            let e = key[k];
            if e >= dk[n - 1] {
                continue;
            }
            let mut i = n - 1;
            while i > 0 && e < dk[i - 1] {
                dk[i] = dk[i - 1];
                dc[i] = dc[i - 1];
                i -= 1;
            }
            dk[i] = e;
            dc[i] = cand[k];
        }
        out[..n].copy_from_slice(&dc[..n]);
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The selection in `nearest` must give exactly the first codes of a full sort of the cell's
    /// candidates by (distance, code): the encoder's output depends on it bit for bit.
    #[test]
    fn nearest_equals_full_sort() {
        let s = SunflowerSearch::shared();
        let mut rng = 0x9E3779B97F4A7C15u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64 * 2.4 - 1.2
        };
        let special = [
            (f64::NAN, 0.3),
            (0.2, f64::NAN),
            (f64::INFINITY, 0.0),
            (0.0, f64::NEG_INFINITY),
            (0.0, 0.0),
            (-0.0, -0.0),
        ];
        for i in 0..20_000 + special.len() {
            let (x, y) = special.get(i).copied().unwrap_or_else(|| (next(), next()));
            let g = SEARCH_GRID as f64;
            let cx = (((x + 1.0) * 0.5 * g) as isize).clamp(0, SEARCH_GRID as isize - 1) as usize;
            let cy = (((y + 1.0) * 0.5 * g) as isize).clamp(0, SEARCH_GRID as isize - 1) as usize;
            let mut d: Vec<(f64, u8)> = s.cells[cy * SEARCH_GRID + cx]
                .iter()
                .map(|&c| {
                    let (px, py) = sunflower_point(c);
                    ((px - x).powi(2) + (py - y).powi(2), c)
                })
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for n in [1usize, 4, 7, 16] {
                let mut out = vec![0u8; n];
                assert_eq!(s.nearest(x, y, &mut out), n);
                let want: Vec<u8> = d[..n].iter().map(|e| e.1).collect();
                assert_eq!(out, want, "at ({x}, {y}), {n} nearest");
            }
        }
    }

    /// The encoder's folded code choices agree with the unfolded maths (normalise, cap map,
    /// quantise): same paper codes and clamp flags, same disk points to rounding, on random
    /// directions of random lengths, caps and companders, and on the degenerate ones.
    #[test]
    fn folded_code_choice_matches_the_chain() {
        let mut rng = 0x2545F4914F6CDD1Du64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let special = [
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [-3.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [f64::NAN, 0.0, 1.0],
        ];
        for i in 0..200_000 + special.len() {
            let scale = 10f64.powf(3.0 * next());
            let l = special.get(i).copied().unwrap_or_else(|| {
                // mostly near X, as the encoder's targets are
                let fwd = if i % 4 == 0 {
                    next()
                } else {
                    1.0 + next().abs()
                };
                [fwd * scale, next() * scale * 0.5, next() * scale * 0.5]
            });
            let cap = 1.0 + 149.0 * (next() + 1.0) / 2.0;
            let ratio = cap_ratio(cap);
            let gamma = [1.0, 1.5, 2.0][i % 3];
            let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
            let d = if n > 0.0 {
                [l[0] / n, l[1] / n, l[2] / n]
            } else {
                [1.0, 0.0, 0.0]
            };
            let (v, clamped) = cap_map_ratio(d, ratio, gamma);
            let (u, w) = octa_uv(v);
            assert_eq!(
                paper_uv(l, ratio, gamma),
                (u, w, clamped),
                "{l:?} cap {cap} γ {gamma}"
            );
            let (x, y, c) = sunflower_disk(d, ratio, gamma);
            let (x2, y2, c2) = sunflower_disk_raw(l, ratio, gamma);
            assert_eq!(c, c2, "{l:?} cap {cap} γ {gamma}");
            assert!(
                (x - x2).abs() < 1e-12 && (y - y2).abs() < 1e-12,
                "{l:?} cap {cap} γ {gamma}: ({x}, {y}) vs ({x2}, {y2})"
            );
        }
    }

    /// The portable power agrees with the library's to 1e-15 relative (times 1 + |ln t|, the
    /// exponent's own rounding) over the encoder's range.
    #[test]
    fn pow_unit_is_pow() {
        let mut rng = 0x1234_5678_9abc_def1u64;
        for i in 0..200_000 {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            let u = (rng >> 11) as f64 / (1u64 << 53) as f64;
            // uniform in [0, 1) and log-uniform down to 1e-300
            let t = if i % 2 == 0 {
                u
            } else {
                10f64.powf(-300.0 * u)
            };
            for e in [1.0 / 3.0, 0.25, 0.5 / 1.2, 0.5 / 2.0, 0.9] {
                let want = t.powf(e);
                let got = pow_unit(t, e);
                let tol = 1e-15 * (1.0 + t.ln().abs()) * want;
                if t < 1e-300 {
                    assert_eq!(got, 0.0);
                } else {
                    assert!((got - want).abs() <= tol, "{t}^{e}: {got} vs {want}");
                }
            }
        }
        assert_eq!(pow_unit(1.0, 1.0 / 3.0), 1.0);
        assert_eq!(pow_unit(0.0, 1.0 / 3.0), 0.0);
        assert!(pow_unit(f64::NAN, 0.5).is_nan());
    }

    #[test]
    fn octa_cell_is_floor() {
        for x in [
            -3.0,
            -0.5,
            0.0,
            0.49,
            0.5,
            7.999,
            8.0,
            15.5,
            16.2,
            1e9,
            f64::NAN,
        ] {
            let want = x.floor().clamp(0.0, 15.0) as u8;
            assert_eq!(cell(x), want, "{x}");
        }
    }
}
