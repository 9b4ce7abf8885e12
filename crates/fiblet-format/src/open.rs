//! Opening any tractogram for drawing: the decoded points on the host and, for a `.fiblet`
//! (or `.fiblet.zst`), its fiblet stream as stored; other formats are compressed with
//! [`encode_chunked`], which reports its progress.

use std::path::Path;

use fiblet_codec::{BoxTransform, CodecError, EncodeParams, EncodeReport, Encoded, Encoder};

use crate::fiblet_file::FibletFile;
use crate::{DataArray, FormatError, Tractogram};

/// A tractogram file read for drawing.
pub struct Opened {
    /// Every streamline in RAS+ mm (a `.fiblet` decoded), with its properties.
    pub tractogram: Tractogram,
    /// The file's own fiblet stream when it is a `.fiblet` (uploaded as stored, never
    /// encoded again).
    pub fiblet: Option<FibletFile>,
}

/// A fiblet stream to upload: a `.fiblet` file (its block array borrowed from the map, not
/// copied) or one encoded here.
pub enum Fiblets {
    File(Box<FibletFile>),
    Encoded(Box<Encoded>),
}

impl Fiblets {
    pub fn header(&self) -> &fiblet_codec::StreamHeader {
        match self {
            Fiblets::File(f) => &f.header,
            Fiblets::Encoded(e) => &e.header,
        }
    }

    pub fn blocks(&self) -> std::borrow::Cow<'_, [u32]> {
        match self {
            Fiblets::File(f) => f.block_words(),
            Fiblets::Encoded(e) => std::borrow::Cow::Borrowed(&e.blocks),
        }
    }

    pub fn fibers(&self) -> std::borrow::Cow<'_, [fiblet_codec::FiberEntry]> {
        match self {
            Fiblets::File(f) => std::borrow::Cow::Owned(f.fibers()),
            Fiblets::Encoded(e) => std::borrow::Cow::Borrowed(&e.fibers),
        }
    }

    /// Bytes of the stream as uploaded (blocks and fiber table).
    pub fn bytes(&self) -> u64 {
        (self.blocks().len() * 4
            + self.fibers().len() * std::mem::size_of::<fiblet_codec::FiberEntry>()) as u64
    }
}

/// Whether `path` names a `.fiblet` or `.fiblet.zst`.
pub fn is_fiblet(path: &Path) -> bool {
    crate::Format::from_path(path) == Some(crate::Format::Fiblet)
}

/// Reads `path` whatever its format (tck, trk, vtk, trx, fft, fiblet).
pub fn open(path: &Path) -> Result<Opened, FormatError> {
    if is_fiblet(path) {
        let file = FibletFile::open(path)?;
        let tractogram = file.to_tractogram()?;
        Ok(Opened {
            tractogram,
            fiblet: Some(file),
        })
    } else {
        Ok(Opened {
            tractogram: crate::read(path)?,
            fiblet: None,
        })
    }
}

/// Whole streamlines adding up to about this many points are encoded at a time.
pub const ENCODE_CHUNK_POINTS: usize = 1 << 20;

/// Encodes like [`fiblet_codec::encode`] (the same bytes), a chunk of whole streamlines at a
/// time, calling `progress` with the number of points done after each chunk.
pub fn encode_chunked(
    points: &[[f32; 3]],
    offsets: &[u64],
    params: &EncodeParams,
    chunk_points: usize,
    progress: impl FnMut(u64),
) -> Result<Encoded, CodecError> {
    encode_chunked_with(
        points,
        offsets,
        params,
        chunk_points,
        progress,
        |enc, p, o, first| enc.encode_fibers(p, o, first),
    )
}

/// [`encode_chunked`] with each chunk encoded by `encode_fibers` (the encoder, the chunk's
/// points and offsets, its first fiber's index): the CPU's loop or a GPU's code search, which
/// write the same bytes.
pub fn encode_chunked_with<E: From<CodecError>>(
    points: &[[f32; 3]],
    offsets: &[u64],
    params: &EncodeParams,
    chunk_points: usize,
    mut progress: impl FnMut(u64),
    mut encode_fibers: impl FnMut(
        &mut Encoder,
        &[[f32; 3]],
        &[u64],
        u64,
    ) -> Result<fiblet_codec::EncodedChunk, E>,
) -> Result<Encoded, E> {
    let m = fiblet_codec::measure(points, offsets)?;
    let bx = params
        .box_transform
        .unwrap_or_else(|| BoxTransform::around(points));
    let plan = fiblet_codec::plan_stream(params, &m, bx)?;
    drop(m);
    let mut enc = Encoder::new(plan)?;
    let (mut blocks, mut fibers) = (Vec::new(), Vec::new());
    let mut report = EncodeReport::default();
    let nf = offsets.len().saturating_sub(1);
    let mut f = 0usize;
    while f < nf {
        let start = offsets[f];
        let mut g = f + 1;
        while g < nf && offsets[g + 1] - start <= chunk_points as u64 {
            g += 1;
        }
        let pts = &points[start as usize..offsets[g] as usize];
        let offs: Vec<u64> = offsets[f..=g].iter().map(|o| o - start).collect();
        let chunk = encode_fibers(&mut enc, pts, &offs, f as u64)?;
        blocks.extend_from_slice(&chunk.blocks);
        fibers.extend_from_slice(&chunk.fibers);
        report.merge(&chunk.report);
        progress(offsets[g]);
        f = g;
    }
    Ok(Encoded {
        header: enc.header().clone(),
        blocks,
        fibers,
        report,
    })
}

/// The fibers `keep` marks, with their data.
pub fn subset(t: &Tractogram, keep: &[bool]) -> Tractogram {
    let mut out = Tractogram::new();
    out.spatial = t.spatial.clone();
    out.header = t.header.clone();
    let mut point_rows: Vec<usize> = Vec::new();
    let mut fibers: Vec<usize> = Vec::new();
    for (f, w) in t.offsets.windows(2).enumerate() {
        if keep[f] {
            fibers.push(f);
            out.points
                .extend_from_slice(&t.points[w[0] as usize..w[1] as usize]);
            out.offsets.push(out.points.len() as u64);
            point_rows.extend(w[0] as usize..w[1] as usize);
        }
    }
    let pick = |d: &DataArray, rows: &[usize]| DataArray {
        name: d.name.clone(),
        columns: d.columns,
        data: rows
            .iter()
            .flat_map(|&r| d.data[r * d.columns..(r + 1) * d.columns].iter().copied())
            .collect(),
    };
    out.point_data = t.point_data.iter().map(|d| pick(d, &point_rows)).collect();
    out.streamline_data = t.streamline_data.iter().map(|d| pick(d, &fibers)).collect();
    let new_index: std::collections::HashMap<usize, u32> = fibers
        .iter()
        .enumerate()
        .map(|(i, &f)| (f, i as u32))
        .collect();
    out.groups = t
        .groups
        .iter()
        .map(|(n, ids)| {
            let kept: Vec<u32> = ids
                .iter()
                .filter_map(|i| new_index.get(&(*i as usize)).copied())
                .collect();
            (n.clone(), kept)
        })
        .filter(|(_, ids)| !ids.is_empty())
        .collect();
    out
}
