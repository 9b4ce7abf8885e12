//! MRtrix3 `.tck`: a `key: value` text header closed by `END`, then xyz float triplets from
//! byte `file: . OFFSET`; a NaN x ends a streamline, an infinite x ends the file (MRtrix's
//! policy, FORMATS.md §1).

use crate::error::{FormatError, Location, Warning};
use crate::mmap::map_file;
use crate::source::Source;
use crate::tractogram::Tractogram;
use crate::{open_input, patch_at, persist, temp_for, Format, Meta, CHUNK_POINTS};
use nom::bytes::complete::{take_till, take_while};
use nom::IResult;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum DataType {
    F32Le,
    F32Be,
    F64Le,
    F64Be,
}

impl DataType {
    pub(crate) fn size(self) -> usize {
        match self {
            DataType::F32Le | DataType::F32Be => 12,
            DataType::F64Le | DataType::F64Be => 24,
        }
    }
}

pub(crate) struct Header {
    pub keys: Vec<(String, String)>,
    pub data_offset: u64,
    pub dtype: DataType,
}

/// One header line without its line end (`\n` or `\r\n`), and the rest.
fn line(i: &[u8]) -> IResult<&[u8], &[u8]> {
    let (rest, l) = take_till(|c| c == b'\n')(i)?;
    let rest = rest.strip_prefix(b"\n").unwrap_or(rest);
    Ok((rest, l.strip_suffix(b"\r").unwrap_or(l)))
}

/// `key: value` with the key before the first colon.
fn key_value(l: &[u8]) -> IResult<&[u8], (&[u8], &[u8])> {
    let (rest, key) = take_till(|c| c == b':')(l)?;
    let (rest, _) = nom::bytes::complete::tag(b":")(rest)?;
    Ok((&[][..], (key, rest)))
}

fn trim(b: &[u8]) -> String {
    String::from_utf8_lossy(b).trim().to_string()
}

