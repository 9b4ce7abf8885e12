//! Legacy VTK POLYDATA (`# vtk DataFile Version x.y`), ASCII or BINARY (big-endian):
//! POINTS, LINES in the 4.x `count i0 i1 ...` layout or the 5.1 OFFSETS/CONNECTIVITY layout
//! (detected from the keyword, not the version), POINT_DATA/CELL_DATA attributes mapped to
//! per-point and per-streamline data. Other cell kinds are read and ignored.

use crate::error::{FormatError, Location, Warning};
use crate::mmap::map_file;
use crate::tractogram::{DataArray, Tractogram};
use crate::{open_input, persist, temp_for, WriteOptions};
use nom::bytes::complete::take_till;
use nom::IResult;
use std::io::{BufWriter, Write};
use std::path::Path;

struct Cur<'a> {
    d: &'a [u8],
    pos: usize,
    binary: bool,
    path: &'a Path,
}

fn raw_line(i: &[u8]) -> IResult<&[u8], &[u8]> {
    let (rest, l) = take_till(|c| c == b'\n')(i)?;
    let rest = rest.strip_prefix(b"\n").unwrap_or(rest);
    Ok((rest, l.strip_suffix(b"\r").unwrap_or(l)))
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Ty {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    U64,
    I64,
    F32,
    F64,
}

impl Ty {
    fn parse(s: &str) -> Option<Ty> {
        Some(match s.to_ascii_lowercase().as_str() {
            "unsigned_char" | "vtktypeuint8" => Ty::U8,
            "char" | "signed_char" | "vtktypeint8" => Ty::I8,
            "unsigned_short" | "vtktypeuint16" => Ty::U16,
            "short" | "vtktypeint16" => Ty::I16,
            "unsigned_int" | "vtktypeuint32" => Ty::U32,
            "int" | "vtktypeint32" => Ty::I32,
            "unsigned_long" | "vtktypeuint64" => Ty::U64,
            "long" | "vtktypeint64" | "vtkidtype" => Ty::I64,
            "float" | "vtktypefloat32" => Ty::F32,
            "double" | "vtktypefloat64" => Ty::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Ty::U8 | Ty::I8 => 1,
            Ty::U16 | Ty::I16 => 2,
            Ty::U32 | Ty::I32 | Ty::F32 => 4,
            Ty::U64 | Ty::I64 | Ty::F64 => 8,
        }
    }
}

fn be<const N: usize>(b: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&b[..N]);
    a
}

impl<'a> Cur<'a> {
    fn err(&self, what: impl Into<String>) -> FormatError {
        FormatError::format(self.path, Location::Byte(self.pos as u64), what)
    }

    fn raw_line(&mut self) -> Option<String> {
        if self.pos >= self.d.len() {
            return None;
        }
        let rest = &self.d[self.pos..];
        let (r, l) = raw_line(rest).ok()?;
        self.pos += rest.len() - r.len();
        Some(String::from_utf8_lossy(l).into_owned())
    }

    /// The next non-blank line, split into words.
    fn words(&mut self) -> Option<(usize, Vec<String>)> {
        loop {
            let at = self.pos;
            let l = self.raw_line()?;
            let w: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            if !w.is_empty() {
                return Some((at, w));
            }
        }
    }

    fn peek_words(&mut self) -> Option<Vec<String>> {
        let save = self.pos;
        let w = self.words().map(|x| x.1);
        self.pos = save;
        w
    }

    fn token(&mut self) -> Option<&'a str> {
        let d = self.d;
        while self.pos < d.len() && d[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        let s = self.pos;
        while self.pos < d.len() && !d[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        if s == self.pos {
            None
        } else {
            std::str::from_utf8(&d[s..self.pos]).ok()
        }
    }

    fn check_count(&self, count: u64, ty: Ty, what: &str) -> Result<usize, FormatError> {
        let remaining = (self.d.len() - self.pos) as u64;
        // Binary values take their size; ASCII values at least 2 bytes (digit + separator).
        let min = if self.binary { ty.size() as u64 } else { 1 };
        match count.checked_mul(min) {
            Some(n) if n <= remaining + 1 => Ok(count as usize),
            _ => Err(FormatError::limits(
                self.path,
                Location::Byte(self.pos as u64),
                format!("{what}: {count} values claimed but only {remaining} bytes remain: truncated or bad count"),
            )),
        }
    }

    /// The next `n` binary values of `size` bytes, checked against the end of the file; the
    /// caller advances `pos` once it has decoded them.
    fn binary_block(&self, n: usize, size: usize, what: &str) -> Result<&'a [u8], FormatError> {
        let need = n * size;
        if self.pos + need > self.d.len() {
            return Err(self.err(format!(
                "{what}: truncated binary block ({need} bytes needed)"
            )));
        }
        Ok(&self.d[self.pos..self.pos + need])
    }

    /// The next `n` ASCII tokens parsed as `T`; `kind` names what a token must be in errors.
    fn ascii_values<T: std::str::FromStr>(
        &mut self,
        n: usize,
        what: &str,
        kind: &str,
    ) -> Result<Vec<T>, FormatError> {
        let mut out = Vec::with_capacity(n.min((self.d.len() - self.pos) / 2 + 1));
        for i in 0..n {
            let at = self.pos;
            let t = self.token().ok_or_else(|| {
                self.err(format!(
                    "{what}: file ends after {i} of {n} values: truncated"
                ))
            })?;
            out.push(t.parse::<T>().map_err(|_| {
                FormatError::format(
                    self.path,
                    Location::Byte(at as u64),
                    format!("{what}: `{t}` is not {kind}"),
                )
            })?);
        }
        Ok(out)
    }

    /// `count` values as f64 (exact for every type but 64-bit ints beyond 2^53).
    fn values_f64(&mut self, count: u64, ty: Ty, what: &str) -> Result<Vec<f64>, FormatError> {
        let n = self.check_count(count, ty, what)?;
        if !self.binary {
            return self.ascii_values(n, what, "a number");
        }
        let sz = ty.size();
        let b = self.binary_block(n, sz, what)?;
        let out = b
            .chunks_exact(sz)
            .map(|c| match ty {
                Ty::U8 => c[0] as f64,
                Ty::I8 => c[0] as i8 as f64,
                Ty::U16 => u16::from_be_bytes(be(c)) as f64,
                Ty::I16 => i16::from_be_bytes(be(c)) as f64,
                Ty::U32 => u32::from_be_bytes(be(c)) as f64,
                Ty::I32 => i32::from_be_bytes(be(c)) as f64,
                Ty::U64 => u64::from_be_bytes(be(c)) as f64,
                Ty::I64 => i64::from_be_bytes(be(c)) as f64,
                Ty::F32 => f32::from_be_bytes(be(c)) as f64,
                Ty::F64 => f64::from_be_bytes(be(c)),
            })
            .collect();
        self.pos += b.len();
        Ok(out)
    }

    /// Points and float data keep float32 exactly (no detour through text or f64 rounding).
    fn values_f32(&mut self, count: u64, ty: Ty, what: &str) -> Result<Vec<f32>, FormatError> {
        if ty == Ty::F32 {
            let n = self.check_count(count, ty, what)?;
            if !self.binary {
                return self.ascii_values(n, what, "a number");
            }
            let b = self.binary_block(n, 4, what)?;
            let v = b
                .chunks_exact(4)
                .map(|c| f32::from_be_bytes(be(c)))
                .collect();
            self.pos += b.len();
            return Ok(v);
        }
        Ok(self
            .values_f64(count, ty, what)?
            .into_iter()
            .map(|v| v as f32)
            .collect())
    }

    fn ints(&mut self, count: u64, ty: Ty, what: &str) -> Result<Vec<i64>, FormatError> {
        let n = self.check_count(count, ty, what)?;
        if !self.binary {
            return self.ascii_values(n, what, "an integer");
        }
        let sz = ty.size();
        let b = self.binary_block(n, sz, what)?;
        let v = b
            .chunks_exact(sz)
            .map(|c| match ty {
                Ty::I32 => i32::from_be_bytes(be(c)) as i64,
                Ty::U32 => u32::from_be_bytes(be(c)) as i64,
                Ty::I64 | Ty::U64 => i64::from_be_bytes(be(c)),
                Ty::I16 => i16::from_be_bytes(be(c)) as i64,
                Ty::U16 => u16::from_be_bytes(be(c)) as i64,
                Ty::U8 => c[0] as i64,
                Ty::I8 => c[0] as i8 as i64,
                Ty::F32 => f32::from_be_bytes(be(c)) as i64,
                Ty::F64 => f64::from_be_bytes(be(c)) as i64,
            })
            .collect();
        self.pos += b.len();
        Ok(v)
    }

    /// Skips a 5.1 `METADATA` block (ends at a blank line).
    fn skip_metadata(&mut self) {
        while let Some(l) = self.raw_line() {
            if l.trim().is_empty() {
                break;
            }
        }
    }
}

fn num<T: std::str::FromStr>(
    w: &[String],
    i: usize,
    at: usize,
    path: &Path,
) -> Result<T, FormatError> {
    w.get(i).and_then(|s| s.parse().ok()).ok_or_else(|| {
        FormatError::format(
            path,
            Location::Byte(at as u64),
            format!(
                "`{}`: expected a non-negative number in position {}",
                w.join(" "),
                i + 1
            ),
        )
    })
}

fn ty_of(w: &[String], i: usize, at: usize, path: &Path) -> Result<Ty, FormatError> {
    let s = w.get(i).map(String::as_str).unwrap_or("");
    Ty::parse(s).ok_or_else(|| {
        if s.is_empty() {
            FormatError::format(
                path,
                Location::Byte(at as u64),
                format!("`{}`: missing data type", w.join(" ")),
            )
        } else {
            FormatError::unsupported(path, format!("VTK data type `{s}` (byte {at})"))
        }
    })
}

fn decode_name(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            let hex = std::str::from_utf8(&b[i + 1..i + 3]).ok();
            if let Some(v) = hex.and_then(|h| u8::from_str_radix(h, 16).ok()) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn encode_name(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        if c.is_ascii_graphic() && c != '%' {
            out.push(c);
        } else {
            for b in c.to_string().bytes() {
                out.push_str(&format!("%{b:02X}"));
            }
        }
    }
    if out.is_empty() {
        out.push_str("unnamed");
    }
    out
}

/// Cells as (offsets, connectivity) whatever the layout.
fn read_cells(c: &mut Cur, w: &[String], at: usize) -> Result<(Vec<i64>, Vec<i64>), FormatError> {
    let path = c.path;
    let a: u64 = num(w, 1, at, path)?;
    let b: u64 = num(w, 2, at, path)?;
    let kw = &w[0];
    if c.peek_words().map(|p| p[0].eq_ignore_ascii_case("OFFSETS")) == Some(true) {
        let (oat, ow) = c.words().unwrap_or_default();
        let oty = ty_of(&ow, 1, oat, path)?;
        let offs = c.ints(a, oty, &format!("{kw} offsets"))?;
        let (cat, cw) = c
            .words()
            .ok_or_else(|| c.err(format!("{kw}: CONNECTIVITY missing after OFFSETS")))?;
        if !cw[0].eq_ignore_ascii_case("CONNECTIVITY") {
            return Err(FormatError::format(
                path,
                Location::Byte(cat as u64),
                format!(
                    "expected CONNECTIVITY after {kw} OFFSETS, found `{}`",
                    cw[0]
                ),
            ));
        }
        let cty = ty_of(&cw, 1, cat, path)?;
        let conn = c.ints(b, cty, &format!("{kw} connectivity"))?;
        if a == 0 {
            return Ok((vec![0], conn));
        }
        if offs[0] != 0 {
            return Err(FormatError::format(
                path,
                Location::Byte(oat as u64),
                format!("{kw} offsets start at {} instead of 0", offs[0]),
            ));
        }
        for (i, win) in offs.windows(2).enumerate() {
            if win[1] < win[0] {
                return Err(FormatError::format(
                    path,
                    Location::Streamline {
                        index: i as u64,
                        byte: Some(oat as u64),
                    },
                    format!("{kw} offsets decrease ({} then {})", win[0], win[1]),
                ));
            }
        }
        let last = *offs.last().unwrap_or(&0);
        if last != b as i64 {
            return Err(FormatError::format(
                path,
                Location::Byte(oat as u64),
                format!("last {kw} offset {last} differs from the connectivity size {b}"),
            ));
        }
        return Ok((offs, conn));
    }
    let data_at = c.pos;
    let raw = c.ints(b, Ty::I32, &format!("{kw} cells"))?;
    let mut offs = Vec::with_capacity((a as usize).min(raw.len() + 1));
    offs.push(0i64);
    let mut conn = Vec::with_capacity(raw.len().saturating_sub(a as usize));
    let mut i = 0usize;
    for cell in 0..a {
        let n = *raw.get(i).ok_or_else(|| {
            FormatError::format(
                path,
                Location::Streamline {
                    index: cell,
                    byte: Some(data_at as u64),
                },
                format!("{kw}: {a} cells claimed but the {b} values end after {cell}"),
            )
        })?;
        if n < 0 || (i + 1) as u64 + n as u64 > raw.len() as u64 {
            return Err(FormatError::format(
                path,
                Location::Streamline {
                    index: cell,
                    byte: Some(data_at as u64),
                },
                format!("{kw}: cell of {n} points runs past the {b} values"),
            ));
        }
        conn.extend_from_slice(&raw[i + 1..i + 1 + n as usize]);
        i += 1 + n as usize;
        offs.push(conn.len() as i64);
    }
    if i != raw.len() {
        return Err(FormatError::format(
            path,
            Location::Byte(data_at as u64),
            format!("{kw}: size {b} does not match the {a} cells ({i} values used)"),
        ));
    }
    Ok((offs, conn))
}

struct Attr {
    name: String,
    columns: usize,
    data: Vec<f32>,
    /// Read from COLOR_SCALARS (values 0..255, written back as such).
    color: bool,
}

/// The header key listing (VTK-encoded, space-separated) the arrays read from COLOR_SCALARS,
/// so that a `.vtk` written from them stores them as colour scalars again.
pub(crate) const COLOR_KEY: &str = "vtk_color_scalars";

fn read_attrs(
    c: &mut Cur,
    n: u64,
    w: &[String],
    at: usize,
    out: &mut Vec<Attr>,
) -> Result<bool, FormatError> {
    let path = c.path;
    let kw = w[0].to_ascii_uppercase();
    match kw.as_str() {
        "SCALARS" => {
            let name = decode_name(w.get(1).map(String::as_str).unwrap_or("scalars"));
            let ty = ty_of(w, 2, at, path)?;
            let k: usize = if w.len() > 3 { num(w, 3, at, path)? } else { 1 };
            if !(1..=4).contains(&k) {
                return Err(FormatError::format(
                    path,
                    Location::Byte(at as u64),
                    format!("SCALARS `{name}` has {k} components (1..4 allowed)"),
                ));
            }
            if c.peek_words()
                .map(|p| p[0].eq_ignore_ascii_case("LOOKUP_TABLE"))
                == Some(true)
            {
                c.words();
            }
            let data = c.values_f32(n * k as u64, ty, &format!("SCALARS {name}"))?;
            out.push(Attr {
                name,
                columns: k,
                data,
                color: false,
            });
        }
        "COLOR_SCALARS" => {
            let name = decode_name(w.get(1).map(String::as_str).unwrap_or("colors"));
            let k: usize = num(w, 2, at, path)?;
            if !(1..=4).contains(&k) {
                return Err(FormatError::format(
                    path,
                    Location::Byte(at as u64),
                    format!("COLOR_SCALARS `{name}` has {k} components (1..4 allowed)"),
                ));
            }
            let ty = if c.binary { Ty::U8 } else { Ty::F32 };
            let mut data = c.values_f32(n * k as u64, ty, &format!("COLOR_SCALARS {name}"))?;
            if !c.binary {
                // VTK stores colour scalars as unsigned char: ASCII [0,1] floats become 0..255.
                for v in data.iter_mut() {
                    *v = (*v * 255.0).round().clamp(0.0, 255.0);
                }
            }
            out.push(Attr {
                name,
                columns: k,
                data,
                color: true,
            });
        }
        "VECTORS" | "NORMALS" | "TENSORS" => {
            let name = decode_name(w.get(1).map(String::as_str).unwrap_or("vectors"));
            let ty = ty_of(w, 2, at, path)?;
            let k = if kw == "TENSORS" { 9 } else { 3 };
            let data = c.values_f32(n * k as u64, ty, &format!("{kw} {name}"))?;
            out.push(Attr {
                name,
                columns: k,
                data,
                color: false,
            });
        }
        "TEXTURE_COORDINATES" => {
            let name = decode_name(w.get(1).map(String::as_str).unwrap_or("tcoords"));
            let k: usize = num(w, 2, at, path)?;
            if !(1..=3).contains(&k) {
                return Err(FormatError::format(
                    path,
                    Location::Byte(at as u64),
                    "TEXTURE_COORDINATES dimension must be 1..3",
                ));
            }
            let ty = ty_of(w, 3, at, path)?;
            let data = c.values_f32(n * k as u64, ty, &format!("{kw} {name}"))?;
            out.push(Attr {
                name,
                columns: k,
                data,
                color: false,
            });
        }
        "LOOKUP_TABLE" => {
            let size: u64 = num(w, 2, at, path)?;
            let ty = if c.binary { Ty::U8 } else { Ty::F32 };
            c.values_f32(size.saturating_mul(4), ty, "LOOKUP_TABLE")?;
        }
        "FIELD" => {
            let k: u64 = num(w, 2, at, path)?;
            for _ in 0..k {
                let (aat, aw) = c
                    .words()
                    .ok_or_else(|| c.err("FIELD: file ends before all arrays"))?;
                if aw[0].eq_ignore_ascii_case("METADATA") {
                    c.skip_metadata();
                    continue;
                }
                if aw[0] == "NULL_ARRAY" {
                    continue;
                }
                let name = decode_name(&aw[0]);
                let ncomp: u64 = num(&aw, 1, aat, path)?;
                let ntup: u64 = num(&aw, 2, aat, path)?;
                let ty = ty_of(&aw, 3, aat, path)?;
                let total = ncomp.checked_mul(ntup).ok_or_else(|| {
                    FormatError::limits(
                        path,
                        Location::Byte(aat as u64),
                        "FIELD array size overflows",
                    )
                })?;
                let data = c.values_f32(total, ty, &format!("FIELD array {name}"))?;
                if c.peek_words()
                    .map(|p| p[0].eq_ignore_ascii_case("METADATA"))
                    == Some(true)
                {
                    c.words();
                    c.skip_metadata();
                }
                if ntup == n && ncomp >= 1 {
                    out.push(Attr {
                        name,
                        columns: ncomp as usize,
                        data,
                        color: false,
                    });
                }
            }
        }
        "METADATA" => c.skip_metadata(),
        _ => return Ok(false),
    }
    Ok(true)
}

pub(crate) fn read(path: &Path) -> Result<(Tractogram, Vec<Warning>), FormatError> {
    let mut file = open_input(path)?;
    let map = map_file(&mut file).map_err(|e| FormatError::io(path, e))?;
    parse(&map, path)
}

pub(crate) fn parse(d: &[u8], path: &Path) -> Result<(Tractogram, Vec<Warning>), FormatError> {
    let mut warnings = Vec::new();
    let mut c = Cur {
        d,
        pos: 0,
        binary: false,
        path,
    };
    let first = c.raw_line().unwrap_or_default();
    if !first
        .trim_start()
        .to_ascii_lowercase()
        .starts_with("# vtk datafile version")
    {
        return Err(FormatError::format(
            path,
            Location::Byte(0),
            "not a legacy VTK file: the first line is not `# vtk DataFile Version x.y`",
        ));
    }
    let _title = c
        .raw_line()
        .ok_or_else(|| c.err("file ends before the title line"))?;
    let (mat, mode) = c
        .words()
        .ok_or_else(|| c.err("file ends before ASCII/BINARY"))?;
    c.binary = match mode[0].to_ascii_uppercase().as_str() {
        "ASCII" => false,
        "BINARY" => true,
        other => {
            return Err(FormatError::format(
                path,
                Location::Byte(mat as u64),
                format!("expected ASCII or BINARY, found `{other}`"),
            ))
        }
    };
    let mut points: Option<Vec<f32>> = None;
    let mut lines: Option<(Vec<i64>, Vec<i64>)> = None;
    let mut cells_before_lines = 0u64;
    let mut other_cells = 0u64;
    let mut point_attrs = Vec::new();
    let mut cell_attrs = Vec::new();
    let mut section: Option<(bool, u64)> = None; // (is point data, rows)
    let mut saw_dataset = false;
    while let Some((at, w)) = c.words() {
        let kw = w[0].to_ascii_uppercase();
        match kw.as_str() {
            "DATASET" => {
                let kind = w.get(1).map(|s| s.to_ascii_uppercase()).unwrap_or_default();
                if kind != "POLYDATA" {
                    return Err(FormatError::unsupported(
                        path,
                        format!("VTK dataset `{kind}` (only POLYDATA holds streamlines)"),
                    ));
                }
                saw_dataset = true;
            }
            "POINTS" => {
                let n: u64 = num(&w, 1, at, path)?;
                let ty = ty_of(&w, 2, at, path)?;
                if ty == Ty::F64 {
                    warnings.push(Warning::new(path, "double POINTS are rounded to float32"));
                }
                let n3 = n.checked_mul(3).ok_or_else(|| {
                    FormatError::limits(path, Location::Byte(at as u64), "POINTS count overflows")
                })?;
                points = Some(c.values_f32(n3, ty, "POINTS")?);
            }
            "LINES" => {
                if lines.is_some() {
                    return Err(FormatError::format(
                        path,
                        Location::Byte(at as u64),
                        "a second LINES section",
                    ));
                }
                lines = Some(read_cells(&mut c, &w, at)?);
            }
            "VERTICES" | "POLYGONS" | "TRIANGLE_STRIPS" => {
                let (o, _) = read_cells(&mut c, &w, at)?;
                let n = o.len().saturating_sub(1) as u64;
                if kw == "VERTICES" {
                    cells_before_lines += n;
                }
                other_cells += n;
                warnings.push(Warning::new(
                    path,
                    format!("{n} {kw} cells ignored (not streamlines)"),
                ));
            }
            "POINT_DATA" | "CELL_DATA" => {
                let n: u64 = num(&w, 1, at, path)?;
                section = Some((kw == "POINT_DATA", n));
            }
            "METADATA" => c.skip_metadata(),
            "FIELD" if section.is_none() => {
                // Dataset-level field data: read to skip it.
                let mut sink = Vec::new();
                read_attrs(&mut c, u64::MAX, &w, at, &mut sink)?;
            }
            _ => {
                let Some((is_point, n)) = section else {
                    return Err(FormatError::format(
                        path,
                        Location::Byte(at as u64),
                        format!("unexpected keyword `{}`", w[0]),
                    ));
                };
                let target = if is_point {
                    &mut point_attrs
                } else {
                    &mut cell_attrs
                };
                if !read_attrs(&mut c, n, &w, at, target)? {
                    return Err(FormatError::format(
                        path,
                        Location::Byte(at as u64),
                        format!("unknown keyword `{}`", w[0]),
                    ));
                }
            }
        }
    }
    if !saw_dataset {
        return Err(FormatError::format(
            path,
            Location::Byte(d.len() as u64),
            "no `DATASET POLYDATA` line",
        ));
    }
    let points = points.unwrap_or_default();
    let n_pts = (points.len() / 3) as u64;
    let (offs, conn) = lines.unwrap_or((vec![0], Vec::new()));
    let mut t = Tractogram::new();
    let identity =
        conn.len() as u64 == n_pts && conn.iter().enumerate().all(|(i, &v)| v == i as i64);
    if let Some((i, &bad)) = conn
        .iter()
        .enumerate()
        .find(|(_, &v)| v < 0 || v as u64 >= n_pts)
    {
        let sl = offs.partition_point(|&o| o <= i as i64).saturating_sub(1);
        return Err(FormatError::format(
            path,
            Location::Streamline {
                index: sl as u64,
                byte: None,
            },
            format!("point index {bad} is outside the {n_pts} POINTS"),
        ));
    }
    if identity {
        t.points = points.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    } else {
        t.points = conn
            .iter()
            .map(|&i| {
                let i = i as usize * 3;
                [points[i], points[i + 1], points[i + 2]]
            })
            .collect();
        let mut used = vec![false; n_pts as usize];
        for &i in &conn {
            used[i as usize] = true;
        }
        let unused = used.iter().filter(|u| !**u).count();
        if unused > 0 {
            warnings.push(Warning::new(
                path,
                format!("{unused} points belong to no line; dropped"),
            ));
        }
    }
    t.offsets = offs.iter().map(|&o| o as u64).collect();
    let n_lines = t.n_streamlines() as u64;
    let colors: Vec<String> = point_attrs
        .iter()
        .chain(&cell_attrs)
        .filter(|a| a.color)
        .map(|a| encode_name(&a.name))
        .collect();
    if !colors.is_empty() {
        t.header.push((COLOR_KEY.to_string(), colors.join(" ")));
    }
    for a in point_attrs {
        if n_pts.checked_mul(a.columns as u64) != Some(a.data.len() as u64) {
            return Err(FormatError::format(
                path,
                Location::Byte(0),
                format!(
                    "POINT_DATA `{}` has {} rows but there are {n_pts} points",
                    a.name,
                    a.data.len() / a.columns.max(1)
                ),
            ));
        }
        let data = if identity {
            a.data
        } else {
            let k = a.columns;
            let mut v = Vec::with_capacity(conn.len() * k);
            for &i in &conn {
                v.extend_from_slice(&a.data[i as usize * k..(i as usize + 1) * k]);
            }
            v
        };
        t.point_data.push(DataArray {
            name: a.name,
            columns: a.columns,
            data,
        });
    }
    let total_cells = n_lines + other_cells;
    for a in cell_attrs {
        let rows = a.data.len() as u64 / a.columns as u64;
        if rows != total_cells {
            return Err(FormatError::format(
                path,
                Location::Byte(0),
                format!(
                    "CELL_DATA `{}` has {rows} rows but there are {total_cells} cells",
                    a.name
                ),
            ));
        }
        let k = a.columns;
        let s = cells_before_lines as usize * k;
        let data = a.data[s..s + n_lines as usize * k].to_vec();
        t.streamline_data.push(DataArray {
            name: a.name,
            columns: k,
            data,
        });
    }
    Ok((t, warnings))
}

pub(crate) fn write(
    path: &Path,
    t: &Tractogram,
    opts: &WriteOptions,
) -> Result<Vec<Warning>, FormatError> {
    let mut warnings = Vec::new();
    if !t.group_data.is_empty() {
        warnings.push(crate::group_data_dropped(path, "vtk", &t.group_data));
    }
    if !t.groups.is_empty() {
        warnings.push(Warning::new(
            path,
            format!(
                "vtk cannot hold streamline groups; dropped: {}",
                crate::names(t.groups.iter().map(|g| &g.0))
            ),
        ));
    }
    let mut w = VtkWriter::create(
        path,
        &crate::Meta::of(crate::Format::Vtk, t),
        opts,
        &mut warnings,
    )?;
    w.write_chunk(t)?;
    w.finish()?;
    Ok(warnings)
}

/// Streams points to the file as chunks arrive (the POINTS count and version are patched
/// in place at the end, as MRtrix does); only offsets and attached data stay in memory,
/// because VTK puts LINES and attributes after all points.
pub(crate) struct VtkWriter {
    path: std::path::PathBuf,
    out: BufWriter<crate::output::OutputFile>,
    ascii: bool,
    version_at: u64,
    count_at: u64,
    offsets: Vec<u64>,
    point_data: Vec<DataArray>,
    streamline_data: Vec<DataArray>,
    /// Names of the arrays written as COLOR_SCALARS.
    colors: Vec<String>,
    text: String,
}

const COUNT_WIDTH: usize = 20;

impl VtkWriter {
    pub fn create(
        path: &Path,
        meta: &crate::Meta,
        opts: &WriteOptions,
        warnings: &mut Vec<Warning>,
    ) -> Result<VtkWriter, FormatError> {
        if meta.spatial.is_some() {
            warnings.push(Warning::new(path, "vtk cannot hold the spatial header (voxel-to-RAS affine, dimensions, voxel sizes, voxel order); dropped (points stay in RAS+ mm)"));
        }
        let dropped: Vec<&String> = meta
            .header
            .iter()
            .map(|k| &k.0)
            .filter(|k| *k != COLOR_KEY)
            .collect();
        if !dropped.is_empty() {
            warnings.push(Warning::new(
                path,
                format!(
                    "vtk cannot hold free-text header keys; dropped: {}",
                    crate::names(dropped.into_iter())
                ),
            ));
        }
        // arrays a .vtk read earlier held as COLOR_SCALARS are written as such again
        let colors: Vec<String> = meta
            .header
            .iter()
            .filter(|(k, _)| k == COLOR_KEY)
            .flat_map(|(_, v)| v.split_whitespace().map(decode_name))
            .collect();
        let ascii = opts.vtk_ascii;
        let head = format!(
            "# vtk DataFile Version 4.2\nfiblets tractogram\n{}\nDATASET POLYDATA\nPOINTS ",
            if ascii { "ASCII" } else { "BINARY" }
        );
        let version_at = "# vtk DataFile Version ".len() as u64;
        let count_at = head.len() as u64;
        let tmp = temp_for(path)?;
        let mut out = BufWriter::with_capacity(4 << 20, tmp);
        writeln!(out, "{head}{:<COUNT_WIDTH$} float", 0).map_err(|e| FormatError::io(path, e))?;
        let mk = |v: &[(String, usize)]| {
            v.iter()
                .map(|(n, c)| DataArray {
                    name: n.clone(),
                    columns: *c,
                    data: Vec::new(),
                })
                .collect()
        };
        Ok(VtkWriter {
            path: path.to_path_buf(),
            out,
            ascii,
            version_at,
            count_at,
            offsets: vec![0],
            point_data: mk(&meta.point_data),
            streamline_data: mk(&meta.streamline_data),
            colors,
            text: String::new(),
        })
    }

    fn floats(&mut self, v: &mut dyn Iterator<Item = f32>, per_line: usize) -> std::io::Result<()> {
        write_floats(&mut self.out, &mut self.text, self.ascii, v, per_line)
    }

    pub fn write_chunk(&mut self, t: &Tractogram) -> Result<(), FormatError> {
        let base = *self.offsets.last().unwrap_or(&0);
        self.offsets
            .extend(t.offsets.iter().skip(1).map(|o| o + base));
        let mut it = t.points.iter().flatten().copied();
        self.floats(&mut it, 9)
            .map_err(|e| FormatError::io(&self.path, e))?;
        for (a, b) in self.point_data.iter_mut().zip(&t.point_data) {
            a.data.extend_from_slice(&b.data);
        }
        for (a, b) in self.streamline_data.iter_mut().zip(&t.streamline_data) {
            a.data.extend_from_slice(&b.data);
        }
        Ok(())
    }

    pub fn finish(mut self) -> Result<(), FormatError> {
        let path = self.path.clone();
        let io = |e: std::io::Error| FormatError::io(&path, e);
        let o = &mut self.out;
        let n_pts = *self.offsets.last().unwrap_or(&0);
        let n_sl = (self.offsets.len() - 1) as u64;
        let ascii = self.ascii;
        if !ascii {
            o.write_all(b"\n").map_err(io)?;
        }
        // Legacy 4.2 (readable by MRtrix and every VTK) unless the int32 cell array overflows.
        let legacy = n_pts + n_sl <= i32::MAX as u64;
        if legacy {
            writeln!(o, "LINES {n_sl} {}", n_sl + n_pts).map_err(io)?;
            let mut line = String::new();
            for w in self.offsets.windows(2) {
                let (a, b) = (w[0], w[1]);
                if ascii {
                    line.clear();
                    line.push_str(&(b - a).to_string());
                    for p in a..b {
                        line.push(' ');
                        line.push_str(&p.to_string());
                    }
                    line.push('\n');
                    o.write_all(line.as_bytes()).map_err(io)?;
                } else {
                    o.write_all(&((b - a) as i32).to_be_bytes()).map_err(io)?;
                    for p in a..b {
                        o.write_all(&(p as i32).to_be_bytes()).map_err(io)?;
                    }
                }
            }
            if !ascii {
                o.write_all(b"\n").map_err(io)?;
            }
        } else {
            writeln!(o, "LINES {} {n_pts}\nOFFSETS vtktypeint64", n_sl + 1).map_err(io)?;
            write_ints(o, ascii, &mut self.offsets.iter().copied()).map_err(io)?;
            writeln!(o, "CONNECTIVITY vtktypeint64").map_err(io)?;
            write_ints(o, ascii, &mut (0..n_pts)).map_err(io)?;
        }
        for (kw, rows, arrays) in [
            ("POINT_DATA", n_pts, &self.point_data),
            ("CELL_DATA", n_sl, &self.streamline_data),
        ] {
            if arrays.is_empty() {
                continue;
            }
            writeln!(o, "{kw} {rows}").map_err(io)?;
            let is_color = |a: &DataArray| {
                (1..=4).contains(&a.columns)
                    && self.colors.contains(&a.name)
                    && a.data
                        .iter()
                        .all(|&v| (0.0..=255.0).contains(&v) && v.fract() == 0.0)
            };
            for a in arrays.iter().filter(|a| is_color(a)) {
                writeln!(o, "COLOR_SCALARS {} {}", encode_name(&a.name), a.columns).map_err(io)?;
                if ascii {
                    write_floats(
                        o,
                        &mut self.text,
                        true,
                        &mut a.data.iter().map(|&v| v / 255.0),
                        a.columns * 3,
                    )
                    .map_err(io)?;
                } else {
                    let bytes: Vec<u8> = a.data.iter().map(|&v| v as u8).collect();
                    o.write_all(&bytes).map_err(io)?;
                    o.write_all(b"\n").map_err(io)?;
                }
            }
            let fields: Vec<&DataArray> = arrays.iter().filter(|a| !is_color(a)).collect();
            if fields.is_empty() {
                continue;
            }
            writeln!(o, "FIELD FieldData {}", fields.len()).map_err(io)?;
            for a in fields {
                writeln!(o, "{} {} {rows} float", encode_name(&a.name), a.columns).map_err(io)?;
                write_floats(
                    o,
                    &mut self.text,
                    ascii,
                    &mut a.data.iter().copied(),
                    a.columns.max(1) * 3,
                )
                .map_err(io)?;
            }
        }
        let mut tmp = self
            .out
            .into_inner()
            .map_err(|e| FormatError::io(&path, e.into_error()))?;
        if !legacy {
            crate::patch_at(&mut tmp, self.version_at, b"5.1", &path)?;
        }
        let count = format!("{n_pts:<COUNT_WIDTH$}");
        crate::patch_at(&mut tmp, self.count_at, count.as_bytes(), &path)?;
        persist(tmp, &path)
    }
}

fn write_floats(
    o: &mut BufWriter<crate::output::OutputFile>,
    line: &mut String,
    ascii: bool,
    v: &mut dyn Iterator<Item = f32>,
    per_line: usize,
) -> std::io::Result<()> {
    if ascii {
        line.clear();
        for (i, x) in v.enumerate() {
            if i % per_line != 0 {
                line.push(' ');
            }
            // Rust prints the shortest text that parses back to the same float32.
            line.push_str(&format!("{x}"));
            if i % per_line == per_line - 1 {
                line.push('\n');
                o.write_all(line.as_bytes())?;
                line.clear();
            }
        }
        if !line.is_empty() {
            line.push('\n');
            o.write_all(line.as_bytes())?;
            line.clear();
        }
    } else {
        let mut buf = Vec::with_capacity(1 << 16);
        for x in v {
            buf.extend_from_slice(&x.to_be_bytes());
            if buf.len() >= 1 << 16 {
                o.write_all(&buf)?;
                buf.clear();
            }
        }
        o.write_all(&buf)?;
    }
    Ok(())
}

fn write_ints(
    o: &mut BufWriter<crate::output::OutputFile>,
    ascii: bool,
    v: &mut dyn Iterator<Item = u64>,
) -> std::io::Result<()> {
    if ascii {
        for (i, x) in v.enumerate() {
            let sep = if i == 0 {
                ""
            } else if i % 9 == 0 {
                "\n"
            } else {
                " "
            };
            write!(o, "{sep}{x}")?;
        }
    } else {
        for x in v {
            o.write_all(&(x as i64).to_be_bytes())?;
        }
    }
    o.write_all(b"\n")
}
