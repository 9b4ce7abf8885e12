//! fiblet-format: read and write tractograms (`.tck`, `.trk`, legacy `.vtk`, `.trx`) as one
//! [`Tractogram`] type with points in RAS+ mm.
//!
//! Whole files:
//! ```no_run
//! # fn main() -> Result<(), fiblet_format::FormatError> {
//! use std::path::Path;
//! let t = fiblet_format::read(Path::new("in.trk"))?;
//! let warnings = fiblet_format::write(Path::new("out.tck"), &t, &Default::default())?;
//! for w in warnings { eprintln!("warning: {w}"); }
//! # Ok(()) }
//! ```
//! Bounded memory: [`TractogramReader::open`] yields chunks of whole streamlines and
//! [`TractogramWriter::create`] takes them with `write_chunk`, ending with an explicit
//! `finish()` (nothing is written or renamed in `Drop`).
//!
//! The `.fiblet` container ([`fiblet_file`]) holds a fiblet-codec stream with its block array
//! laid out as the GPU reads it: [`fiblet_file::FibletWriter`] streams encoded chunks to disk,
//! [`fiblet_file::FibletFile::open`] maps a file and checks every section's checksum, and
//! [`read`] decodes one back to a [`Tractogram`] like any other format, while
//! [`TractogramReader`] decodes it chunk by chunk ([`fiblet_file::FibletChunks`], the block
//! array read in place from the map) for files larger than memory. [`fft`] reads `.fft`,
//! the file of the paper's reference implementation (read only).
//!
//! Outputs are written to a temporary file in the target folder and renamed on success.
//! Errors say whose fault they are ([`FormatError`]) and name the file and the byte offset or
//! streamline. No input makes the readers panic.
#![deny(unsafe_code)]

mod error;
pub mod fft;
pub mod fiblet_file;
mod mif;
mod mmap;
mod nifti;
pub mod open;
pub mod output;
mod source;
pub mod space;
pub mod stats;
pub mod surface;
mod tck;
mod tractogram;
mod trk;
mod trx;
mod vtk;

pub use error::{FormatError, Location, Warning};
pub use tractogram::{DataArray, SpatialHeader, Tractogram};

use std::fs::File;
use std::path::{Path, PathBuf};

/// The file formats, chosen by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Tck,
    Trk,
    Vtk,
    Trx,
    /// The fiblets compressed container; read/write live in `fiblet-codec`'s integration.
    Fiblet,
    /// The reference implementation's compressed file (read only, [`fft`]).
    Fft,
}

impl Format {
    /// The format named by a path's extension (case-insensitive); `None` if unknown.
    pub fn from_path(path: &Path) -> Option<Format> {
        let mut ext = path.extension()?.to_str()?.to_ascii_lowercase();
        if ext == "zst" {
            // only `.fiblet.zst` (a zstd archive of a .fiblet, see fiblet_file) is known
            let inner = Path::new(path.file_stem()?).extension()?.to_str()?;
            ext = inner.to_ascii_lowercase();
            if ext != "fiblet" {
                return None;
            }
        }
        match ext.as_str() {
            "tck" => Some(Format::Tck),
            "trk" => Some(Format::Trk),
            "vtk" => Some(Format::Vtk),
            "trx" => Some(Format::Trx),
            "fiblet" => Some(Format::Fiblet),
            "fft" => Some(Format::Fft),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Format::Tck => "tck",
            Format::Trk => "trk",
            Format::Vtk => "vtk",
            Format::Trx => "trx",
            Format::Fiblet => "fiblet",
            Format::Fft => "fft",
        }
    }

    /// Whether the format stores the reference grid (needed to write it).
    pub fn needs_spatial_header(self) -> bool {
        matches!(self, Format::Trk | Format::Trx)
    }
}

