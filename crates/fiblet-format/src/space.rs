//! Affine maths for voxel grids, following nibabel's `orientations.py` and
//! `streamlines/trk.py` so that our RAS+ points equal nibabel's.

pub type Mat4 = [[f64; 4]; 4];

pub const IDENTITY: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

pub fn matmul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut r = [[0.0; 4]; 4];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

fn inv3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let d = det3(m);
    if !d.is_finite() || d.abs() < 1e-300 {
        return None;
    }
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            // cofactor of m[j][i]
            let (a0, a1) = ((i + 1) % 3, (i + 2) % 3);
            let (b0, b1) = ((j + 1) % 3, (j + 2) % 3);
            *v = (m[b0][a0] * m[b1][a1] - m[b0][a1] * m[b1][a0]) / d;
        }
    }
    Some(r)
}

/// Inverse of an affine (last row 0 0 0 1); None when singular.
pub fn invert_affine(a: &Mat4) -> Option<Mat4> {
    let m = [
        [a[0][0], a[0][1], a[0][2]],
        [a[1][0], a[1][1], a[1][2]],
        [a[2][0], a[2][1], a[2][2]],
    ];
    let mi = inv3(&m)?;
    let mut r = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = mi[i][j];
        }
        r[i][3] = -(0..3).map(|k| mi[i][k] * a[k][3]).sum::<f64>();
    }
    Some(r)
}

/// Per input axis: (output axis, +1/-1), as nibabel's `io_orientation`. None for an axis
/// that maps to nothing.
pub fn io_orientation(aff: &Mat4) -> [Option<(usize, i8)>; 3] {
    let mut rs = [[0.0f64; 3]; 3];
    for c in 0..3 {
        let mut z = (0..3).map(|r| aff[r][c] * aff[r][c]).sum::<f64>().sqrt();
        if z == 0.0 {
            z = 1.0;
        }
        for r in 0..3 {
            rs[r][c] = aff[r][c] / z;
        }
    }
    // nibabel takes the closest orthogonal matrix (polar decomposition via SVD); the Newton
    // iteration R <- (R + R^-T)/2 converges to the same matrix for a non-singular RS.
    let mut r = rs;
    if inv3(&rs).is_some() {
        for _ in 0..100 {
            let Some(ri) = inv3(&r) else { break };
            let mut next = [[0.0; 3]; 3];
            let mut delta = 0.0f64;
            for i in 0..3 {
                for j in 0..3 {
                    next[i][j] = 0.5 * (r[i][j] + ri[j][i]);
                    delta = delta.max((next[i][j] - r[i][j]).abs());
                }
            }
            r = next;
            if delta < 1e-15 {
                break;
            }
        }
    }
    let mut out = [None; 3];
    for (in_ax, o) in out.iter_mut().enumerate() {
        let col = [r[0][in_ax], r[1][in_ax], r[2][in_ax]];
        if col.iter().all(|v| v.abs() <= 1e-8) {
            continue;
        }
        let mut best = 0;
        for k in 1..3 {
            if col[k].abs() > col[best].abs() {
                best = k;
            }
        }
        *o = Some((best, if col[best] < 0.0 { -1 } else { 1 }));
        for v in r[best].iter_mut() {
            *v = 0.0;
        }
    }
    out
}

const LABELS: [(char, char); 3] = [('L', 'R'), ('P', 'A'), ('I', 'S')];

/// Axis codes of an affine ("RAS", "LPS", ...), None if an axis is degenerate.
pub fn aff2axcodes(aff: &Mat4) -> Option<String> {
    let o = io_orientation(aff);
    let mut s = String::new();
    for a in o {
        let (ax, f) = a?;
        s.push(if f > 0 { LABELS[ax].1 } else { LABELS[ax].0 });
    }
    Some(s)
}

/// nibabel's `axcodes2ornt` for 3 codes; None for invalid or repeated codes.
pub fn axcodes2ornt(codes: &str) -> Option<[(usize, i8); 3]> {
    let cs: Vec<char> = codes.chars().map(|c| c.to_ascii_uppercase()).collect();
    if cs.len() != 3 {
        return None;
    }
    let mut out = [(0usize, 1i8); 3];
    let mut used = [false; 3];
    for (i, c) in cs.iter().enumerate() {
        let (ax, f) = LABELS.iter().enumerate().find_map(|(ax, (lo, hi))| {
            if c == lo {
                Some((ax, -1))
            } else if c == hi {
                Some((ax, 1))
            } else {
                None
            }
        })?;
        if used[ax] {
            return None;
        }
        used[ax] = true;
        out[i] = (ax, f);
    }
    Some(out)
}

