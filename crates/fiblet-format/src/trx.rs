//! TRX: a zip (stored or deflated) or a directory of little-endian arrays named
//! `basename[.ncomp].dtype`, with `header.json` (tee-ar-ex/trx-spec, trx-python 0.6).

use crate::error::{FormatError, Location, Warning};
use crate::mmap::map_file;
use crate::tractogram::{DataArray, SpatialHeader, Tractogram};
use crate::{open_input, persist, temp_for, WriteOptions};
use std::io::{Read, Write};
use std::path::Path;

pub(crate) fn needs_reference(path: &Path) -> FormatError {
    crate::trk::needs_reference(path, "writing .trx")
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Dt {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F16,
    F32,
    F64,
}

impl Dt {
    fn parse(s: &str) -> Option<Dt> {
        Some(match s {
            "uint8" => Dt::U8,
            "int8" => Dt::I8,
            "uint16" => Dt::U16,
            "int16" => Dt::I16,
            "uint32" => Dt::U32,
            "int32" => Dt::I32,
            "uint64" => Dt::U64,
            "int64" => Dt::I64,
            "float16" => Dt::F16,
            "float32" => Dt::F32,
            "float64" => Dt::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Dt::U8 | Dt::I8 => 1,
            Dt::U16 | Dt::I16 | Dt::F16 => 2,
            Dt::U32 | Dt::I32 | Dt::F32 => 4,
            Dt::U64 | Dt::I64 | Dt::F64 => 8,
        }
    }
}

fn arr<const N: usize>(b: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&b[..N]);
    a
}

/// Archive members in archive order, borrowed from the map when stored.
type Members<'a> = Vec<(String, std::borrow::Cow<'a, [u8]>)>;

fn to_f32(b: &[u8], dt: Dt) -> Vec<f32> {
    let sz = dt.size();
    b.chunks_exact(sz)
        .map(|c| match dt {
            Dt::U8 => c[0] as f32,
            Dt::I8 => c[0] as i8 as f32,
            Dt::U16 => u16::from_le_bytes(arr(c)) as f32,
            Dt::I16 => i16::from_le_bytes(arr(c)) as f32,
            Dt::U32 => u32::from_le_bytes(arr(c)) as f32,
            Dt::I32 => i32::from_le_bytes(arr(c)) as f32,
            Dt::U64 => u64::from_le_bytes(arr(c)) as f32,
            Dt::I64 => i64::from_le_bytes(arr(c)) as f32,
            Dt::F16 => half::f16::from_bits(u16::from_le_bytes(arr(c))).to_f32(),
            Dt::F32 => f32::from_le_bytes(arr(c)),
            Dt::F64 => f64::from_le_bytes(arr(c)) as f32,
        })
        .collect()
}

fn to_i128(b: &[u8], dt: Dt) -> Option<Vec<i128>> {
    let sz = dt.size();
    Some(
        b.chunks_exact(sz)
            .map(|c| match dt {
                Dt::U8 => c[0] as i128,
                Dt::I8 => c[0] as i8 as i128,
                Dt::U16 => u16::from_le_bytes(arr(c)) as i128,
                Dt::I16 => i16::from_le_bytes(arr(c)) as i128,
                Dt::U32 => u32::from_le_bytes(arr(c)) as i128,
                Dt::I32 => i32::from_le_bytes(arr(c)) as i128,
                Dt::U64 => u64::from_le_bytes(arr(c)) as i128,
                Dt::I64 => i64::from_le_bytes(arr(c)) as i128,
                _ => -1,
            })
            .collect::<Vec<_>>(),
    )
    .filter(|_| !matches!(dt, Dt::F16 | Dt::F32 | Dt::F64))
}

/// Splits `NAME[.ncomp].dtype` like trx-python.
fn split_name(file: &str) -> Option<(String, usize, &str)> {
    let (rest, dt) = file.rsplit_once('.')?;
    if let Some((base, dim)) = rest.rsplit_once('.') {
        if let Ok(k) = dim.parse::<usize>() {
            return Some((base.to_string(), k, dt));
        }
    }
    Some((rest.to_string(), 1, dt))
}