/// Choices for writers.
#[derive(Debug, Clone, Default)]
pub struct WriteOptions {
    /// The spatial header to write into formats that need one (`.trk`, `.trx`) when the
    /// tractogram has none, e.g. from `--reference`. A tractogram's own header wins.
    pub reference: Option<SpatialHeader>,
    /// Write legacy VTK as ASCII instead of BINARY.
    pub vtk_ascii: bool,
}

/// Everything about a tractogram except its streamlines: what a streaming reader knows
/// before the first chunk and what a streaming writer needs up front.
#[derive(Debug, Clone, PartialEq)]
pub struct Meta {
    pub format: Format,
    pub spatial: Option<SpatialHeader>,
    pub header: Vec<(String, String)>,
    /// (name, columns) of per-point data, in the order chunks carry them.
    pub point_data: Vec<(String, usize)>,
    /// (name, columns) of per-streamline data.
    pub streamline_data: Vec<(String, usize)>,
}

impl Meta {
    pub fn of(format: Format, t: &Tractogram) -> Meta {
        Meta {
            format,
            spatial: t.spatial.clone(),
            header: t.header.clone(),
            point_data: t
                .point_data
                .iter()
                .map(|a| (a.name.clone(), a.columns))
                .collect(),
            streamline_data: t
                .streamline_data
                .iter()
                .map(|a| (a.name.clone(), a.columns))
                .collect(),
        }
    }

    fn empty_chunk(&self) -> Tractogram {
        let mut t = Tractogram::new();
        t.point_data = self
            .point_data
            .iter()
            .map(|(n, c)| DataArray {
                name: n.clone(),
                columns: *c,
                data: Vec::new(),
            })
            .collect();
        t.streamline_data = self
            .streamline_data
            .iter()
            .map(|(n, c)| DataArray {
                name: n.clone(),
                columns: *c,
                data: Vec::new(),
            })
            .collect();
        t
    }
}

fn format_of(path: &Path) -> Result<Format, FormatError> {
    Format::from_path(path).ok_or_else(|| {
        FormatError::parameter(
            path,
            "unknown extension; expected .tck, .trk, .vtk, .trx, .fiblet or .fft",
        )
    })
}

/// Reads a whole tractogram; warnings about tolerated oddities are dropped.
pub fn read(path: &Path) -> Result<Tractogram, FormatError> {
    read_with_warnings(path).map(|(t, _)| t)
}

/// Reads a whole tractogram and returns what the reader tolerated.
pub fn read_with_warnings(path: &Path) -> Result<(Tractogram, Vec<Warning>), FormatError> {
    let format = format_of(path)?;
    match format {
        Format::Tck | Format::Trk => collect(TractogramReader::open_with(path, format, false)?),
        Format::Vtk => vtk::read(path),
        Format::Trx => trx::read(path),
        Format::Fiblet => Ok((
            fiblet_file::FibletFile::open(path)?.to_tractogram()?,
            Vec::new(),
        )),
        Format::Fft => fft::read(path),
    }
}

/// Parses a tractogram held in memory; `name` is used in messages only. The same parsers
/// as [`read`], for data that is not a file (and for fuzzing).
pub fn read_bytes(
    bytes: Vec<u8>,
    format: Format,
    name: &Path,
) -> Result<(Tractogram, Vec<Warning>), FormatError> {
    let mut warnings = Vec::new();
    let (meta, inner) = match format {
        Format::Tck => {
            let (r, m) =
                tck::TckReader::from_parts(name, mmap::Mapped::Owned(bytes), None, &mut warnings)?;
            (m, ReaderImpl::Tck(r))
        }
        Format::Trk => {
            let src = source::Source::from_map(mmap::Mapped::Owned(bytes), 0);
            let (r, m) = trk::TrkReader::from_source(name, src, usize::MAX, &mut warnings)?;
            (m, ReaderImpl::Trk(r))
        }
        Format::Vtk => return vtk::parse(&bytes, name),
        Format::Trx => return trx::read_bytes(&bytes, name),
        Format::Fiblet => {
            let f = fiblet_file::FibletFile::from_bytes(bytes, name)?;
            return Ok((f.to_tractogram()?, Vec::new()));
        }
        Format::Fft => return fft::read_bytes(bytes, name),
    };
    collect(TractogramReader {
        meta,
        inner,
        warnings,
    })
}

