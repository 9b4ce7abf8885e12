//! The spatial header of an MRtrix image (`.mif`, `.mif.gz`): its text header only, as a
//! `--reference`. MRtrix's `transform` maps voxel indices scaled by `vox` to scanner (RAS+) mm,
//! so the voxel-to-RAS affine is `transform · diag(vox)`; `layout` is the order on disk and does
//! not change it.

use std::io::Read;
use std::path::Path;

use crate::{FormatError, Location, SpatialHeader};

/// Headers larger than this are refused (MRtrix writes a few hundred bytes).
const MAX_HEADER_BYTES: u64 = 1 << 20;

pub(crate) fn read_spatial(path: &Path) -> Result<SpatialHeader, FormatError> {
    let file = std::fs::File::open(path).map_err(|e| FormatError::io(path, e))?;
    let gz = path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
    let mut head = Vec::new();
    let reader: Box<dyn Read> = if gz {
        Box::new(flate2::read::GzDecoder::new(file))
    } else {
        Box::new(file)
    };
    reader
        .take(MAX_HEADER_BYTES)
        .read_to_end(&mut head)
        .map_err(|e| FormatError::io(path, e))?;
    parse(&head, path)
}

fn numbers(v: &str, path: &Path, line: u64, key: &str) -> Result<Vec<f64>, FormatError> {
    v.split(',')
        .map(|x| {
            x.trim().parse::<f64>().map_err(|_| {
                FormatError::format(
                    path,
                    Location::Line(line),
                    format!("`{key}`: {x:?} is not a number"),
                )
            })
        })
        .collect()
}

pub(crate) fn parse(bytes: &[u8], path: &Path) -> Result<SpatialHeader, FormatError> {
    let end = bytes
        .windows(4)
        .position(|w| w == b"\nEND")
        .ok_or_else(|| {
            FormatError::format(
                path,
                Location::Byte(0),
                "no `END` line: not an MRtrix image header (or one over 1 MiB)",
            )
        })?;
    let text = String::from_utf8_lossy(&bytes[..end]);
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some("mrtrix image") {
        return Err(FormatError::format(
            path,
            Location::Line(1),
            "the first line is not `mrtrix image`",
        ));
    }
    let mut dim = None;
    let mut vox = None;
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (i, l) in lines.enumerate() {
        let line = i as u64 + 2;
        let Some((k, v)) = l.split_once(':') else {
            continue;
        };
        match k.trim() {
            "dim" => dim = Some(numbers(v, path, line, "dim")?),
            "vox" => vox = Some(numbers(v, path, line, "vox")?),
            "transform" => rows.push(numbers(v, path, line, "transform")?),
            _ => {}
        }
    }
    let missing =
        |key: &str| FormatError::format(path, Location::Byte(0), format!("no `{key}` line"));
    let dim = dim.ok_or_else(|| missing("dim"))?;
    if dim.len() < 3
        || dim[..3]
            .iter()
            .any(|&d| !(d >= 1.0 && d <= u32::MAX as f64 && d.fract() == 0.0))
    {
        return Err(FormatError::format(
            path,
            Location::Byte(0),
            format!("`dim` {dim:?}: expected at least 3 positive whole sizes"),
        ));
    }
    let vox = vox.ok_or_else(|| missing("vox"))?;
    if vox.len() < 3 || vox[..3].iter().any(|&v| !(v.is_finite() && v > 0.0)) {
        return Err(FormatError::format(
            path,
            Location::Byte(0),
            format!("`vox` {vox:?}: expected at least 3 positive voxel sizes"),
        ));
    }
    if rows.len() < 3
        || rows[..3]
            .iter()
            .any(|r| r.len() != 4 || r.iter().any(|x| !x.is_finite()))
    {
        return Err(FormatError::format(
            path,
            Location::Byte(0),
            "expected three `transform` rows of 4 finite numbers",
        ));
    }
    let mut a = [[0f64; 4]; 4];
    for r in 0..3 {
        for c in 0..3 {
            a[r][c] = rows[r][c] * vox[c];
        }
        a[r][3] = rows[r][3];
    }
    a[3][3] = 1.0;
    Ok(SpatialHeader::from_affine(
        a,
        [dim[0] as u32, dim[1] as u32, dim[2] as u32],
    ))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn header_gives_the_affine_scaled_by_voxel_sizes() {
        let h = b"mrtrix image\ndim: 64,48,40,2\nvox: 2,2,2.5,1\nlayout: +0,+1,+2,+3\n\
                  datatype: Float32LE\ntransform: 1,0,0,-32\ntransform: 0,1,0,-24\n\
                  transform: 0,0,1,-20\nfile: . 1024\nEND\n";
        let s = parse(h, Path::new("x.mif")).unwrap();
        assert_eq!(s.dimensions, [64, 48, 40]);
        assert_eq!(s.vox_to_ras[0], [2.0, 0.0, 0.0, -32.0]);
        assert_eq!(s.vox_to_ras[2], [0.0, 0.0, 2.5, -20.0]);
        assert_eq!(s.voxel_sizes, [2.0, 2.0, 2.5]);
        for bad in [
            &b"mrtrix image\ndim: 4,4\nvox: 1,1,1\nEND\n"[..],
            b"not mrtrix\nEND\n",
            b"mrtrix image\ndim: 4,4,4\nvox: 1,1,1\ntransform: 1,0,0\nEND\n",
            b"mrtrix image\ndim: 4,4,4\n",
        ] {
            assert!(parse(bad, Path::new("x.mif")).is_err());
        }
    }
}
