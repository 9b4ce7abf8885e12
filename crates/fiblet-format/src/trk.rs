//! TrackVis `.trk` v1/v2: a 1000-byte header, then per streamline an int32 point count,
//! points in voxmm (x y z + scalars) and properties. Byte order is whichever makes
//! `hdr_size == 1000`. Points are converted to RAS+ mm exactly as nibabel does.

use crate::error::{FormatError, Location, Warning};
use crate::mmap::map_file;
use crate::source::Source;
use crate::space::{self, Mat4};
use crate::tractogram::{DataArray, SpatialHeader, Tractogram};
use crate::{open_input, patch_at, persist, temp_for, Format, Meta, WriteOptions, CHUNK_POINTS};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub(crate) const HDR: usize = 1000;
/// TrackVis names at most 10 scalars and 10 properties; with multi-column names the column
/// count can exceed 10, but a point of hundreds of values is not a tractogram we accept.
pub(crate) const MAX_COLUMNS: i16 = 255;

struct Rd<'a> {
    b: &'a [u8],
    be: bool,
}

impl Rd<'_> {
    fn i16(&self, o: usize) -> i16 {
        let a = [self.b[o], self.b[o + 1]];
        if self.be {
            i16::from_be_bytes(a)
        } else {
            i16::from_le_bytes(a)
        }
    }
    fn i32(&self, o: usize) -> i32 {
        let a = [self.b[o], self.b[o + 1], self.b[o + 2], self.b[o + 3]];
        if self.be {
            i32::from_be_bytes(a)
        } else {
            i32::from_le_bytes(a)
        }
    }
    fn f32(&self, o: usize) -> f32 {
        f32::from_bits(self.i32(o) as u32)
    }
}

/// nibabel's `decode_value_from_name`: `name\0k` means k columns, empty means unused.
fn decode_name(raw: &[u8]) -> Result<(String, usize), String> {
    let end = raw
        .iter()
        .rposition(|&c| c != 0)
        .map(|p| p + 1)
        .unwrap_or(0);
    let raw = &raw[..end];
    if raw.is_empty() {
        return Ok((String::new(), 0));
    }
    let parts: Vec<&[u8]> = raw.split(|&c| c == 0).collect();
    let name = String::from_utf8_lossy(parts[0]).to_string();
    match parts.len() {
        1 => Ok((name, 1)),
        2 => {
            let k = std::str::from_utf8(parts[1])
                .ok()
                .and_then(|s| s.parse::<usize>().ok())
                .ok_or_else(|| format!("name `{name}` has a bad column count"))?;
            Ok((name, k))
        }
        _ => Err(format!("name `{name}` has bytes after its column count")),
    }
}

fn encode_name(name: &str, k: usize, path: &Path, warnings: &mut Vec<Warning>) -> [u8; 20] {
    let suffix = if k > 1 {
        format!("\0{k}")
    } else {
        String::new()
    };
    let room = 20 - suffix.len();
    let mut n: String = name.replace('\0', "_");
    if n.len() > room {
        let mut cut = room;
        while !n.is_char_boundary(cut) {
            cut -= 1;
        }
        warnings.push(Warning::new(
            path,
            format!(
                "trk names hold {room} bytes here; `{name}` truncated to `{}`",
                &n[..cut]
            ),
        ));
        n.truncate(cut);
    }
    let mut out = [0u8; 20];
    let full = format!("{n}{suffix}");
    out[..full.len()].copy_from_slice(full.as_bytes());
    out
}

pub(crate) struct TrkHeader {
    pub be: bool,
    pub spatial: SpatialHeader,
    pub to_rasmm: Mat4,
    pub scalars: Vec<(String, usize)>,
    pub properties: Vec<(String, usize)>,
    pub n_scalars: usize,
    pub n_properties: usize,
    pub n_count: u64,
    /// `image_orientation_patient` (6 floats at byte 956), when any is not zero: carried as a
    /// header key of that name, written back to a `.trk`.
    pub image_orientation_patient: Option<[f32; 6]>,
}

/// The header key that carries a `.trk`'s `image_orientation_patient` through other formats.
pub(crate) const ORIENTATION_KEY: &str = "image_orientation_patient";