fn collect(mut r: TractogramReader) -> Result<(Tractogram, Vec<Warning>), FormatError> {
    let mut t = r.meta.empty_chunk();
    while let Some(c) = r.next_chunk()? {
        if t.points.is_empty() && t.n_streamlines() == 0 {
            t.points = c.points;
            t.offsets = c.offsets;
            t.point_data = c.point_data;
            t.streamline_data = c.streamline_data;
        } else {
            t.append(&c);
        }
    }
    t.spatial = r.meta.spatial.clone();
    t.header = r.meta.header.clone();
    Ok((t, r.warnings))
}

fn fiblet_unsupported(path: &Path) -> FormatError {
    FormatError::parameter(
        path,
        "writing .fiblet needs codec parameters: encode with fiblet_codec::encode (or its \
         streaming Encoder) and write with fiblet_file::write_fiblet / FibletWriter",
    )
}

fn fft_unsupported(path: &Path) -> FormatError {
    FormatError::parameter(
        path,
        ".fft (the reference implementation's file) is read, not written",
    )
}

/// Writes a whole tractogram; the format comes from the extension. Returns warnings that
/// name everything the target format cannot hold.
pub fn write(
    path: &Path,
    t: &Tractogram,
    opts: &WriteOptions,
) -> Result<Vec<Warning>, FormatError> {
    t.check()
        .map_err(|e| FormatError::parameter(path, format!("invalid tractogram: {e}")))?;
    let format = format_of(path)?;
    match format {
        Format::Tck | Format::Trk => {
            let mut w = TractogramWriter::create(path, &Meta::of(format, t), opts)?;
            w.write_chunk(t)?;
            if !t.group_data.is_empty() {
                w.warnings
                    .push(group_data_dropped(path, format.name(), &t.group_data));
            }
            if !t.groups.is_empty() {
                w.warnings.push(Warning::new(
                    path,
                    format!(
                        "{} cannot hold streamline groups; dropped: {}",
                        format.name(),
                        names(t.groups.iter().map(|g| &g.0))
                    ),
                ));
            }
            w.finish()
        }
        Format::Vtk => vtk::write(path, t, opts),
        Format::Trx => trx::write(path, t, opts),
        Format::Fiblet => Err(fiblet_unsupported(path)),
        Format::Fft => Err(fft_unsupported(path)),
    }
}

/// The warning of a format that cannot hold TRX per-group data.
pub(crate) fn group_data_dropped(path: &Path, fmt: &str, data: &[(String, DataArray)]) -> Warning {
    let what: Vec<String> = data
        .iter()
        .map(|(g, a)| format!("{g}/{}", a.name))
        .collect();
    Warning::new(
        path,
        format!(
            "{fmt} cannot hold per-group data; dropped: {}",
            names(what.iter())
        ),
    )
}

pub(crate) fn names<'a>(it: impl Iterator<Item = &'a String>) -> String {
    it.map(|s| format!("`{s}`")).collect::<Vec<_>>().join(", ")
}

/// The extensions [`read_reference`] accepts, as messages list them.
pub const REFERENCE_EXTENSIONS: &str =
    ".nii, .nii.gz (NIfTI-1), .mif, .mif.gz (MRtrix), .trk, .trx or a .fiblet that has one";