/// Parses the text header. `data` is the whole file (or at least the header).
pub(crate) fn parse_header(
    data: &[u8],
    path: &Path,
    warnings: &mut Vec<Warning>,
) -> Result<Header, FormatError> {
    let fmt_err = |at: u64, what: &str| FormatError::format(path, Location::Byte(at), what);
    let (mut rest, first) = line(data).map_err(|_| fmt_err(0, "empty file"))?;
    if !String::from_utf8_lossy(first)
        .trim()
        .starts_with("mrtrix tracks")
    {
        return Err(fmt_err(
            0,
            "not a .tck file: the first line is not `mrtrix tracks`",
        ));
    }
    let mut keys: Vec<(String, String)> = Vec::new();
    let mut end_at = None;
    let mut line_no = 1u64;
    while !rest.is_empty() {
        let start = (data.len() - rest.len()) as u64;
        let (r, l) = line(rest).map_err(|_| fmt_err(start, "unreadable header line"))?;
        rest = r;
        line_no += 1;
        let text = String::from_utf8_lossy(l);
        // MRtrix pads the header end with NUL bytes, and a NUL-only "line" is not text.
        let t = text.trim_matches(|c: char| c.is_whitespace() || c == '\0');
        if t == "END" {
            end_at = Some((data.len() - rest.len()) as u64);
            break;
        }
        if let Ok((_, (k, v))) = key_value(l) {
            keys.push((trim(k), trim(v)));
        } else if t.is_empty() {
            continue;
        } else if let Some(last) = keys.last_mut() {
            // nibabel reads a colon-less line as a continuation of the previous value.
            last.1.push('\n');
            last.1.push_str(t);
        } else {
            warnings.push(Warning::new(
                path,
                format!("header line {line_no} has no `key:` and no key before it; ignored"),
            ));
        }
    }
    let Some(end_at) = end_at else {
        return Err(fmt_err(
            data.len() as u64,
            "the header has no END line (truncated or not a .tck file)",
        ));
    };
    let mut data_offset = None;
    let mut dtype = None;
    let mut kept = Vec::with_capacity(keys.len());
    for (k, v) in keys {
        match k.as_str() {
            "file" if data_offset.is_none() => {
                let (name, off) = parse_file_value(v.as_bytes())
                    .map(|(_, x)| x)
                    .map_err(|_| fmt_err(0, &format!("bad `file:` value `{v}`")))?;
                if name != b"." {
                    return Err(FormatError::unsupported(
                        path,
                        format!("`file: {v}`: data in a separate file (only `.` is supported)"),
                    ));
                }
                let off: u64 = std::str::from_utf8(off)
                    .ok()
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| fmt_err(0, &format!("bad offset in `file: {v}`")))?;
                data_offset = Some(off);
            }
            "datatype" if dtype.is_none() => {
                dtype = Some(match v.as_str() {
                    "Float32LE" => DataType::F32Le,
                    "Float32BE" => DataType::F32Be,
                    "Float64LE" => DataType::F64Le,
                    "Float64BE" => DataType::F64Be,
                    other => {
                        return Err(FormatError::unsupported(
                            path,
                            format!("datatype `{other}` (expected Float32LE/BE or Float64LE/BE)"),
                        ))
                    }
                });
            }
            "file" | "datatype" => {}
            _ => kept.push((k, v)),
        }
    }
    let data_offset = match data_offset {
        Some(o) => o,
        None => {
            warnings.push(Warning::new(
                path,
                "no `file: . OFFSET` key; data assumed to start right after END",
            ));
            end_at
        }
    };
    if data_offset < end_at || data_offset > data.len() as u64 {
        return Err(fmt_err(
            data_offset,
            &format!(
                "data offset {data_offset} is outside the file's data area (header ends at byte {end_at}, file has {} bytes)",
                data.len()
            ),
        ));
    }
    let dtype = dtype.unwrap_or_else(|| {
        warnings.push(Warning::new(path, "no `datatype` key; assuming Float32LE"));
        DataType::F32Le
    });
    if let Some(c) = kept.iter().find(|(k, _)| k == "count") {
        if c.1.parse::<u64>().is_err() {
            warnings.push(Warning::new(
                path,
                format!("header `count: {}` is not a number; ignored", c.1),
            ));
        }
    }
    Ok(Header {
        keys: kept,
        data_offset,
        dtype,
    })
}

fn parse_file_value(v: &[u8]) -> IResult<&[u8], (&[u8], &[u8])> {
    let ws = |c: u8| c == b' ' || c == b'\t';
    let (r, _) = take_while(ws)(v)?;
    let (r, name) = take_till(ws)(r)?;
    let (r, _) = take_while(ws)(r)?;
    let (r, off) = take_till(ws)(r)?;
    Ok((r, (name, off)))
}

/// The header of a whole file (or its start) as every reader sees it: the parsed header
/// with its warnings, the Float64 rounding warning, and the `Meta` (the header's keys move
/// there).
pub(crate) fn open_header(
    data: &[u8],
    path: &Path,
    warnings: &mut Vec<Warning>,
) -> Result<(Header, Meta), FormatError> {
    let mut h = parse_header(data, path, warnings)?;
    if matches!(h.dtype, DataType::F64Le | DataType::F64Be) {
        warnings.push(Warning::new(
            path,
            "Float64 positions are rounded to float32",
        ));
    }
    let meta = Meta {
        format: Format::Tck,
        spatial: None,
        header: std::mem::take(&mut h.keys),
        point_data: Vec::new(),
        streamline_data: Vec::new(),
    };
    Ok((h, meta))
}

pub(crate) struct TckReader {
    path: PathBuf,
    src: Source,
    dtype: DataType,
    done: bool,
    carry: Vec<[f32; 3]>,
    /// Streamlines already handed out.
    emitted: u64,
    chunk_points: usize,
    empty_streamlines: u64,
}