impl TrkHeader {
    pub(crate) fn meta(&self) -> Meta {
        Meta {
            format: Format::Trk,
            spatial: Some(self.spatial.clone()),
            header: self
                .image_orientation_patient
                .map(|v| {
                    let text: Vec<String> = v.iter().map(|x| x.to_string()).collect();
                    vec![(ORIENTATION_KEY.to_string(), text.join(" "))]
                })
                .unwrap_or_default(),
            point_data: self.scalars.clone(),
            streamline_data: self.properties.clone(),
        }
    }
}

fn names_from(
    rd: &Rd,
    at: usize,
    total: i16,
    fallback: &str,
    path: &Path,
) -> Result<Vec<(String, usize)>, FormatError> {
    let mut out = Vec::new();
    let mut cpt = 0usize;
    if total > 0 {
        for i in 0..10 {
            let o = at + 20 * i;
            let (name, k) = decode_name(&rd.b[o..o + 20])
                .map_err(|e| FormatError::format(path, Location::Byte(o as u64), e))?;
            if k == 0 {
                continue;
            }
            out.push((name, k));
            cpt += k;
        }
        let total = total as usize;
        if cpt > total {
            return Err(FormatError::format(
                path,
                Location::Byte(at as u64),
                format!("names claim {cpt} columns but the header count is {total}"),
            ));
        }
        if cpt < total {
            out.push((fallback.to_string(), total - cpt));
        }
    }
    Ok(out)
}

pub(crate) fn parse_header(
    b: &[u8],
    path: &Path,
    warnings: &mut Vec<Warning>,
) -> Result<TrkHeader, FormatError> {
    let at = |o: u64| Location::Byte(o);
    if b.len() < HDR {
        return Err(FormatError::format(
            path,
            at(b.len() as u64),
            format!("truncated header: {} of 1000 bytes", b.len()),
        ));
    }
    if &b[0..5] != b"TRACK" {
        return Err(FormatError::format(
            path,
            at(0),
            "not a .trk file: it does not start with `TRACK`",
        ));
    }
    let le = Rd { b, be: false };
    let be = if le.i32(996) == 1000 {
        false
    } else if (Rd { b, be: true }).i32(996) == 1000 {
        true
    } else {
        return Err(FormatError::format(
            path,
            at(996),
            format!(
                "invalid hdr_size {} (must be 1000 in either byte order)",
                le.i32(996)
            ),
        ));
    };
    let rd = Rd { b, be };
    let version = rd.i32(992);
    if !(1..=3).contains(&version) {
        return Err(FormatError::unsupported(
            path,
            format!("trk version {version} (byte 992); versions 1 and 2 are known"),
        ));
    }
    if version == 3 {
        warnings.push(Warning::new(path, "trk version 3 read as version 2"));
    }
    let mut dims = [0u32; 3];
    for (i, d) in dims.iter_mut().enumerate() {
        let v = rd.i16(6 + 2 * i);
        if v < 0 {
            return Err(FormatError::format(
                path,
                at(6 + 2 * i as u64),
                format!("negative dimension {v}"),
            ));
        }
        *d = v as u32;
    }
    let mut vs = [0f32; 3];
    for (i, v) in vs.iter_mut().enumerate() {
        *v = rd.f32(12 + 4 * i);
        if !(v.is_finite() && *v != 0.0) {
            return Err(FormatError::format(
                path,
                at(12 + 4 * i as u64),
                format!("voxel size {v} is not a finite non-zero number"),
            ));
        }
    }
    let n_scalars = rd.i16(36);
    let n_properties = rd.i16(238);
    for (n, o, what) in [
        (n_scalars, 36u64, "n_scalars"),
        (n_properties, 238, "n_properties"),
    ] {
        if n < 0 {
            return Err(FormatError::format(
                path,
                at(o),
                format!("negative {what} {n}"),
            ));
        }
        if n > MAX_COLUMNS {
            return Err(FormatError::limits(
                path,
                at(o),
                format!("{what} = {n}; at most {MAX_COLUMNS} are accepted"),
            ));
        }
    }
    let scalars = names_from(&rd, 38, n_scalars, "scalars", path)?;
    let properties = names_from(&rd, 240, n_properties, "properties", path)?;
    let mut vox_to_ras = [[0f64; 4]; 4];
    if version >= 2 {
        for (r, row) in vox_to_ras.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = rd.f32(440 + 4 * (4 * r + c)) as f64;
            }
        }
    }
    if vox_to_ras[3][3] == 0.0 {
        warnings.push(Warning::new(
            path,
            "no voxel-to-RAS affine recorded (vox_to_ras[3][3] == 0); using the identity, as nibabel does",
        ));
        vox_to_ras = space::IDENTITY;
    }
    if vox_to_ras.iter().flatten().any(|v| !v.is_finite()) {
        return Err(FormatError::format(
            path,
            at(440),
            "vox_to_ras holds NaN or Inf",
        ));
    }
    let order_raw = &b[948..952];
    let end = order_raw.iter().position(|&c| c == 0).unwrap_or(4);
    let mut voxel_order = String::from_utf8_lossy(&order_raw[..end])
        .trim()
        .to_uppercase();
    if voxel_order.is_empty() {
        warnings.push(Warning::new(
            path,
            "voxel_order is empty; assuming LPS (the TrackVis default), as nibabel does",
        ));
        voxel_order = "LPS".into();
    }
    let to_rasmm = space::trackvis_to_rasmm(&vox_to_ras, vs, dims, &voxel_order).map_err(|e| {
        FormatError::format(
            path,
            at(440),
            format!("cannot place points in RAS+ mm: {e}"),
        )
    })?;
    let n_count = rd.i32(988);
    if n_count < 0 {
        return Err(FormatError::format(
            path,
            at(988),
            format!("negative streamline count n_count = {n_count}"),
        ));
    }
    let mut iop = [0f32; 6];
    for (i, v) in iop.iter_mut().enumerate() {
        *v = rd.f32(956 + 4 * i);
    }
    let image_orientation_patient = iop
        .iter()
        .any(|&x| x != 0.0 && x.is_finite())
        .then_some(iop);
    Ok(TrkHeader {
        image_orientation_patient,
        be,
        spatial: SpatialHeader {
            vox_to_ras,
            dimensions: dims,
            voxel_sizes: vs,
            voxel_order,
        },
        to_rasmm,
        n_scalars: scalars.iter().map(|s| s.1).sum(),
        n_properties: properties.iter().map(|s| s.1).sum(),
        scalars,
        properties,
        n_count: n_count as u64,
    })
}