/// Member path -> bytes, borrowed from the map when stored, owned when deflated.
fn members<'a>(map: &'a [u8], path: &Path) -> Result<Members<'a>, FormatError> {
    let zerr = |e: zip::result::ZipError| {
        FormatError::format(path, Location::Byte(0), format!("not a readable zip: {e}"))
    };
    let mut z = zip::ZipArchive::new(std::io::Cursor::new(map)).map_err(zerr)?;
    let mut out = Vec::new();
    for i in 0..z.len() {
        let mut f = z.by_index(i).map_err(zerr)?;
        if f.is_dir() {
            continue;
        }
        let name = f.name().to_string();
        let loc = || Location::Member(name.clone());
        let bytes = if f.compression() == zip::CompressionMethod::Stored {
            let s = f.data_start();
            let e = s.checked_add(f.compressed_size());
            match e {
                Some(e) if e <= map.len() as u64 => {
                    std::borrow::Cow::Borrowed(&map[s as usize..e as usize])
                }
                _ => {
                    return Err(FormatError::format(
                        path,
                        loc(),
                        "member data runs past the end of the zip",
                    ))
                }
            }
        } else {
            let mut v = Vec::new();
            f.read_to_end(&mut v)
                .map_err(|e| FormatError::format(path, loc(), format!("cannot decompress: {e}")))?;
            std::borrow::Cow::Owned(v)
        };
        out.push((name, bytes));
    }
    Ok(out)
}

fn dir_members(root: &Path, path: &Path) -> Result<Members<'static>, FormatError> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        let rd = std::fs::read_dir(&d).map_err(|e| FormatError::io(&d, e))?;
        for e in rd {
            let e = e.map_err(|e| FormatError::io(&d, e))?;
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p
                    .strip_prefix(root)
                    .map(|r| r.to_string_lossy().replace('\\', "/"))
                    .unwrap_or_default();
                let b = std::fs::read(&p).map_err(|e| FormatError::io(&p, e))?;
                out.push((rel, std::borrow::Cow::Owned(b)));
            }
        }
    }
    let _ = path;
    // A directory has no member order; sort so reads are reproducible.
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

pub(crate) fn read_bytes(
    bytes: &[u8],
    path: &Path,
) -> Result<(Tractogram, Vec<Warning>), FormatError> {
    let m = members(bytes, path)?;
    parse(&m, path)
}

pub(crate) fn read(path: &Path) -> Result<(Tractogram, Vec<Warning>), FormatError> {
    if path.is_dir() {
        let m = dir_members(path, path)?;
        return parse(&m, path);
    }
    let mut file = open_input(path)?;
    let map = map_file(&mut file).map_err(|e| FormatError::io(path, e))?;
    let m = members(&map, path)?;
    parse(&m, path)
}