fn ornt_transform(start: &[(usize, i8); 3], end: &[(usize, i8); 3]) -> Option<[(usize, i8); 3]> {
    let mut result = [(0usize, 1i8); 3];
    for (end_in, &(end_out, end_flip)) in end.iter().enumerate() {
        let (start_in, &(_, start_flip)) = start
            .iter()
            .enumerate()
            .find(|(_, (so, _))| *so == end_out)?;
        result[start_in] = (end_in, if start_flip == end_flip { 1 } else { -1 });
    }
    Some(result)
}

fn inv_ornt_aff(ornt: &[(usize, i8); 3], shape: [u32; 3]) -> Mat4 {
    let mut undo_reorder = [[0.0; 4]; 4];
    for (i, &(ax, _)) in ornt.iter().enumerate() {
        undo_reorder[i][ax] = 1.0;
    }
    undo_reorder[3][3] = 1.0;
    let mut undo_flip = IDENTITY;
    for (i, &(_, f)) in ornt.iter().enumerate() {
        let f = f as f64;
        let center = -(shape[i] as f64 - 1.0) / 2.0;
        undo_flip[i][i] = f;
        undo_flip[i][3] = f * center - center;
    }
    matmul(&undo_flip, &undo_reorder)
}

/// nibabel's `get_affine_trackvis_to_rasmm`: TrackVis voxmm (corner origin, stored voxel
/// order) to RAS+ mm.
pub fn trackvis_to_rasmm(
    vox_to_ras: &Mat4,
    voxel_sizes: [f32; 3],
    dimensions: [u32; 3],
    voxel_order: &str,
) -> Result<Mat4, String> {
    let mut scale = IDENTITY;
    for i in 0..3 {
        scale[i][i] = 1.0 / voxel_sizes[i] as f64;
    }
    let mut offset = IDENTITY;
    for row in offset.iter_mut().take(3) {
        row[3] = -0.5;
    }
    let mut affine = matmul(&offset, &scale);
    let header_ornt = axcodes2ornt(voxel_order)
        .ok_or_else(|| format!("voxel order `{voxel_order}` is not three axis codes"))?;
    let affine_codes = aff2axcodes(vox_to_ras)
        .ok_or("the voxel-to-RAS affine has a degenerate axis, so its orientation is unknown")?;
    let affine_ornt = axcodes2ornt(&affine_codes).ok_or("bad affine orientation")?;
    let ornt = ornt_transform(&header_ornt, &affine_ornt).ok_or("orientations do not match")?;
    let m = inv_ornt_aff(&ornt, dimensions);
    affine = matmul(&m, &affine);
    Ok(matmul(vox_to_ras, &affine))
}

#[inline]
pub fn apply(a: &Mat4, p: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * p[0] + a[0][1] * p[1] + a[0][2] * p[2] + a[0][3],
        a[1][0] * p[0] + a[1][1] * p[1] + a[1][2] * p[2] + a[1][3],
        a[2][0] * p[0] + a[2][1] * p[1] + a[2][2] * p[2] + a[2][3],
    ]
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn lps_reorientation_flips_x_and_y() {
        let a = trackvis_to_rasmm(&IDENTITY, [1.0; 3], [4, 5, 7], "LPS").unwrap();
        // voxmm (0.5,0.5,0.5) is the centre of the first stored voxel, which in LPS order
        // is the last voxel along x and y of the RAS grid.
        let p = apply(&a, [0.5, 0.5, 0.5]);
        assert_eq!(p, [3.0, 4.0, 0.0]);
    }

    #[test]
    fn axcodes_of_common_affines() {
        assert_eq!(aff2axcodes(&IDENTITY).as_deref(), Some("RAS"));
        let mut m = IDENTITY;
        m[0][0] = -2.0;
        m[1][1] = -1.0;
        assert_eq!(aff2axcodes(&m).as_deref(), Some("LPS"));
    }
}