pub(crate) struct TrkReader {
    path: PathBuf,
    src: Source,
    h: TrkHeader,
    read: u64,
    done: bool,
    chunk_points: usize,
}

impl TrkReader {
    pub fn open(
        path: &Path,
        streaming: bool,
        warnings: &mut Vec<Warning>,
    ) -> Result<(TrkReader, Meta), FormatError> {
        let mut file = open_input(path)?;
        let (src, chunk_points) = if streaming {
            let len = file.metadata().map_err(|e| FormatError::io(path, e))?.len();
            (Source::from_file(file, 0, len), CHUNK_POINTS)
        } else {
            let map = map_file(&mut file).map_err(|e| FormatError::io(path, e))?;
            (Source::from_map(map, 0), usize::MAX)
        };
        Self::from_source(path, src, chunk_points, warnings)
    }

    pub fn from_source(
        path: &Path,
        mut src: Source,
        chunk_points: usize,
        warnings: &mut Vec<Warning>,
    ) -> Result<(TrkReader, Meta), FormatError> {
        let hb = src.take(HDR).map_err(|e| FormatError::io(path, e))?;
        let h = parse_header(hb, path, warnings)?;
        let meta = h.meta();
        Ok((
            TrkReader {
                path: path.to_path_buf(),
                src,
                h,
                read: 0,
                done: false,
                chunk_points,
            },
            meta,
        ))
    }

    pub fn progress(&self) -> (u64, u64) {
        (self.src.pos(), self.src.len())
    }