/// Reads the spatial header of a reference: a NIfTI-1 image (`.nii`, `.nii.gz`), an MRtrix
/// image (`.mif`, `.mif.gz`) or any tractogram that has one (`.trk`, `.trx`, `.fiblet`).
pub fn read_reference(path: &Path) -> Result<SpatialHeader, FormatError> {
    let lower = path.to_string_lossy().to_ascii_lowercase();
    if lower.ends_with(".nii") || lower.ends_with(".nii.gz") {
        return nifti::read_spatial(path);
    }
    if lower.ends_with(".mif") || lower.ends_with(".mif.gz") {
        return mif::read_spatial(path);
    }
    if Format::from_path(path).is_none() {
        return Err(FormatError::parameter(
            path,
            format!("not a reference this build reads; expected {REFERENCE_EXTENSIONS}"),
        ));
    }
    let r = TractogramReader::open(path)?;
    r.meta.spatial.clone().ok_or_else(|| {
        FormatError::parameter(
            path,
            format!(
                "this file has no spatial header (voxel-to-RAS affine, dimensions); use as \
                 reference {REFERENCE_EXTENSIONS}"
            ),
        )
    })
}

/// Output goes to a temporary file next to the target, renamed by `persist`.
pub(crate) fn temp_for(path: &Path) -> Result<output::OutputFile, FormatError> {
    output::OutputFile::create(path)
}

pub(crate) fn persist(tmp: output::OutputFile, _path: &Path) -> Result<(), FormatError> {
    tmp.commit()
}

/// Streamlines in chunks, for bounded-memory work on files larger than RAM.
pub struct TractogramReader {
    meta: Meta,
    inner: ReaderImpl,
    warnings: Vec<Warning>,
}

enum ReaderImpl {
    Tck(tck::TckReader),
    Trk(trk::TrkReader),
    Fiblet {
        chunks: fiblet_file::FibletChunks,
        len: u64,
    },
    Whole {
        t: Tractogram,
        next: usize,
        len: u64,
    },
}

/// A streaming chunk holds whole streamlines adding up to about this many points.
pub const CHUNK_POINTS: usize = 1 << 20;

impl TractogramReader {
    /// Opens a file for chunked reading. `.tck` and `.trk` are read incrementally from the
    /// file in bounded memory, `.fiblet` is mapped and decoded chunk by chunk (its fiber table
    /// in memory); `.vtk`, `.trx` and `.fft` are read whole and then handed out in chunks.
    pub fn open(path: &Path) -> Result<TractogramReader, FormatError> {
        let format = format_of(path)?;
        Self::open_with(path, format, true)
    }

    fn open_with(
        path: &Path,
        format: Format,
        streaming: bool,
    ) -> Result<TractogramReader, FormatError> {
        let mut warnings = Vec::new();
        let (meta, inner) = match format {
            Format::Tck => {
                let (r, m) = tck::TckReader::open(path, streaming, &mut warnings)?;
                (m, ReaderImpl::Tck(r))
            }
            Format::Trk => {
                let (r, m) = trk::TrkReader::open(path, streaming, &mut warnings)?;
                (m, ReaderImpl::Trk(r))
            }
            Format::Fiblet if streaming => {
                let file = fiblet_file::FibletFile::open(path)?;
                let (point_data, streamline_data) = file.data_array_columns();
                let meta = Meta {
                    format,
                    spatial: file.meta.spatial.as_ref().map(SpatialHeader::from),
                    header: file.meta.header.clone(),
                    point_data,
                    streamline_data,
                };
                let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
                let chunks = fiblet_file::FibletChunks::new(file, CHUNK_POINTS)?;
                (meta, ReaderImpl::Fiblet { chunks, len })
            }
            Format::Vtk | Format::Trx | Format::Fiblet | Format::Fft => {
                let (t, w) = read_with_warnings(path)?;
                warnings.extend(w);
                let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
                let meta = Meta::of(format, &t);
                (meta, ReaderImpl::Whole { t, next: 0, len })
            }
        };
        Ok(TractogramReader {
            meta,
            inner,
            warnings,
        })
    }

    pub fn meta(&self) -> &Meta {
        &self.meta
    }

    /// Warnings so far (complete once `next_chunk` has returned `None`).
    pub fn warnings(&self) -> &[Warning] {
        &self.warnings
    }

    /// The `.fiblet` (or `.fiblet.zst`) being decoded, for what only it holds: the codec
    /// header, the encoder's report, the container's size.
    pub fn fiblet_file(&self) -> Option<&fiblet_file::FibletFile> {
        match &self.inner {
            ReaderImpl::Fiblet { chunks, .. } => Some(chunks.file()),
            _ => None,
        }
    }

