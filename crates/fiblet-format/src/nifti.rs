//! Just enough NIfTI-1 to use an image as a spatial reference: dims, pixdim and the
//! affine nibabel's `get_best_affine` picks (sform, then qform, then the base affine).

// Matrix code reads clearer with explicit row/column indices.
#![allow(clippy::needless_range_loop)]

use crate::error::{FormatError, Location};
use crate::space::Mat4;
use crate::tractogram::SpatialHeader;
use std::io::Read;
use std::path::Path;

pub(crate) fn read_spatial(path: &Path) -> Result<SpatialHeader, FormatError> {
    let file = crate::open_input(path)?;
    let gz = path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
    let mut hdr = Vec::with_capacity(348);
    let res = if gz {
        flate2::read::GzDecoder::new(file)
            .take(348)
            .read_to_end(&mut hdr)
    } else {
        file.take(348).read_to_end(&mut hdr)
    };
    res.map_err(|e| {
        if gz {
            FormatError::format(path, Location::Byte(0), format!("bad gzip stream: {e}"))
        } else {
            FormatError::io(path, e)
        }
    })?;
    parse(&hdr, path)
}

pub(crate) fn parse(h: &[u8], path: &Path) -> Result<SpatialHeader, FormatError> {
    let err = |o: u64, w: &str| FormatError::format(path, Location::Byte(o), w);
    if h.len() < 348 {
        return Err(err(
            h.len() as u64,
            "truncated NIfTI-1 header (needs 348 bytes)",
        ));
    }
    let be = if i32::from_le_bytes([h[0], h[1], h[2], h[3]]) == 348 {
        false
    } else if i32::from_be_bytes([h[0], h[1], h[2], h[3]]) == 348 {
        true
    } else if i32::from_le_bytes([h[0], h[1], h[2], h[3]]) == 540 {
        return Err(FormatError::unsupported(path, "NIfTI-2 headers"));
    } else {
        return Err(err(0, "not a NIfTI-1 file (sizeof_hdr is not 348)"));
    };
    if &h[344..347] != b"n+1" && &h[344..347] != b"ni1" {
        return Err(err(344, "not a NIfTI-1 file (magic is not n+1/ni1)"));
    }
    let i16_at = |o: usize| {
        let a = [h[o], h[o + 1]];
        if be {
            i16::from_be_bytes(a)
        } else {
            i16::from_le_bytes(a)
        }
    };
    let f32_at = |o: usize| {
        let a = [h[o], h[o + 1], h[o + 2], h[o + 3]];
        if be {
            f32::from_be_bytes(a)
        } else {
            f32::from_le_bytes(a)
        }
    };
    let ndim = i16_at(40);
    if !(1..=7).contains(&ndim) {
        return Err(err(40, &format!("dim[0] = {ndim} is not 1..7")));
    }
    let mut dims = [1u32; 3];
    for (i, d) in dims.iter_mut().enumerate() {
        if (i as i16) < ndim {
            let v = i16_at(42 + 2 * i);
            if v < 0 {
                return Err(err(42 + 2 * i as u64, "negative dimension"));
            }
            *d = v as u32;
        }
    }
    let pix: Vec<f64> = (0..4).map(|i| f32_at(76 + 4 * i) as f64).collect();
    let qform_code = i16_at(252);
    let sform_code = i16_at(254);
    let mut aff: Mat4 = crate::space::IDENTITY;
    if sform_code > 0 {
        for r in 0..3 {
            for c in 0..4 {
                aff[r][c] = f32_at(280 + 16 * r + 4 * c) as f64;
            }
        }
    } else if qform_code > 0 {
        let (b, c, d) = (f32_at(256) as f64, f32_at(260) as f64, f32_at(264) as f64);
        let a = (1.0 - (b * b + c * c + d * d)).max(0.0).sqrt();
        let r = [
            [
                a * a + b * b - c * c - d * d,
                2.0 * (b * c - a * d),
                2.0 * (b * d + a * c),
            ],
            [
                2.0 * (b * c + a * d),
                a * a + c * c - b * b - d * d,
                2.0 * (c * d - a * b),
            ],
            [
                2.0 * (b * d - a * c),
                2.0 * (c * d + a * b),
                a * a + d * d - c * c - b * b,
            ],
        ];
        let qfac = if pix[0] < 0.0 { -1.0 } else { 1.0 };
        let z = [pix[1], pix[2], pix[3] * qfac];
        for i in 0..3 {
            for j in 0..3 {
                aff[i][j] = r[i][j] * z[j];
            }
        }
        aff[0][3] = f32_at(268) as f64;
        aff[1][3] = f32_at(272) as f64;
        aff[2][3] = f32_at(276) as f64;
    } else {
        // Analyze-style base affine: x flipped, origin at the volume centre.
        let z = [-pix[1], pix[2], pix[3]];
        for i in 0..3 {
            aff[i][i] = z[i];
            aff[i][3] = -((dims[i] as f64 - 1.0) / 2.0) * z[i];
        }
    }
    if aff.iter().flatten().any(|v| !v.is_finite()) {
        return Err(err(252, "the image affine holds NaN or Inf"));
    }
    let mut sh = SpatialHeader::from_affine(aff, dims);
    // DIPY writes the header's pixdim as voxel sizes; it equals the column norms for a
    // sane image but keeps the stored values exactly.
    for i in 0..3 {
        if pix[i + 1].is_finite() && pix[i + 1] > 0.0 {
            sh.voxel_sizes[i] = pix[i + 1] as f32;
        }
    }
    Ok(sh)
}