fn parse(m: &Members<'_>, path: &Path) -> Result<(Tractogram, Vec<Warning>), FormatError> {
    let mut warnings = Vec::new();
    let ferr = |member: &str, what: String| {
        FormatError::format(path, Location::Member(member.to_string()), what)
    };
    let hj = m
        .iter()
        .find(|(k, _)| k == "header.json")
        .map(|x| &x.1)
        .ok_or_else(|| ferr("header.json", "missing".into()))?;
    let h: serde_json::Value =
        serde_json::from_slice(hj).map_err(|e| ferr("header.json", format!("bad JSON: {e}")))?;
    let get_u64 = |k: &str| {
        h.get(k).and_then(|v| v.as_u64()).ok_or_else(|| {
            ferr(
                "header.json",
                format!("`{k}` missing or not a non-negative integer"),
            )
        })
    };
    let nb_sl = get_u64("NB_STREAMLINES")?;
    let nb_v = get_u64("NB_VERTICES")?;
    let mut aff = [[0f64; 4]; 4];
    let rows = h
        .get("VOXEL_TO_RASMM")
        .and_then(|v| v.as_array())
        .filter(|r| r.len() == 4)
        .ok_or_else(|| ferr("header.json", "`VOXEL_TO_RASMM` is not a 4x4 array".into()))?;
    for (r, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .filter(|x| x.len() == 4)
            .ok_or_else(|| ferr("header.json", "`VOXEL_TO_RASMM` is not a 4x4 array".into()))?;
        for (c, v) in row.iter().enumerate() {
            aff[r][c] = v
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| ferr("header.json", "`VOXEL_TO_RASMM` holds a non-number".into()))?;
        }
    }
    let dims_v = h
        .get("DIMENSIONS")
        .and_then(|v| v.as_array())
        .filter(|d| d.len() == 3)
        .ok_or_else(|| ferr("header.json", "`DIMENSIONS` is not 3 integers".into()))?;
    let mut dims = [0u32; 3];
    for (i, d) in dims_v.iter().enumerate() {
        dims[i] = d
            .as_u64()
            .and_then(|x| u32::try_from(x).ok())
            .ok_or_else(|| ferr("header.json", "`DIMENSIONS` is not 3 integers".into()))?;
    }
    let find = |prefix: &str| -> Vec<(&String, &std::borrow::Cow<'_, [u8]>)> {
        m.iter()
            .map(|(k, v)| (k, v))
            .filter(|(k, _)| k.starts_with(prefix) && !k[prefix.len()..].contains('/'))
            .collect()
    };
    let one = |base: &str| -> Result<(String, usize, Dt, &[u8]), FormatError> {
        let hits: Vec<_> = find("")
            .into_iter()
            .filter(|(k, _)| split_name(k).map(|s| s.0 == base).unwrap_or(false))
            .collect();
        let (k, b) = match hits.as_slice() {
            [one] => *one,
            [] => return Err(ferr(base, "missing".into())),
            _ => return Err(ferr(base, "more than one member".into())),
        };
        let (_, ncomp, dt) = split_name(k).ok_or_else(|| ferr(k, "bad member name".into()))?;
        let dt = Dt::parse(dt)
            .ok_or_else(|| FormatError::unsupported(path, format!("member `{k}`: dtype `{dt}`")))?;
        Ok((k.clone(), ncomp, dt, &b[..]))
    };
    let (pk, pcomp, pdt, pb) = one("positions")?;
    if pcomp != 3 {
        return Err(ferr(
            &pk,
            format!("positions have {pcomp} components, expected 3"),
        ));
    }
    if !matches!(pdt, Dt::F16 | Dt::F32 | Dt::F64) {
        return Err(FormatError::unsupported(
            path,
            format!("member `{pk}`: positions must be float16/32/64"),
        ));
    }
    if pb.len() as u64 != nb_v.saturating_mul(3 * pdt.size() as u64) {
        return Err(ferr(
            &pk,
            format!(
                "{} bytes, but NB_VERTICES = {nb_v} needs {}",
                pb.len(),
                nb_v as u128 * 3 * pdt.size() as u128
            ),
        ));
    }
    if pdt == Dt::F64 {
        warnings.push(Warning::new(
            path,
            "float64 positions are rounded to float32",
        ));
    }
    let flat = to_f32(pb, pdt);
    let mut t = Tractogram::new();
    t.points = flat.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    let (ok, _, odt, ob) = one("offsets")?;
    if ob.len() % odt.size() != 0 {
        return Err(ferr(&ok, "size is not a whole number of values".into()));
    }
    let offs = to_i128(ob, odt).ok_or_else(|| ferr(&ok, "offsets must be integers".into()))?;
    let mut offs: Vec<i128> = offs;
    if offs.len() as u64 == nb_sl {
        // The original spec stores no sentinel; trx-python 0.6 writes N+1 entries.
        offs.push(nb_v as i128);
    } else if offs.len() as u64 != nb_sl.saturating_add(1) {
        return Err(ferr(
            &ok,
            format!(
                "{} entries, but NB_STREAMLINES = {nb_sl} needs {}",
                offs.len(),
                nb_sl as u128 + 1
            ),
        ));
    }
    if offs.first().copied().unwrap_or(0) != 0 {
        return Err(ferr(&ok, "the first offset is not 0".into()));
    }
    for (i, w) in offs.windows(2).enumerate() {
        if w[1] < w[0] || w[1] > nb_v as i128 {
            return Err(FormatError::format(
                path,
                Location::Streamline { index: i as u64, byte: None },
                format!("member `{ok}`: offsets {} then {} (NB_VERTICES {nb_v}): decreasing or past the end", w[0], w[1]),
            ));
        }
    }
    if *offs.last().unwrap_or(&0) != nb_v as i128 {
        return Err(ferr(&ok, "the last offset is not NB_VERTICES".into()));
    }
    t.offsets = offs.into_iter().map(|o| o as u64).collect();
    for (dir, rows, out) in [
        ("dpv/", nb_v, &mut t.point_data),
        ("dps/", nb_sl, &mut t.streamline_data),
    ] {
        for (k, b) in find(dir) {
            let (name, ncomp, dt) =
                split_name(&k[dir.len()..]).ok_or_else(|| ferr(k, "bad member name".into()))?;
            let dt = Dt::parse(dt).ok_or_else(|| {
                FormatError::unsupported(path, format!("member `{k}`: dtype `{dt}`"))
            })?;
            if ncomp == 0 || b.len() as u64 != rows.saturating_mul((ncomp * dt.size()) as u64) {
                return Err(ferr(
                    k,
                    format!(
                        "{} bytes, expected {rows} rows of {ncomp} x {} bytes",
                        b.len(),
                        dt.size()
                    ),
                ));
            }
            out.push(DataArray {
                name,
                columns: ncomp,
                data: to_f32(b, dt),
            });
        }
    }
    for (k, b) in find("groups/") {
        let (name, _, dt) =
            split_name(&k["groups/".len()..]).ok_or_else(|| ferr(k, "bad member name".into()))?;
        let dt = Dt::parse(dt)
            .ok_or_else(|| FormatError::unsupported(path, format!("member `{k}`: dtype `{dt}`")))?;
        let idx = to_i128(b, dt).ok_or_else(|| ferr(k, "group indices must be integers".into()))?;
        let mut v = Vec::with_capacity(idx.len());
        for i in idx {
            if i < 0 || i as u64 >= nb_sl || i > u32::MAX as i128 {
                return Err(ferr(k, format!("streamline index {i} outside 0..{nb_sl}")));
            }
            v.push(i as u32);
        }
        t.groups.push((name, v));
    }
    // per-group data: dpg/GROUP/NAME[.ncomp].dtype, one row per group
    for (k, b) in m.iter().filter(|(k, _)| k.starts_with("dpg/")) {
        let rest = &k["dpg/".len()..];
        let Some((group, file)) = rest.split_once('/') else {
            return Err(ferr(k, "expected dpg/GROUP/NAME.dtype".into()));
        };
        if !t.groups.iter().any(|(g, _)| g == group) {
            warnings.push(Warning::new(
                path,
                format!(
                    "member `{k}`: data of a group `{group}` that the file does not have; kept"
                ),
            ));
        }
        let (name, ncomp, dt) =
            split_name(file).ok_or_else(|| ferr(k, "bad member name".into()))?;
        let dt = Dt::parse(dt)
            .ok_or_else(|| FormatError::unsupported(path, format!("member `{k}`: dtype `{dt}`")))?;
        if ncomp == 0 || b.len() != ncomp * dt.size() {
            return Err(ferr(
                k,
                format!(
                    "{} bytes, expected one row of {ncomp} x {} bytes",
                    b.len(),
                    dt.size()
                ),
            ));
        }
        t.group_data.push((
            group.to_string(),
            DataArray {
                name,
                columns: ncomp,
                data: to_f32(b, dt),
            },
        ));
    }
    t.spatial = Some(SpatialHeader::from_affine(aff, dims));
    Ok((t, warnings))
}