    pub fn next_chunk(
        &mut self,
        warnings: &mut Vec<Warning>,
    ) -> Result<Option<Tractogram>, FormatError> {
        if self.done {
            return Ok(None);
        }
        let h = &self.h;
        let mut t = Tractogram::new();
        let mk = |v: &[(String, usize)]| {
            v.iter()
                .map(|(n, c)| DataArray {
                    name: n.clone(),
                    columns: *c,
                    data: Vec::new(),
                })
                .collect::<Vec<_>>()
        };
        t.point_data = mk(&h.scalars);
        t.streamline_data = mk(&h.properties);
        let per_point = 3 + h.n_scalars;
        let cap = (self.src.remaining() / (4 * per_point as u64))
            .min((self.chunk_points as u64).saturating_add(1 << 16));
        t.points.reserve(cap as usize);
        let a = h.to_rasmm;
        let be = h.be;
        let f = |b: &[u8]| {
            let a = [b[0], b[1], b[2], b[3]];
            if be {
                f32::from_be_bytes(a)
            } else {
                f32::from_le_bytes(a)
            }
        };
        loop {
            if body_ends(h, &self.path, self.read, self.src.remaining(), warnings) {
                self.done = true;
                break;
            }
            let rec_at = self.src.pos();
            let remaining = self.src.remaining();
            let index = self.read;
            let cb = self
                .src
                .take(4)
                .map_err(|e| FormatError::io(&self.path, e))?;
            let (m, need) = record_size(h, &self.path, index, rec_at, remaining, cb)?;
            let rec = self
                .src
                .take(need as usize)
                .map_err(|e| FormatError::io(&self.path, e))?;
            let (pts_b, props_b) = rec.split_at(m * per_point * 4);
            if per_point == 3 && !be {
                // The common case gets a loop the compiler can keep tight.
                t.points.extend(pts_b.chunks_exact(12).map(|p| {
                    let g =
                        |o: usize| f32::from_le_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]) as f64;
                    let r = space::apply(&a, [g(0), g(4), g(8)]);
                    [r[0] as f32, r[1] as f32, r[2] as f32]
                }));
            } else {
                for p in pts_b.chunks_exact(per_point * 4) {
                    let v = [f(&p[0..4]) as f64, f(&p[4..8]) as f64, f(&p[8..12]) as f64];
                    let r = space::apply(&a, v);
                    t.points.push([r[0] as f32, r[1] as f32, r[2] as f32]);
                    if per_point > 3 {
                        let mut k = 12;
                        for arr in t.point_data.iter_mut() {
                            for _ in 0..arr.columns {
                                arr.data.push(f(&p[k..k + 4]));
                                k += 4;
                            }
                        }
                    }
                }
            }
            let mut k = 0;
            for arr in t.streamline_data.iter_mut() {
                for _ in 0..arr.columns {
                    arr.data.push(f(&props_b[k..k + 4]));
                    k += 4;
                }
            }
            t.offsets.push(t.points.len() as u64);
            self.read += 1;
            if t.points.len() >= self.chunk_points {
                break;
            }
        }
        if t.n_streamlines() == 0 && self.done && self.read > 0 {
            return Ok(None);
        }
        Ok(Some(t))
    }
}

/// Whether the body ends before the next record, `read` records in with `remaining` bytes
/// left: the header's count is reached (trailing bytes ignored, as nibabel does) or the file
/// ends. Pushes the warning that goes with it.
pub(crate) fn body_ends(
    h: &TrkHeader,
    path: &Path,
    read: u64,
    remaining: u64,
    warnings: &mut Vec<Warning>,
) -> bool {
    if h.n_count > 0 && read >= h.n_count {
        if remaining > 0 {
            warnings.push(Warning::new(
                path,
                format!(
                    "{remaining} bytes after the {} streamlines the header counts; ignored (as nibabel does)",
                    h.n_count
                ),
            ));
        }
        return true;
    }
    if remaining == 0 {
        if h.n_count > 0 && read < h.n_count {
            warnings.push(Warning::new(
                path,
                format!(
                    "header n_count says {} streamlines, file holds {read}",
                    h.n_count
                ),
            ));
        }
        return true;
    }
    false
}