    /// Per-group data (TRX only) as read.
    pub fn group_data(&self) -> &[(String, DataArray)] {
        match &self.inner {
            ReaderImpl::Whole { t, .. } => &t.group_data,
            _ => &[],
        }
    }

    /// Groups (TRX only) as read; formats that stream have none.
    pub fn groups(&self) -> &[(String, Vec<u32>)] {
        match &self.inner {
            ReaderImpl::Whole { t, .. } => &t.groups,
            ReaderImpl::Fiblet { chunks, .. } => &chunks.file().meta.groups,
            _ => &[],
        }
    }

    /// (bytes consumed, total bytes), for progress display.
    pub fn progress(&self) -> (u64, u64) {
        match &self.inner {
            ReaderImpl::Tck(r) => r.progress(),
            ReaderImpl::Trk(r) => r.progress(),
            ReaderImpl::Fiblet { chunks, len } => {
                let (done, n) = chunks.progress();
                (*len * done / n.max(1), *len)
            }
            ReaderImpl::Whole { t, next, len } => {
                let n = t.n_streamlines().max(1) as u64;
                (*len * (*next as u64) / n, *len)
            }
        }
    }

    /// The next chunk of whole streamlines (offsets start at 0, data arrays as in `meta`),
    /// or `None` at the end.
    pub fn next_chunk(&mut self) -> Result<Option<Tractogram>, FormatError> {
        match &mut self.inner {
            ReaderImpl::Tck(r) => r.next_chunk(&mut self.warnings),
            ReaderImpl::Trk(r) => r.next_chunk(&mut self.warnings),
            ReaderImpl::Fiblet { chunks, .. } => chunks.next_chunk(),
            ReaderImpl::Whole { t, next, .. } => {
                let n = t.n_streamlines();
                if *next >= n {
                    return Ok(None);
                }
                let a = *next;
                let mut b = a;
                while b < n && (t.offsets[b] - t.offsets[a]) < CHUNK_POINTS as u64 {
                    b += 1;
                }
                *next = b;
                Ok(Some(t.slice_streamlines(a, b)))
            }
        }
    }
}

/// Writes chunks of streamlines; call [`TractogramWriter::finish`] to complete the file.
/// Dropping it without `finish` deletes the temporary file and leaves any existing target
/// untouched.
pub struct TractogramWriter {
    inner: WriterImpl,
    path: PathBuf,
    warnings: Vec<Warning>,
}

// One writer per output file: the size difference between variants costs nothing.
#[allow(clippy::large_enum_variant)]
enum WriterImpl {
    Tck(tck::TckWriter),
    Trk(trk::TrkWriter),
    Vtk(vtk::VtkWriter),
    /// TRX keeps each array in its own zip member, so everything is collected first.
    Whole {
        format: Format,
        t: Tractogram,
        opts: WriteOptions,
    },
}

impl TractogramWriter {
    pub fn create(
        path: &Path,
        meta: &Meta,
        opts: &WriteOptions,
    ) -> Result<TractogramWriter, FormatError> {
        // `-`: a .tck on standard output (the one format written front to back but its count)
        let format = if output::is_stdout(path) {
            Format::Tck
        } else {
            format_of(path)?
        };
        let mut warnings = Vec::new();
        let inner = match format {
            Format::Tck => WriterImpl::Tck(tck::TckWriter::create(path, meta, &mut warnings)?),
            Format::Trk => {
                WriterImpl::Trk(trk::TrkWriter::create(path, meta, opts, &mut warnings)?)
            }
            Format::Vtk => {
                WriterImpl::Vtk(vtk::VtkWriter::create(path, meta, opts, &mut warnings)?)
            }
            Format::Trx => {
                if meta.spatial.is_none() && opts.reference.is_none() {
                    return Err(trx::needs_reference(path));
                }
                let mut t = meta.empty_chunk();
                t.spatial = meta.spatial.clone();
                t.header = meta.header.clone();
                WriterImpl::Whole {
                    format,
                    t,
                    opts: opts.clone(),
                }
            }
            Format::Fiblet => return Err(fiblet_unsupported(path)),
            Format::Fft => return Err(fft_unsupported(path)),
        };
        Ok(TractogramWriter {
            inner,
            path: path.to_path_buf(),
            warnings,
        })
    }