fn clean(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c == '/' || c == '\\' || c.is_control() {
                '_'
            } else {
                c
            }
        })
        .collect();
    if s.is_empty() {
        "unnamed".into()
    } else {
        s
    }
}

pub(crate) fn write(
    path: &Path,
    t: &Tractogram,
    opts: &WriteOptions,
) -> Result<Vec<Warning>, FormatError> {
    let mut warnings = Vec::new();
    let sp = t
        .spatial
        .clone()
        .or_else(|| opts.reference.clone())
        .ok_or_else(|| needs_reference(path))?;
    if !t.header.is_empty() {
        warnings.push(Warning::new(
            path,
            format!(
                "trx cannot hold free-text header keys; dropped: {}",
                crate::names(t.header.iter().map(|k| &k.0))
            ),
        ));
    }
    let header = serde_json::json!({
        "DIMENSIONS": sp.dimensions,
        "VOXEL_TO_RASMM": sp.vox_to_ras,
        "NB_VERTICES": t.points.len(),
        "NB_STREAMLINES": t.n_streamlines(),
    });
    let tmp = temp_for(path)?;
    let mut z = zip::ZipWriter::new(std::io::BufWriter::with_capacity(4 << 20, tmp));
    let io = |e: std::io::Error| FormatError::io(path, e);
    let zerr =
        |e: zip::result::ZipError| FormatError::io(path, std::io::Error::other(e.to_string()));
    let add = |z: &mut zip::ZipWriter<_>,
               name: &str,
               bytes: &mut dyn Iterator<Item = [u8; 8]>,
               width: usize,
               n: usize|
     -> Result<(), FormatError> {
        let opt = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored)
            .large_file((n * width) as u64 >= u32::MAX as u64);
        z.start_file(name, opt).map_err(zerr)?;
        let mut buf = Vec::with_capacity(1 << 16);
        for b in bytes {
            buf.extend_from_slice(&b[..width]);
            if buf.len() >= 1 << 16 {
                z.write_all(&buf).map_err(io)?;
                buf.clear();
            }
        }
        z.write_all(&buf).map_err(io)
    };
    let hb =
        serde_json::to_vec(&header).map_err(|e| FormatError::io(path, std::io::Error::other(e)))?;
    add(
        &mut z,
        "header.json",
        &mut hb.iter().map(|&b| [b, 0, 0, 0, 0, 0, 0, 0]),
        1,
        hb.len(),
    )?;
    let f4 = |v: f32| {
        let b = v.to_le_bytes();
        [b[0], b[1], b[2], b[3], 0, 0, 0, 0]
    };
    add(
        &mut z,
        "positions.3.float32",
        &mut t.points.iter().flatten().map(|&v| f4(v)),
        4,
        t.points.len() * 3,
    )?;
    add(
        &mut z,
        "offsets.uint64",
        &mut t.offsets.iter().map(|o| o.to_le_bytes()),
        8,
        t.offsets.len(),
    )?;
    for (dir, arrays) in [("dpv", &t.point_data), ("dps", &t.streamline_data)] {
        for a in arrays {
            let name = if a.columns == 1 {
                format!("{dir}/{}.float32", clean(&a.name))
            } else {
                format!("{dir}/{}.{}.float32", clean(&a.name), a.columns)
            };
            add(
                &mut z,
                &name,
                &mut a.data.iter().map(|&v| f4(v)),
                4,
                a.data.len(),
            )?;
        }
    }
    for (g, idx) in &t.groups {
        let name = format!("groups/{}.uint32", clean(g));
        add(
            &mut z,
            &name,
            &mut idx.iter().map(|&i| {
                let b = i.to_le_bytes();
                [b[0], b[1], b[2], b[3], 0, 0, 0, 0]
            }),
            4,
            idx.len(),
        )?;
    }
    for (g, a) in &t.group_data {
        let name = if a.columns == 1 {
            format!("dpg/{}/{}.float32", clean(g), clean(&a.name))
        } else {
            format!("dpg/{}/{}.{}.float32", clean(g), clean(&a.name), a.columns)
        };
        add(
            &mut z,
            &name,
            &mut a.data.iter().map(|&v| f4(v)),
            4,
            a.data.len(),
        )?;
    }
    let bw = z.finish().map_err(zerr)?;
    let tmp = bw
        .into_inner()
        .map_err(|e| FormatError::io(path, e.into_error()))?;
    persist(tmp, path)?;
    Ok(warnings)
}