impl TckReader {
    pub fn open(
        path: &Path,
        streaming: bool,
        warnings: &mut Vec<Warning>,
    ) -> Result<(TckReader, Meta), FormatError> {
        let mut file = open_input(path)?;
        let map = map_file(&mut file).map_err(|e| FormatError::io(path, e))?;
        Self::from_parts(path, map, streaming.then_some(file), warnings)
    }

    /// `file` given: stream the body from it; otherwise read the body from `map`.
    pub fn from_parts(
        path: &Path,
        map: crate::mmap::Mapped,
        file: Option<std::fs::File>,
        warnings: &mut Vec<Warning>,
    ) -> Result<(TckReader, Meta), FormatError> {
        let (h, meta) = open_header(&map, path, warnings)?;
        let len = map.len() as u64;
        let (src, chunk_points) = if let Some(mut file) = file {
            drop(map);
            use std::io::{Seek, SeekFrom};
            file.seek(SeekFrom::Start(h.data_offset))
                .map_err(|e| FormatError::io(path, e))?;
            (Source::from_file(file, h.data_offset, len), CHUNK_POINTS)
        } else {
            (Source::from_map(map, h.data_offset as usize), usize::MAX)
        };
        Ok((
            TckReader {
                path: path.to_path_buf(),
                src,
                dtype: h.dtype,
                done: false,
                carry: Vec::new(),
                emitted: 0,
                chunk_points,
                empty_streamlines: 0,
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
        let tsize = self.dtype.size();
        let mut t = Tractogram::new();
        t.points = std::mem::take(&mut self.carry);
        // Every triplet is at least 12 bytes, so this bounds the allocation by the file.
        let cap = (self.src.remaining() / tsize as u64)
            .min((self.chunk_points as u64).saturating_add(1 << 16));
        t.points.reserve(cap as usize);
        // Big blocks from the map (no copy); a few MB at a time from a file.
        let block = if self.src.is_mapped() {
            usize::MAX / 2 / tsize * tsize
        } else {
            (4 << 20) / tsize * tsize
        };
        loop {
            let block_start = self.src.pos();
            let dtype = self.dtype;
            let bytes = self
                .src
                .take(block)
                .map_err(|e| FormatError::io(&self.path, e))?;
            let at_eof = bytes.len() < block;
            let whole = bytes.len() / tsize * tsize;
            let (ended, used) = scan(dtype, &bytes[..whole], &mut t.points, &mut t.offsets);
            let partial = bytes.len() - whole;
            if ended {
                let _ = used;
                // Points after the last NaN and before the Inf belong to no streamline:
                // MRtrix drops them, and so does the scanner of `stats`; say so.
                let last = *t.offsets.last().unwrap_or(&0) as usize;
                if t.points.len() > last {
                    warnings.push(dropped_before_end(&self.path, t.points.len() - last));
                }
                t.points.truncate(last);
                self.done = true;
                break;
            }
            if at_eof {
                let streamline = self.emitted + t.n_streamlines() as u64;
                if partial != 0 {
                    return Err(FormatError::format(
                        &self.path,
                        Location::Byte(block_start + whole as u64),
                        format!(
                            "file ends inside a point triplet ({partial} of {tsize} bytes) in streamline {streamline}: truncated"
                        ),
                    ));
                }
                let last = *t.offsets.last().unwrap_or(&0) as usize;
                if t.points.len() > last {
                    return Err(FormatError::format(
                        &self.path,
                        Location::Streamline {
                            index: streamline,
                            byte: Some(block_start + whole as u64),
                        },
                        "file ends inside a streamline (no NaN or Inf terminator): truncated",
                    ));
                }
                warnings.push(Warning::new(
                    &self.path,
                    "no Inf end-of-file marker after the last streamline",
                ));
                self.done = true;
                break;
            }
            if t.points.len() >= self.chunk_points {
                let last = *t.offsets.last().unwrap_or(&0) as usize;
                if last > 0 {
                    self.carry = t.points.split_off(last);
                    break;
                }
            }
        }
        let empties = t.offsets.windows(2).filter(|w| w[0] == w[1]).count() as u64;
        if empties > 0 {
            self.empty_streamlines += empties;
        }
        self.emitted += t.n_streamlines() as u64;
        if self.done && self.empty_streamlines > 0 {
            warnings.push(Warning::new(
                &self.path,
                format!(
                    "{} empty streamline(s) (NaN right after NaN) kept as 0-point streamlines",
                    self.empty_streamlines
                ),
            ));
        }
        if t.n_streamlines() == 0 && self.done && self.emitted > 0 {
            return Ok(None);
        }
        Ok(Some(t))
    }
}

/// Appends the triplets of `bytes` (whole triplets only). Returns (hit end marker, bytes used).
fn scan(
    dtype: DataType,
    bytes: &[u8],
    pts: &mut Vec<[f32; 3]>,
    offs: &mut Vec<u64>,
) -> (bool, usize) {
    // Find the x components that are not finite; copy each run of ordinary points between
    // them in one `extend`, which sizes the vector once per run instead of once per point.
    macro_rules! run {
        ($n:expr, $conv:expr) => {{
            let step = 3 * $n;
            let mut run_start = 0usize;
            let conv3 = |c: &[u8]| {
                [
                    $conv(&c[0..$n]) as f32,
                    $conv(&c[$n..2 * $n]) as f32,
                    $conv(&c[2 * $n..3 * $n]) as f32,
                ]
            };
            for (i, c) in bytes.chunks_exact(step).enumerate() {
                let x = $conv(&c[0..$n]);
                if !x.is_finite() {
                    pts.extend(
                        bytes[run_start * step..i * step]
                            .chunks_exact(step)
                            .map(conv3),
                    );
                    run_start = i + 1;
                    if x.is_nan() {
                        offs.push(pts.len() as u64);
                    } else {
                        return (true, (i + 1) * step);
                    }
                }
            }
            let whole = bytes.len() / step;
            pts.extend(
                bytes[run_start * step..whole * step]
                    .chunks_exact(step)
                    .map(conv3),
            );
            (false, bytes.len())
        }};
    }
    fn a4(b: &[u8]) -> [u8; 4] {
        [b[0], b[1], b[2], b[3]]
    }
    fn a8(b: &[u8]) -> [u8; 8] {
        [b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]
    }
    match dtype {
        DataType::F32Le => run!(4, |b: &[u8]| f32::from_le_bytes(a4(b))),
        DataType::F32Be => run!(4, |b: &[u8]| f32::from_be_bytes(a4(b))),
        DataType::F64Le => run!(8, |b: &[u8]| f64::from_le_bytes(a8(b))),
        DataType::F64Be => run!(8, |b: &[u8]| f64::from_be_bytes(a8(b))),
    }
}

pub(crate) struct TckWriter {
    path: PathBuf,
    out: BufWriter<crate::output::OutputFile>,
    count_at: u64,
    count: u64,
    buf: Vec<u8>,
}

const COUNT_DIGITS: usize = 10;

impl TckWriter {
    pub fn create(
        path: &Path,
        meta: &Meta,
        warnings: &mut Vec<Warning>,
    ) -> Result<TckWriter, FormatError> {
        if meta.spatial.is_some() {
            warnings.push(Warning::new(
                path,
                "tck cannot hold the spatial header (voxel-to-RAS affine, dimensions, voxel sizes, voxel order); dropped (points stay in RAS+ mm)",
            ));
        }
        if !meta.point_data.is_empty() {
            warnings.push(Warning::new(
                path,
                format!(
                    "tck cannot hold per-point data; dropped: {}",
                    crate::names(meta.point_data.iter().map(|p| &p.0))
                ),
            ));
        }
        if !meta.streamline_data.is_empty() {
            warnings.push(Warning::new(
                path,
                format!(
                    "tck cannot hold per-streamline data; dropped: {}",
                    crate::names(meta.streamline_data.iter().map(|p| &p.0))
                ),
            ));
        }
        let mut text = String::from("mrtrix tracks\n");
        for (k, v) in &meta.header {
            let k = k.replace([':', '\n', '\r'], "_");
            if matches!(k.as_str(), "count" | "file" | "datatype" | "END") {
                continue;
            }
            // A multi-line value goes back as repeated keys, which both MRtrix and nibabel keep.
            for part in v.split('\n') {
                text.push_str(&format!("{k}: {}\n", part.trim_end_matches('\r')));
            }
        }
        let count_at = (text.len() + "count: ".len()) as u64;
        text.push_str(&format!("count: {}\n", "0".repeat(COUNT_DIGITS)));
        text.push_str("datatype: Float32LE\n");
        // The offset's own digits are part of the header it points past.
        let base = text.len() + "file: . \nEND\n".len();
        let mut digits = 1;
        while (base + digits).to_string().len() != digits {
            digits += 1;
        }
        text.push_str(&format!("file: . {}\nEND\n", base + digits));
        let tmp = temp_for(path)?;
        let mut out = BufWriter::with_capacity(4 << 20, tmp);
        out.write_all(text.as_bytes())
            .map_err(|e| FormatError::io(path, e))?;
        Ok(TckWriter {
            path: path.to_path_buf(),
            out,
            count_at,
            count: 0,
            buf: Vec::new(),
        })
    }

    pub fn write_chunk(&mut self, t: &Tractogram) -> Result<(), FormatError> {
        const NAN: [u8; 4] = f32::NAN.to_le_bytes();
        for i in 0..t.n_streamlines() {
            let s = t.streamline(i);
            if let Some(j) = s.iter().position(|p| !p[0].is_finite()) {
                // A non-finite x is a delimiter in .tck: writing it would split or end the file.
                return Err(FormatError::parameter(
                    &self.path,
                    format!(
                        "streamline {} point {j} has x = {}, which .tck reads as a delimiter",
                        self.count + i as u64,
                        s[j][0]
                    ),
                ));
            }
            self.buf.clear();
            self.buf.reserve(s.len() * 12 + 12);
            for p in s {
                for v in p {
                    self.buf.extend_from_slice(&v.to_le_bytes());
                }
            }
            for _ in 0..3 {
                self.buf.extend_from_slice(&NAN);
            }
            self.out
                .write_all(&self.buf)
                .map_err(|e| FormatError::io(&self.path, e))?;
        }
        self.count += t.n_streamlines() as u64;
        Ok(())
    }

    pub fn finish(mut self) -> Result<(), FormatError> {
        let inf = f32::INFINITY.to_le_bytes();
        for _ in 0..3 {
            self.out
                .write_all(&inf)
                .map_err(|e| FormatError::io(&self.path, e))?;
        }
        let mut tmp = self
            .out
            .into_inner()
            .map_err(|e| FormatError::io(&self.path, e.into_error()))?;
        let count = format!("{:0width$}", self.count, width = COUNT_DIGITS);
        if count.len() != COUNT_DIGITS {
            return Err(FormatError::limits(
                &self.path,
                Location::Byte(self.count_at),
                "more than 9999999999 streamlines",
            ));
        }
        patch_at(&mut tmp, self.count_at, count.as_bytes(), &self.path)?;
        persist(tmp, &self.path)
    }
}

/// The warning for `n` points between the last NaN and the Inf end marker (the reader and the
/// `info` scanner drop them alike).
pub(crate) fn dropped_before_end(path: &Path, n: usize) -> Warning {
    Warning::new(
        path,
        format!(
            "{n} points after the last NaN delimiter, before the Inf end marker, belong to no \
             streamline: dropped"
        ),
    )
}