/// The point count `m` of record `index` (at byte `rec_at`, `remaining` bytes from there to
/// the end of the file) and the bytes after its count, `need`, checked against the file.
/// `count` is the record's first bytes: 4, or fewer at the end of the file.
pub(crate) fn record_size(
    h: &TrkHeader,
    path: &Path,
    index: u64,
    rec_at: u64,
    remaining: u64,
    count: &[u8],
) -> Result<(usize, u64), FormatError> {
    let loc = || Location::Streamline {
        index,
        byte: Some(rec_at),
    };
    let &[a, b, c, d] = count else {
        return Err(FormatError::format(
            path,
            loc(),
            "file ends inside a point count: truncated",
        ));
    };
    let m = if h.be {
        i32::from_be_bytes([a, b, c, d])
    } else {
        i32::from_le_bytes([a, b, c, d])
    };
    if m < 0 {
        return Err(FormatError::format(
            path,
            loc(),
            format!("negative point count {m}"),
        ));
    }
    let per_point = 3 + h.n_scalars as u64;
    let need = (m as u64) * per_point * 4 + (h.n_properties as u64) * 4;
    if need > remaining - 4 {
        return Err(FormatError::format(
            path,
            loc(),
            format!(
                "record of {m} points needs {need} bytes but only {} remain: truncated or bad count",
                remaining - 4
            ),
        ));
    }
    Ok((m as usize, need))
}

pub(crate) struct TrkWriter {
    path: PathBuf,
    out: BufWriter<crate::output::OutputFile>,
    from_rasmm: Mat4,
    count: u64,
    buf: Vec<u8>,
    layout_points: Vec<usize>,
    layout_streamlines: Vec<usize>,
}

pub(crate) fn needs_reference(path: &Path, what: &str) -> FormatError {
    FormatError::parameter(
        path,
        format!(
            "{what} needs a spatial header (voxel-to-RAS affine, dimensions, voxel sizes) and the input has none: pass --reference with the NIfTI image the tracking was done on (or a .trk/.trx in the same space), as DIPY requires"
        ),
    )
}

impl TrkWriter {
    pub fn create(
        path: &Path,
        meta: &Meta,
        opts: &WriteOptions,
        warnings: &mut Vec<Warning>,
    ) -> Result<TrkWriter, FormatError> {
        let spatial = meta
            .spatial
            .clone()
            .or_else(|| opts.reference.clone())
            .ok_or_else(|| needs_reference(path, "writing .trk"))?;
        let to_rasmm = space::trackvis_to_rasmm(
            &spatial.vox_to_ras,
            spatial.voxel_sizes,
            spatial.dimensions,
            &spatial.voxel_order,
        )
        .map_err(|e| FormatError::parameter(path, format!("unusable spatial header: {e}")))?;
        let from_rasmm = space::invert_affine(&to_rasmm).ok_or_else(|| {
            FormatError::parameter(path, "the spatial header's affine is singular")
        })?;
        let mut hdr = vec![0u8; HDR];
        hdr[0..5].copy_from_slice(b"TRACK");
        for i in 0..3 {
            let d = spatial.dimensions[i];
            let d16 = i16::try_from(d).map_err(|_| {
                FormatError::parameter(path, format!("dimension {d} does not fit trk's int16"))
            })?;
            hdr[6 + 2 * i..8 + 2 * i].copy_from_slice(&d16.to_le_bytes());
            hdr[12 + 4 * i..16 + 4 * i].copy_from_slice(&spatial.voxel_sizes[i].to_le_bytes());
        }
        let mut layout = |arrays: &[(String, usize)],
                          name_at: usize,
                          count_at: usize,
                          kind: &str|
         -> Result<Vec<usize>, FormatError> {
            let mut kept = Vec::new();
            let mut total = 0usize;
            for (i, (n, c)) in arrays.iter().enumerate() {
                if i >= 10 {
                    warnings.push(Warning::new(
                        path,
                        format!("trk holds at most 10 {kind} names; dropped `{n}`"),
                    ));
                    continue;
                }
                let enc = encode_name(n, *c, path, warnings);
                hdr[name_at + 20 * i..name_at + 20 * i + 20].copy_from_slice(&enc);
                kept.push(i);
                total += c;
            }
            if total > MAX_COLUMNS as usize {
                return Err(FormatError::parameter(
                    path,
                    format!("{total} {kind} columns; trk readers accept at most {MAX_COLUMNS}"),
                ));
            }
            hdr[count_at..count_at + 2].copy_from_slice(&(total as i16).to_le_bytes());
            Ok(kept)
        };
        let layout_points = layout(&meta.point_data, 38, 36, "scalar")?;
        let layout_streamlines = layout(&meta.streamline_data, 240, 238, "property")?;
        for r in 0..4 {
            for c in 0..4 {
                let o = 440 + 4 * (4 * r + c);
                hdr[o..o + 4].copy_from_slice(&(spatial.vox_to_ras[r][c] as f32).to_le_bytes());
            }
        }
        let vo = spatial.voxel_order.as_bytes();
        let n = vo.len().min(3);
        hdr[948..948 + n].copy_from_slice(&vo[..n]);
        hdr[992..996].copy_from_slice(&2i32.to_le_bytes());
        hdr[996..1000].copy_from_slice(&1000i32.to_le_bytes());
        // the orientation key of a .trk read earlier goes back to its field
        if let Some((_, v)) = meta.header.iter().find(|(k, _)| k == ORIENTATION_KEY) {
            let vals: Vec<f32> = v
                .split_whitespace()
                .filter_map(|x| x.parse::<f32>().ok())
                .collect();
            if vals.len() == 6 {
                for (i, x) in vals.iter().enumerate() {
                    hdr[956 + 4 * i..960 + 4 * i].copy_from_slice(&x.to_le_bytes());
                }
            } else {
                warnings.push(Warning::new(
                    path,
                    format!("`{ORIENTATION_KEY}: {v}` is not 6 numbers; not written"),
                ));
            }
        }
        let dropped: Vec<&String> = meta
            .header
            .iter()
            .map(|k| &k.0)
            .filter(|k| *k != ORIENTATION_KEY)
            .collect();
        if !dropped.is_empty() {
            warnings.push(Warning::new(
                path,
                format!(
                    "trk cannot hold free-text header keys; dropped: {}",
                    crate::names(dropped.into_iter())
                ),
            ));
        }
        let tmp = temp_for(path)?;
        let mut out = BufWriter::with_capacity(4 << 20, tmp);
        out.write_all(&hdr).map_err(|e| FormatError::io(path, e))?;
        Ok(TrkWriter {
            path: path.to_path_buf(),
            out,
            from_rasmm,
            count: 0,
            buf: Vec::new(),
            layout_points,
            layout_streamlines,
        })
    }