    /// Appends whole streamlines. The chunk's data arrays must match the `Meta` given to
    /// `create` (same order, same columns).
    pub fn write_chunk(&mut self, chunk: &Tractogram) -> Result<(), FormatError> {
        chunk
            .check()
            .map_err(|e| FormatError::parameter(&self.path, format!("invalid chunk: {e}")))?;
        match &mut self.inner {
            WriterImpl::Tck(w) => w.write_chunk(chunk),
            WriterImpl::Trk(w) => w.write_chunk(chunk),
            WriterImpl::Vtk(w) => w.write_chunk(chunk),
            WriterImpl::Whole { t, .. } => {
                let same = |a: &[DataArray], b: &[DataArray]| {
                    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.columns == y.columns)
                };
                if !same(&t.point_data, &chunk.point_data)
                    || !same(&t.streamline_data, &chunk.streamline_data)
                {
                    return Err(FormatError::parameter(
                        &self.path,
                        "chunk data arrays differ from the writer's layout",
                    ));
                }
                t.append(chunk);
                Ok(())
            }
        }
    }

    /// Adds streamline groups (only `.trx` keeps them; other formats warn).
    pub fn set_groups(&mut self, groups: &[(String, Vec<u32>)]) {
        if groups.is_empty() {
            return;
        }
        match &mut self.inner {
            WriterImpl::Whole {
                format: Format::Trx,
                t,
                ..
            } => t.groups = groups.to_vec(),
            _ => {
                let fmt = Format::from_path(&self.path)
                    .map(|f| f.name())
                    .unwrap_or("?");
                self.warnings.push(Warning::new(
                    &self.path,
                    format!(
                        "{fmt} cannot hold streamline groups; dropped: {}",
                        names(groups.iter().map(|g| &g.0))
                    ),
                ))
            }
        }
    }

    /// Adds per-group data (only `.trx` keeps it; other formats warn).
    pub fn set_group_data(&mut self, data: &[(String, DataArray)]) {
        if data.is_empty() {
            return;
        }
        match &mut self.inner {
            WriterImpl::Whole {
                format: Format::Trx,
                t,
                ..
            } => t.group_data = data.to_vec(),
            _ => {
                let fmt = Format::from_path(&self.path)
                    .map(|f| f.name())
                    .unwrap_or("?");
                self.warnings
                    .push(group_data_dropped(&self.path, fmt, data));
            }
        }
    }

    /// Completes the file (patches counts, flushes, renames the temporary file onto the
    /// target) and returns the warnings.
    pub fn finish(self) -> Result<Vec<Warning>, FormatError> {
        let mut warnings = self.warnings;
        match self.inner {
            WriterImpl::Tck(w) => w.finish()?,
            WriterImpl::Trk(w) => w.finish()?,
            WriterImpl::Vtk(w) => w.finish()?,
            WriterImpl::Whole { t, opts, .. } => {
                warnings.extend(trx::write(&self.path, &t, &opts)?)
            }
        }
        Ok(warnings)
    }
}

/// Writes `bytes` at `pos` of a temp file (count fields patched after streaming).
pub(crate) fn patch_at(
    tmp: &mut output::OutputFile,
    pos: u64,
    bytes: &[u8],
    _path: &Path,
) -> Result<(), FormatError> {
    tmp.patch_at(pos, bytes)
}

pub(crate) fn open_input(path: &Path) -> Result<File, FormatError> {
    File::open(path).map_err(|e| FormatError::io(path, e))
}
