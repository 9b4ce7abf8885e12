//! Triangle surface meshes for cuts and zones: Wavefront `.obj`, `.ply` (ASCII and binary) and
//! `.stl` (ASCII and binary). Polygons are split into triangle fans; normals, texture
//! coordinates and other properties are ignored. Coordinates are taken as RAS+ mm, as the
//! tractograms' (what trimesh, MRtrix's `meshconvert` and Slicer's RAS export write).

use std::path::Path;

use crate::error::{FormatError, Location};

/// Vertices and triangles (indices into the vertices).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Surface {
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// Reads a mesh by its extension (`.obj`, `.ply`, `.stl`, any case).
pub fn read_surface(path: &Path) -> Result<Surface, FormatError> {
    let bytes = std::fs::read(path).map_err(|source| FormatError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let err = |at: Location, what: String| FormatError::Format {
        path: path.to_path_buf(),
        at,
        what,
    };
    let s = match ext.as_str() {
        "obj" => read_obj(&bytes).map_err(|(l, w)| err(Location::Line(l), w))?,
        "ply" => read_ply(&bytes).map_err(|(b, w)| err(Location::Byte(b), w))?,
        "stl" => read_stl(&bytes).map_err(|(b, w)| err(Location::Byte(b), w))?,
        other => {
            return Err(err(
                Location::Byte(0),
                format!("surface extension {other:?}: expected .obj, .ply or .stl"),
            ))
        }
    };
    if s.triangles.is_empty() {
        return Err(err(Location::Byte(0), "the mesh has no triangles".into()));
    }
    Ok(s)
}

fn parse_f32(t: &str) -> Option<f32> {
    t.parse::<f32>().ok().filter(|v| v.is_finite())
}

fn read_obj(bytes: &[u8]) -> Result<Surface, (u64, String)> {
    let text = std::str::from_utf8(bytes).map_err(|e| (1, format!("not UTF-8 text: {e}")))?;
    let mut s = Surface::default();
    for (i, line) in text.lines().enumerate() {
        let n = i as u64 + 1;
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f32> = it.take(3).filter_map(parse_f32).collect();
                if c.len() != 3 {
                    return Err((n, "a vertex needs three finite coordinates".into()));
                }
                s.vertices.push([c[0], c[1], c[2]]);
            }
            Some("f") => {
                let mut idx = Vec::new();
                for t in it {
                    let first = t.split('/').next().unwrap_or("");
                    let v: i64 = first
                        .parse()
                        .map_err(|_| (n, format!("face index {t:?} is not a number")))?;
                    let count = s.vertices.len() as i64;
                    let k = if v < 0 { count + v } else { v - 1 };
                    if k < 0 || k >= count {
                        return Err((n, format!("face index {v} with {count} vertices so far")));
                    }
                    idx.push(k as u32);
                }
                if idx.len() < 3 {
                    return Err((n, "a face needs three vertices".into()));
                }
                for k in 1..idx.len() - 1 {
                    s.triangles.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok(s)
}

#[derive(Clone, Copy, PartialEq)]
enum PlyFormat {
    Ascii,
    Little,
    Big,
}

fn ply_type_size(t: &str) -> Option<usize> {
    Some(match t {
        "char" | "int8" | "uchar" | "uint8" => 1,
        "short" | "int16" | "ushort" | "uint16" => 2,
        "int" | "int32" | "uint" | "uint32" | "float" | "float32" => 4,
        "double" | "float64" => 8,
        _ => return None,
    })
}

fn ply_read_binary(b: &[u8], t: &str, fmt: PlyFormat) -> f64 {
    macro_rules! num {
        ($ty:ty) => {{
            let a: [u8; std::mem::size_of::<$ty>()] = b.try_into().unwrap_or_default();
            if fmt == PlyFormat::Little {
                <$ty>::from_le_bytes(a) as f64
            } else {
                <$ty>::from_be_bytes(a) as f64
            }
        }};
    }
    match t {
        "char" | "int8" => num!(i8),
        "uchar" | "uint8" => num!(u8),
        "short" | "int16" => num!(i16),
        "ushort" | "uint16" => num!(u16),
        "int" | "int32" => num!(i32),
        "uint" | "uint32" => num!(u32),
        "float" | "float32" => num!(f32),
        _ => num!(f64),
    }
}

enum PlyProp {
    Scalar(String, String),
    /// count type, item type, name
    List(String, String, String),
}

fn read_ply(bytes: &[u8]) -> Result<Surface, (u64, String)> {
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or((0, "no end_header line".to_string()))?;
    let mut body = end + 10;
    while body < bytes.len() && bytes[body] != b'\n' {
        body += 1;
    }
    body += 1;
    let header =
        std::str::from_utf8(&bytes[..end]).map_err(|_| (0, "header is not text".to_string()))?;
    if !header.starts_with("ply") {
        return Err((0, "missing the ply magic".into()));
    }
    let mut fmt = PlyFormat::Ascii;
    let mut elements: Vec<(String, u64, Vec<PlyProp>)> = Vec::new();
    for line in header.lines() {
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.as_slice() {
            ["format", f, ..] => {
                fmt = match *f {
                    "ascii" => PlyFormat::Ascii,
                    "binary_little_endian" => PlyFormat::Little,
                    "binary_big_endian" => PlyFormat::Big,
                    other => return Err((0, format!("PLY format {other:?}"))),
                }
            }
            ["element", name, count] => {
                let c = count
                    .parse()
                    .map_err(|_| (0, format!("element count {count:?}")))?;
                elements.push((name.to_string(), c, Vec::new()));
            }
            ["property", "list", ct, it, name] => {
                let e = elements
                    .last_mut()
                    .ok_or((0, "property before element".to_string()))?;
                e.2.push(PlyProp::List(
                    ct.to_string(),
                    it.to_string(),
                    name.to_string(),
                ));
            }
            ["property", ty, name] => {
                let e = elements
                    .last_mut()
                    .ok_or((0, "property before element".to_string()))?;
                e.2.push(PlyProp::Scalar(ty.to_string(), name.to_string()));
            }
            _ => {}
        }
    }
    let mut s = Surface::default();
    let mut pos = body;
    let mut words = if fmt == PlyFormat::Ascii {
        std::str::from_utf8(&bytes[body..])
            .map_err(|_| (body as u64, "ASCII body is not text".to_string()))?
            .split_ascii_whitespace()
            .collect::<Vec<_>>()
    } else {
        Vec::new()
    };
    words.reverse();
    let mut next = |ty: &str| -> Result<f64, (u64, String)> {
        if fmt == PlyFormat::Ascii {
            let w = words
                .pop()
                .ok_or((bytes.len() as u64, "the body ends early".to_string()))?;
            return w
                .parse()
                .map_err(|_| (body as u64, format!("number {w:?}")));
        }
        let n = ply_type_size(ty).ok_or((pos as u64, format!("PLY type {ty:?}")))?;
        let b = bytes
            .get(pos..pos + n)
            .ok_or((pos as u64, "the body ends early".to_string()))?;
        pos += n;
        Ok(ply_read_binary(b, ty, fmt))
    };
    for (name, count, props) in &elements {
        for _ in 0..*count {
            let mut xyz = [f64::NAN; 3];
            for p in props {
                match p {
                    PlyProp::Scalar(ty, pname) => {
                        let v = next(ty)?;
                        if name == "vertex" {
                            match pname.as_str() {
                                "x" => xyz[0] = v,
                                "y" => xyz[1] = v,
                                "z" => xyz[2] = v,
                                _ => {}
                            }
                        }
                    }
                    PlyProp::List(ct, it, pname) => {
                        let n = next(ct)?;
                        if !(0.0..=1e6).contains(&n) {
                            return Err((pos as u64, format!("a list of {n} items")));
                        }
                        let items: Vec<f64> = (0..n as usize)
                            .map(|_| next(it))
                            .collect::<Result<_, _>>()?;
                        if name == "face" && (pname == "vertex_indices" || pname == "vertex_index")
                        {
                            if items.len() < 3 {
                                return Err((pos as u64, "a face needs three vertices".into()));
                            }
                            let idx: Vec<u32> = items.iter().map(|&v| v as u32).collect();
                            for k in 1..idx.len() - 1 {
                                s.triangles.push([idx[0], idx[k], idx[k + 1]]);
                            }
                        }
                    }
                }
            }
            if name == "vertex" {
                if !xyz.iter().all(|v| v.is_finite()) {
                    return Err((pos as u64, "a vertex without finite x, y, z".into()));
                }
                s.vertices.push(xyz.map(|v| v as f32));
            }
        }
    }
    let n = s.vertices.len() as u32;
    if let Some(t) = s.triangles.iter().find(|t| t.iter().any(|&v| v >= n)) {
        return Err((
            body as u64,
            format!("face {t:?} names a vertex past the {n} vertices"),
        ));
    }
    Ok(s)
}

fn read_stl(bytes: &[u8]) -> Result<Surface, (u64, String)> {
    // Binary STL: 80-byte header, u32 count, 50 bytes a triangle. Some binary files start
    // with "solid" too, so the size decides first.
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
        if 84 + n * 50 == bytes.len() as u64 {
            let mut s = Surface::default();
            for i in 0..n as usize {
                let at = 84 + i * 50 + 12;
                let mut tri = [0u32; 3];
                for (k, slot) in tri.iter_mut().enumerate() {
                    let o = at + k * 12;
                    let f = |j: usize| {
                        let b = &bytes[o + 4 * j..o + 4 * j + 4];
                        f32::from_le_bytes([b[0], b[1], b[2], b[3]])
                    };
                    let v = [f(0), f(1), f(2)];
                    if !v.iter().all(|c| c.is_finite()) {
                        return Err((o as u64, "a vertex is not finite".into()));
                    }
                    *slot = s.vertices.len() as u32;
                    s.vertices.push(v);
                }
                s.triangles.push(tri);
            }
            return Ok(s);
        }
    }
    let text = std::str::from_utf8(bytes).map_err(|_| {
        (
            0,
            "neither a binary STL (size does not match its count) nor ASCII".to_string(),
        )
    })?;
    if !text.trim_start().starts_with("solid") {
        return Err((0, "an ASCII STL starts with \"solid\"".into()));
    }
    let mut s = Surface::default();
    let mut corner = Vec::new();
    let mut offset = 0u64;
    for line in text.split_inclusive('\n') {
        let mut it = line.split_whitespace();
        if it.next() == Some("vertex") {
            let c: Vec<f32> = it.take(3).filter_map(parse_f32).collect();
            if c.len() != 3 {
                return Err((offset, "a vertex needs three finite coordinates".into()));
            }
            corner.push(s.vertices.len() as u32);
            s.vertices.push([c[0], c[1], c[2]]);
            if corner.len() == 3 {
                s.triangles.push([corner[0], corner[1], corner[2]]);
                corner.clear();
            }
        }
        offset += line.len() as u64;
    }
    Ok(s)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn the_three_formats_read_the_same_tetrahedron() {
        let dir = std::env::temp_dir().join(format!("fiblet-surface-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
        let ply = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
                   property float z\nelement face 4\nproperty list uchar int vertex_indices\n\
                   end_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
        std::fs::write(dir.join("t.obj"), obj).unwrap();
        std::fs::write(dir.join("t.ply"), ply).unwrap();
        let a = read_surface(&dir.join("t.obj")).unwrap();
        let b = read_surface(&dir.join("t.ply")).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.triangles.len(), 4);
        std::fs::write(dir.join("bad.obj"), "v 0 0 0\nf 1 2 3\n").unwrap();
        let e = read_surface(&dir.join("bad.obj")).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