    pub fn write_chunk(&mut self, t: &Tractogram) -> Result<(), FormatError> {
        let a = self.from_rasmm;
        for i in 0..t.n_streamlines() {
            let p0 = t.offsets[i] as usize;
            let p1 = t.offsets[i + 1] as usize;
            let m = i32::try_from(p1 - p0).map_err(|_| {
                FormatError::parameter(
                    &self.path,
                    format!("streamline {i} has too many points for trk"),
                )
            })?;
            self.buf.clear();
            self.buf.extend_from_slice(&m.to_le_bytes());
            for p in p0..p1 {
                let q = t.points[p];
                let v = space::apply(&a, [q[0] as f64, q[1] as f64, q[2] as f64]);
                for c in v {
                    self.buf.extend_from_slice(&(c as f32).to_le_bytes());
                }
                for &ai in &self.layout_points {
                    let arr = &t.point_data[ai];
                    for v in &arr.data[p * arr.columns..(p + 1) * arr.columns] {
                        self.buf.extend_from_slice(&v.to_le_bytes());
                    }
                }
            }
            for &ai in &self.layout_streamlines {
                let arr = &t.streamline_data[ai];
                for v in &arr.data[i * arr.columns..(i + 1) * arr.columns] {
                    self.buf.extend_from_slice(&v.to_le_bytes());
                }
            }
            self.out
                .write_all(&self.buf)
                .map_err(|e| FormatError::io(&self.path, e))?;
        }
        self.count += t.n_streamlines() as u64;
        Ok(())
    }

    pub fn finish(self) -> Result<(), FormatError> {
        let mut tmp = self
            .out
            .into_inner()
            .map_err(|e| FormatError::io(&self.path, e.into_error()))?;
        // n_count is an int32; beyond that, 0 means "not recorded" and readers count.
        let n = i32::try_from(self.count).unwrap_or(0);
        patch_at(&mut tmp, 988, &n.to_le_bytes(), &self.path)?;
        persist(tmp, &self.path)
    }
}
