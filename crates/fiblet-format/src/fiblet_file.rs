//! The `.fiblet` container: a fiblet-codec stream laid out exactly as the GPU reads it.
//!
//! Layout (container version 1, all integers little-endian):
//!
//! | offset | size | what |
//! |---|---|---|
//! | 0 | 8 | magic `FIBLETS\0` |
//! | 8 | 4 | container version (1) |
//! | 12 | 4 | flags (0) |
//! | 16 | 8 | footer offset |
//! | 24 | 8 | footer length |
//! | 32 | 4 | CRC-32 of the footer |
//! | 36 | 12 | zero |
//! | 48 | … | sections, each starting on a 16-byte boundary |
//! | footer offset | footer length | JSON footer |
//!
//! Sections: `stream_header` (the codec's [`StreamHeader::to_bytes`]), `blocks` (the block array,
//! u32 words as the GPU reads them), `fibers` (the per-fiber table, 16 bytes an entry), then one
//! section per per-point array (`point:NAME`, f32 row-major, points × columns, in decoded point
//! order) and per-streamline array (`streamline:NAME`). The footer lists every section with its
//! offset, length and CRC-32, plus the source's spatial header, text keys, groups and the
//! encoder's error report. The footer sits at the end so that the blocks stream straight to disk
//! while they are encoded; only the fiber table is held in memory until `finish`.
//!
//! A `.fiblet.zst` is this file compressed at rest as one zstd stream (with its checksum): an
//! archive 0.47–0.91 of the size on real tractograms. [`FibletFile::open`] recognises it by its
//! magic and unpacks it to a temporary file before mapping it; [`FibletWriter`] writes one when
//! the path ends in `.zst`. The GPU reads the plain file.
//!
//! Reading back: [`FibletFile::to_tractogram`] decodes everything; [`FibletChunks`] decodes
//! chunks of whole fibers from the mapped block array, for files larger than memory.

use std::borrow::Cow;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use fiblet_codec::{EncodeReport, EncodedChunk, FiberEntry, StreamHeader, FIBER_ENTRY_BYTES};
use serde::{Deserialize, Serialize};

use crate::error::{FormatError, Location};
use crate::mmap::{map_file, Mapped};
use crate::output::OutputFile;
use crate::tractogram::{DataArray, SpatialHeader, Tractogram};

const MAGIC: [u8; 8] = *b"FIBLETS\0";
/// Version of the container layout (the bitstream inside has its own version).
pub const CONTAINER_VERSION: u32 = 1;
const FIXED_HEADER_BYTES: u64 = 48;
const ALIGN: u64 = 16;
/// The footer is JSON describing sections; anything this large is not one of ours.
const MAX_FOOTER_BYTES: u64 = 256 << 20;

/// The first bytes of a zstd frame (0xFD2FB528, little-endian): a `.fiblet.zst` archive.
const ZSTD_MAGIC: [u8; 4] = [0x28, 0xB5, 0x2F, 0xFD];

/// zstd level of `.fiblet.zst` archives unless set ([`FibletWriter::set_archive_level`]): on
/// the peer files it keeps all but 0.3–2 % of level 19's gain at about 20× its speed.
pub const ARCHIVE_LEVEL: i32 = 9;

/// Whether `path` names an archive (`.zst`): [`FibletWriter`] then compresses the container
/// with zstd at rest; [`FibletFile::open`] reads either.
pub fn is_archive_path(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("zst"))
}

/// Checks that `level` can be the zstd level of an output at `path`: an archive (`.zst`), and
/// a level zstd has (1–22).
pub fn check_archive_level(path: &Path, level: i32) -> Result<(), FormatError> {
    if !is_archive_path(path) {
        return Err(FormatError::parameter(
            path,
            "a zstd level applies to an archive: name the output .fiblet.zst",
        ));
    }
    if !(1..=22).contains(&level) {
        return Err(FormatError::parameter(
            path,
            format!("zstd level {level}: use 1 to 22"),
        ));
    }
    Ok(())
}

/// Counts the bytes read, to say where a damaged archive stops making sense.
struct Counting<R> {
    inner: R,
    read: u64,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read += n as u64;
        Ok(n)
    }
}

/// An archive may unpack to at most this many times its size (real `.fiblet` files: 1.1–2.2×;
/// a file of identical fibers perhaps 20×), and to at least [`MIN_UNPACK_LIMIT`]: more is not
/// one of ours, and would fill the temporary folder.
const MAX_UNPACK_RATIO: u64 = 256;
const MIN_UNPACK_LIMIT: u64 = 256 << 20;

/// Where an archive unpacks: keeps the first write error (a full disk is not a damaged
/// archive) and refuses to grow past `limit`.
struct Unpacked<W> {
    inner: W,
    error: Option<std::io::Error>,
    written: u64,
    limit: u64,
    over: bool,
}

impl<W: Write> Write for Unpacked<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.written + buf.len() as u64 > self.limit {
            self.over = true;
            return Err(std::io::Error::other("unpacked size limit"));
        }
        let n = self.inner.write(buf).inspect_err(|e| {
            self.error
                .get_or_insert_with(|| std::io::Error::new(e.kind(), e.to_string()));
        })?;
        self.written += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Unpacks the zstd archive `file` (of `path`) into an unnamed temporary file.
fn unpack_archive(path: &Path, file: File) -> Result<File, FormatError> {
    let tmp = std::env::temp_dir();
    let packed_len = file.metadata().map_err(|e| FormatError::io(path, e))?.len();
    let plain = tempfile::tempfile().map_err(|e| FormatError::io(&tmp, e))?;
    let src = BufReader::with_capacity(1 << 20, file);
    let out = unpack(
        path,
        src,
        packed_len,
        BufWriter::with_capacity(1 << 20, plain),
    )?;
    let mut plain = out
        .into_inner()
        .map_err(|e| FormatError::io(&tmp, e.into_error()))?;
    plain
        .seek(SeekFrom::Start(0))
        .map_err(|e| FormatError::io(&tmp, e))?;
    Ok(plain)
}

/// Unpacks the zstd stream `src` (`packed_len` bytes, of `path`) into `out`, refusing to grow
/// past [`MAX_UNPACK_RATIO`] times its size; errors name the byte of `src` reached.
fn unpack<R: Read, W: Write>(
    path: &Path,
    src: R,
    packed_len: u64,
    out: W,
) -> Result<W, FormatError> {
    let mut src = Counting {
        inner: src,
        read: 0,
    };
    let mut dst = Unpacked {
        inner: out,
        error: None,
        written: 0,
        limit: packed_len
            .saturating_mul(MAX_UNPACK_RATIO)
            .max(MIN_UNPACK_LIMIT),
        over: false,
    };
    let unpacked = zstd::stream::copy_decode(&mut src, &mut dst).and_then(|_| dst.flush());
    if let Some(e) = dst.error.take() {
        return Err(FormatError::io(&std::env::temp_dir(), e));
    }
    if dst.over {
        return Err(FormatError::format(
            path,
            Location::Byte(src.read),
            format!(
                "the archive unpacks to more than {} bytes ({MAX_UNPACK_RATIO}× its size): not \
                 a .fiblet archive",
                dst.limit
            ),
        ));
    }
    if let Err(e) = unpacked {
        return Err(FormatError::format(
            path,
            Location::Byte(src.read),
            format!("zstd archive damaged or truncated: {e}"),
        ));
    }
    Ok(dst.inner)
}

/// One region of the file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Section {
    pub name: String,
    pub offset: u64,
    pub len: u64,
    pub crc32: u32,
    /// Columns per row for data arrays (0 for the codec's sections).
    #[serde(default)]
    pub columns: usize,
}

/// What a `.fiblet` file carries besides the codec stream.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FibletMeta {
    /// The source file's format name (`tck`, `trk`, …) or `synth`.
    pub source_format: String,
    pub spatial: Option<SpatialHeaderJson>,
    /// The source's free-text header keys, in order (repeats kept).
    pub header: Vec<(String, String)>,
    pub groups: Vec<(String, Vec<u32>)>,
}

/// [`SpatialHeader`] as stored in the footer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpatialHeaderJson {
    pub vox_to_ras: [[f64; 4]; 4],
    pub dimensions: [u32; 3],
    pub voxel_sizes: [f32; 3],
    pub voxel_order: String,
}

impl From<&SpatialHeader> for SpatialHeaderJson {
    fn from(s: &SpatialHeader) -> Self {
        SpatialHeaderJson {
            vox_to_ras: s.vox_to_ras,
            dimensions: s.dimensions,
            voxel_sizes: s.voxel_sizes,
            voxel_order: s.voxel_order.clone(),
        }
    }
}

impl From<&SpatialHeaderJson> for SpatialHeader {
    fn from(s: &SpatialHeaderJson) -> Self {
        SpatialHeader {
            vox_to_ras: s.vox_to_ras,
            dimensions: s.dimensions,
            voxel_sizes: s.voxel_sizes,
            voxel_order: s.voxel_order.clone(),
        }
    }
}

/// The encoder's report, summarised for the footer.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReportSummary {
    pub fibers: u64,
    pub points: u64,
    pub bytes: u64,
    pub mean_error_um: f64,
    pub p99_error_um: f64,
    pub max_error_um: f64,
    pub worst_fiber: u64,
    pub clamped_codes: u64,
    pub flagged_fibers: u64,
}

impl From<&EncodeReport> for ReportSummary {
    fn from(r: &EncodeReport) -> Self {
        ReportSummary {
            fibers: r.fibers,
            points: r.points,
            bytes: r.bytes,
            mean_error_um: r.mean_error_um(),
            p99_error_um: r.p99_error_um(),
            max_error_um: r.max_error_um,
            worst_fiber: r.worst_fiber,
            clamped_codes: r.clamped_codes,
            flagged_fibers: r.flagged_count,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct Footer {
    sections: Vec<Section>,
    meta: FibletMeta,
    report: ReportSummary,
}

/// Streams a `.fiblet` file: blocks go to disk as chunks arrive, the fiber table and the data
/// arrays are kept until [`FibletWriter::finish`]. Dropping the writer without `finish` removes
/// the temporary file and leaves any existing target untouched.
pub struct FibletWriter {
    path: PathBuf,
    tmp: OutputFile,
    out: Option<BufWriter<File>>,
    blocks_offset: u64,
    blocks_len: u64,
    blocks_crc: crc32fast::Hasher,
    fibers: Vec<FiberEntry>,
    point_data: Vec<DataArray>,
    streamline_data: Vec<DataArray>,
    meta: FibletMeta,
    /// zstd level when `path` is an archive (`.zst`).
    archive_level: Option<i32>,
}

impl FibletWriter {
    /// Starts `path` (a temporary file beside it until `finish`). `point_data` and
    /// `streamline_data` give the names and columns of the arrays every chunk will carry.
    pub fn create(
        path: &Path,
        meta: FibletMeta,
        point_data: &[(String, usize)],
        streamline_data: &[(String, usize)],
    ) -> Result<FibletWriter, FormatError> {
        let tmp = OutputFile::create(path)?;
        let file = tmp.reopen()?;
        let mut out = BufWriter::with_capacity(1 << 20, file);
        out.write_all(&[0u8; FIXED_HEADER_BYTES as usize])
            .map_err(|e| FormatError::io(path, e))?;
        let empty = |v: &[(String, usize)]| {
            v.iter()
                .map(|(name, columns)| DataArray {
                    name: name.clone(),
                    columns: *columns,
                    data: Vec::new(),
                })
                .collect()
        };
        Ok(FibletWriter {
            path: path.to_path_buf(),
            tmp,
            out: Some(out),
            blocks_offset: FIXED_HEADER_BYTES,
            blocks_len: 0,
            blocks_crc: crc32fast::Hasher::new(),
            fibers: Vec::new(),
            point_data: empty(point_data),
            streamline_data: empty(streamline_data),
            meta,
            archive_level: is_archive_path(path).then_some(ARCHIVE_LEVEL),
        })
    }

    /// The zstd level (1–22) of an archive output (a `.zst` path; [`ARCHIVE_LEVEL`] unless
    /// set). Higher levels compress a little more, much more slowly.
    pub fn set_archive_level(&mut self, level: i32) -> Result<(), FormatError> {
        check_archive_level(&self.path, level)?;
        self.archive_level = Some(level);
        Ok(())
    }

    /// Appends an encoded chunk (chunks must come in fiber order) and its data arrays, which
    /// must match the layout given to `create`.
    pub fn write_chunk(
        &mut self,
        chunk: &EncodedChunk,
        point_data: &[DataArray],
        streamline_data: &[DataArray],
    ) -> Result<(), FormatError> {
        if chunk.first_fiber != self.fibers.len() as u64 {
            return Err(FormatError::parameter(
                &self.path,
                format!(
                    "chunk starts at fiber {} but {} fibers were written: write chunks in order",
                    chunk.first_fiber,
                    self.fibers.len()
                ),
            ));
        }
        append_arrays(&self.path, &mut self.point_data, point_data)?;
        append_arrays(&self.path, &mut self.streamline_data, streamline_data)?;
        let out = self
            .out
            .as_mut()
            .ok_or_else(|| FormatError::parameter(&self.path, "writer already finished"))?;
        let mut buf = Vec::with_capacity(chunk.blocks.len() * 4);
        for w in &chunk.blocks {
            buf.extend_from_slice(&w.to_le_bytes());
        }
        self.blocks_crc.update(&buf);
        out.write_all(&buf)
            .map_err(|e| FormatError::io(&self.path, e))?;
        self.blocks_len += buf.len() as u64;
        self.fibers.extend_from_slice(&chunk.fibers);
        Ok(())
    }

    /// Writes the remaining sections and the footer, then renames the file onto its target.
    pub fn finish(
        mut self,
        stream_header: &StreamHeader,
        report: &EncodeReport,
    ) -> Result<(), FormatError> {
        let path = self.path.clone();
        let io = |e| FormatError::io(&path, e);
        if stream_header.fiber_count != self.fibers.len() as u64
            || stream_header.block_count * stream_header.block_bytes() as u64 != self.blocks_len
        {
            return Err(FormatError::parameter(
                &path,
                format!(
                    "stream header claims {} fibers / {} blocks but {} fibers / {} bytes of blocks \
                     were written",
                    stream_header.fiber_count,
                    stream_header.block_count,
                    self.fibers.len(),
                    self.blocks_len
                ),
            ));
        }
        let mut out = self
            .out
            .take()
            .ok_or_else(|| FormatError::parameter(&path, "writer already finished"))?;
        let mut sections = vec![Section {
            name: "blocks".into(),
            offset: self.blocks_offset,
            len: self.blocks_len,
            crc32: self.blocks_crc.clone().finalize(),
            columns: 0,
        }];
        let mut pos = self.blocks_offset + self.blocks_len;
        let mut put = |out: &mut BufWriter<File>,
                       name: String,
                       columns: usize,
                       bytes: &[u8],
                       pos: &mut u64|
         -> Result<(), FormatError> {
            let pad = (ALIGN - *pos % ALIGN) % ALIGN;
            out.write_all(&vec![0u8; pad as usize]).map_err(io)?;
            *pos += pad;
            out.write_all(bytes).map_err(io)?;
            sections.push(Section {
                name,
                offset: *pos,
                len: bytes.len() as u64,
                crc32: crc32fast::hash(bytes),
                columns,
            });
            *pos += bytes.len() as u64;
            Ok(())
        };
        put(
            &mut out,
            "stream_header".into(),
            0,
            &stream_header.to_bytes(),
            &mut pos,
        )?;
        let mut fib = Vec::with_capacity(self.fibers.len() * FIBER_ENTRY_BYTES);
        for f in &self.fibers {
            fib.extend_from_slice(&f.to_bytes());
        }
        put(&mut out, "fibers".into(), 0, &fib, &mut pos)?;
        drop(fib);
        for (prefix, arrays) in [
            ("point:", &self.point_data),
            ("streamline:", &self.streamline_data),
        ] {
            for a in arrays {
                put(
                    &mut out,
                    format!("{prefix}{}", a.name),
                    a.columns,
                    &f32_bytes(&a.data),
                    &mut pos,
                )?;
            }
        }
        let footer = Footer {
            sections,
            meta: self.meta.clone(),
            report: ReportSummary::from(report),
        };
        let json = serde_json::to_vec(&footer).map_err(|e| {
            FormatError::parameter(&path, format!("cannot serialise the footer: {e}"))
        })?;
        out.write_all(&json).map_err(io)?;
        let mut file = out.into_inner().map_err(|e| io(e.into_error()))?;
        let mut fixed = Vec::with_capacity(FIXED_HEADER_BYTES as usize);
        fixed.extend_from_slice(&MAGIC);
        fixed.extend_from_slice(&CONTAINER_VERSION.to_le_bytes());
        fixed.extend_from_slice(&0u32.to_le_bytes());
        fixed.extend_from_slice(&pos.to_le_bytes());
        fixed.extend_from_slice(&(json.len() as u64).to_le_bytes());
        fixed.extend_from_slice(&crc32fast::hash(&json).to_le_bytes());
        fixed.resize(FIXED_HEADER_BYTES as usize, 0);
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        file.write_all(&fixed).map_err(io)?;
        file.sync_all().map_err(io)?;
        drop(file);
        if let Some(level) = self.archive_level {
            let plain = self.tmp.reopen()?;
            // the plain container is removed once packed
            return pack_archive(&path, plain, level);
        }
        self.tmp.commit()
    }
}

/// Compresses a finished container read from `plain` into a temporary file beside `path`, then
/// renames that onto `path`. zstd runs on every core, in its multi-threaded mode even on one,
/// whose output does not depend on the worker count.
fn pack_archive(path: &Path, plain: impl Read, level: i32) -> Result<(), FormatError> {
    let io = |e| FormatError::io(path, e);
    let packed = OutputFile::create(path)?;
    let mut src = BufReader::with_capacity(1 << 20, plain);
    let out = BufWriter::with_capacity(1 << 20, packed.reopen()?);
    let mut enc = zstd::stream::write::Encoder::new(out, level).map_err(io)?;
    enc.include_checksum(true).map_err(io)?;
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    enc.multithread(workers as u32).map_err(io)?;
    std::io::copy(&mut src, &mut enc).map_err(io)?;
    let out = enc.finish().map_err(io)?;
    let file = out.into_inner().map_err(|e| io(e.into_error()))?;
    file.sync_all().map_err(io)?;
    drop(file);
    packed.commit()
}

fn append_arrays(
    path: &Path,
    into: &mut [DataArray],
    from: &[DataArray],
) -> Result<(), FormatError> {
    if into.len() != from.len() || into.iter().zip(from).any(|(a, b)| a.columns != b.columns) {
        return Err(FormatError::parameter(
            path,
            "chunk data arrays differ from the layout given to FibletWriter::create",
        ));
    }
    for (a, b) in into.iter_mut().zip(from) {
        a.data.extend_from_slice(&b.data);
    }
    Ok(())
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    let mut b = Vec::with_capacity(v.len() * 4);
    for x in v {
        b.extend_from_slice(&x.to_le_bytes());
    }
    b
}

/// Writes a whole encoded tractogram (see [`FibletWriter`] for streaming).
pub fn write_fiblet(
    path: &Path,
    encoded: &fiblet_codec::Encoded,
    meta: FibletMeta,
    point_data: &[DataArray],
    streamline_data: &[DataArray],
) -> Result<(), FormatError> {
    write_fiblet_at_level(path, encoded, meta, point_data, streamline_data, None)
}

/// [`write_fiblet`] with the zstd level of an archive output (`None`: [`ARCHIVE_LEVEL`]; see
/// [`FibletWriter::set_archive_level`]).
pub fn write_fiblet_at_level(
    path: &Path,
    encoded: &fiblet_codec::Encoded,
    meta: FibletMeta,
    point_data: &[DataArray],
    streamline_data: &[DataArray],
    archive_level: Option<i32>,
) -> Result<(), FormatError> {
    let names = |v: &[DataArray]| {
        v.iter()
            .map(|a| (a.name.clone(), a.columns))
            .collect::<Vec<_>>()
    };
    let mut w = FibletWriter::create(path, meta, &names(point_data), &names(streamline_data))?;
    if let Some(level) = archive_level {
        w.set_archive_level(level)?;
    }
    let chunk = EncodedChunk {
        first_fiber: 0,
        blocks: encoded.blocks.clone(),
        fibers: encoded.fibers.clone(),
        report: encoded.report.clone(),
    };
    w.write_chunk(&chunk, point_data, streamline_data)?;
    w.finish(&encoded.header, &encoded.report)
}

/// A `.fiblet` file opened for reading: memory-mapped, every section's checksum verified, the
/// block array available as the bytes the GPU uploads without copying.
pub struct FibletFile {
    path: PathBuf,
    bytes: Mapped,
    pub header: StreamHeader,
    pub meta: FibletMeta,
    pub report: ReportSummary,
    sections: Vec<Section>,
}

impl FibletFile {
    /// Maps `path` and checks it. A zstd archive (`.fiblet.zst`, recognised by its magic
    /// whatever the name) is first unpacked into an unnamed temporary file in the system's
    /// temporary folder (`TMPDIR`), which is mapped instead and disappears with the map.
    pub fn open(path: &Path) -> Result<FibletFile, FormatError> {
        let mut file = File::open(path).map_err(|e| FormatError::io(path, e))?;
        let mut magic = [0u8; 4];
        let archived = file.read_exact(&mut magic).is_ok() && magic == ZSTD_MAGIC;
        file.seek(SeekFrom::Start(0))
            .map_err(|e| FormatError::io(path, e))?;
        if archived {
            file = unpack_archive(path, file)?;
        }
        let bytes = map_file(&mut file).map_err(|e| FormatError::io(path, e))?;
        FibletFile::from_mapped(path, bytes)
    }

    /// Parses a `.fiblet` held in memory (or its zstd archive, unpacked in memory under the
    /// same size limit as [`FibletFile::open`]); `name` is used in messages only.
    pub fn from_bytes(bytes: Vec<u8>, name: &Path) -> Result<FibletFile, FormatError> {
        if bytes.starts_with(&ZSTD_MAGIC) {
            let plain = unpack(name, &bytes[..], bytes.len() as u64, Vec::new())?;
            return FibletFile::from_mapped(name, Mapped::Owned(plain));
        }
        FibletFile::from_mapped(name, Mapped::Owned(bytes))
    }

    fn from_mapped(path: &Path, bytes: Mapped) -> Result<FibletFile, FormatError> {
        let bad = |at: u64, what: String| FormatError::format(path, Location::Byte(at), what);
        let len = bytes.len() as u64;
        if len < FIXED_HEADER_BYTES {
            return Err(bad(
                len,
                format!("file is {len} bytes, shorter than the {FIXED_HEADER_BYTES}-byte header"),
            ));
        }
        if bytes[0..8] != MAGIC {
            return Err(bad(0, "not a .fiblet file (magic FIBLETS missing)".into()));
        }
        let u32_at = |o: usize| {
            let mut a = [0u8; 4];
            a.copy_from_slice(&bytes[o..o + 4]);
            u32::from_le_bytes(a)
        };
        let u64_at = |o: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&bytes[o..o + 8]);
            u64::from_le_bytes(a)
        };
        let version = u32_at(8);
        if version != CONTAINER_VERSION {
            return Err(FormatError::unsupported(
                path,
                format!(
                    "container version {version}; this build reads version {CONTAINER_VERSION}"
                ),
            ));
        }
        let (foff, flen, fcrc) = (u64_at(16), u64_at(24), u32_at(32));
        if flen > MAX_FOOTER_BYTES
            || foff < FIXED_HEADER_BYTES
            || foff.checked_add(flen) != Some(len)
        {
            return Err(bad(
                16,
                format!(
                    "footer at {foff} of {flen} bytes does not end the {len}-byte file \
                     (truncated or not finished)"
                ),
            ));
        }
        let footer_bytes = &bytes[foff as usize..(foff + flen) as usize];
        if crc32fast::hash(footer_bytes) != fcrc {
            return Err(bad(foff, "footer checksum mismatch (file damaged)".into()));
        }
        let footer: Footer = serde_json::from_slice(footer_bytes)
            .map_err(|e| bad(foff, format!("footer is not valid: {e}")))?;
        for s in &footer.sections {
            let end = s.offset.checked_add(s.len);
            if s.offset < FIXED_HEADER_BYTES || end.is_none_or(|e| e > foff) {
                return Err(bad(
                    s.offset,
                    format!(
                        "section {} ({} bytes) lies outside the data area",
                        s.name, s.len
                    ),
                ));
            }
            let data = &bytes[s.offset as usize..(s.offset + s.len) as usize];
            if crc32fast::hash(data) != s.crc32 {
                return Err(bad(
                    s.offset,
                    format!("section {} checksum mismatch (file damaged)", s.name),
                ));
            }
        }
        let find = |name: &str| {
            footer
                .sections
                .iter()
                .find(|s| s.name == name)
                .cloned()
                .ok_or_else(|| bad(foff, format!("section {name} missing")))
        };
        let hs = find("stream_header")?;
        let (header, _) =
            StreamHeader::from_bytes(&bytes[hs.offset as usize..(hs.offset + hs.len) as usize])
                .map_err(|e| bad(hs.offset, format!("stream header: {e}")))?;
        let blocks = find("blocks")?;
        let fibers = find("fibers")?;
        if blocks.offset % 4 != 0
            || Some(blocks.len) != header.block_count.checked_mul(header.block_bytes() as u64)
        {
            return Err(bad(
                blocks.offset,
                format!(
                    "block section of {} bytes does not hold the {} blocks of {} bytes the header \
                     claims",
                    blocks.len,
                    header.block_count,
                    header.block_bytes()
                ),
            ));
        }
        if Some(fibers.len) != header.fiber_count.checked_mul(FIBER_ENTRY_BYTES as u64) {
            return Err(bad(
                fibers.offset,
                format!(
                    "fiber table of {} bytes does not hold the {} fibers the header claims",
                    fibers.len, header.fiber_count
                ),
            ));
        }
        for s in &footer.sections {
            let rows = if let Some(_n) = s.name.strip_prefix("point:") {
                header.point_count
            } else if s.name.starts_with("streamline:") {
                header.fiber_count
            } else {
                continue;
            };
            if s.columns == 0 || Some(s.len) != rows.checked_mul(4 * s.columns as u64) {
                return Err(bad(
                    s.offset,
                    format!(
                        "array {} of {} bytes does not hold {rows} rows of {} columns",
                        s.name, s.len, s.columns
                    ),
                ));
            }
        }
        Ok(FibletFile {
            path: path.to_path_buf(),
            bytes,
            header,
            meta: footer.meta,
            report: footer.report,
            sections: footer.sections,
        })
    }

    fn section_bytes(&self, name: &str) -> &[u8] {
        match self.sections.iter().find(|s| s.name == name) {
            Some(s) => &self.bytes[s.offset as usize..(s.offset + s.len) as usize],
            None => &[],
        }
    }

    /// The block array exactly as stored (little-endian u32 words): upload it as it is.
    pub fn block_bytes(&self) -> &[u8] {
        self.section_bytes("blocks")
    }

    /// The block array as words (copied; the GPU path uses [`FibletFile::block_bytes`]).
    pub fn blocks(&self) -> Vec<u32> {
        self.block_bytes()
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    /// The per-fiber table as stored (16 bytes an entry).
    pub fn fiber_bytes(&self) -> &[u8] {
        self.section_bytes("fibers")
    }

    pub fn fibers(&self) -> Vec<FiberEntry> {
        self.fiber_bytes()
            .chunks_exact(FIBER_ENTRY_BYTES)
            .map(|c| {
                let mut a = [0u8; FIBER_ENTRY_BYTES];
                a.copy_from_slice(c);
                FiberEntry::from_bytes(&a)
            })
            .collect()
    }

    /// Per-point and per-streamline arrays carried through from the source.
    pub fn data_arrays(&self) -> (Vec<DataArray>, Vec<DataArray>) {
        self.data_arrays_range(0..self.header.point_count, 0..self.header.fiber_count)
    }

    /// Rows `points` of the per-point arrays and rows `streamlines` of the per-streamline
    /// arrays (a chunk's share; ranges are clamped to the arrays, whose sizes `open` checked
    /// against the header's counts).
    pub fn data_arrays_range(
        &self,
        points: Range<u64>,
        streamlines: Range<u64>,
    ) -> (Vec<DataArray>, Vec<DataArray>) {
        let mut point = Vec::new();
        let mut streamline = Vec::new();
        for s in &self.sections {
            let (list, name, rows) = if let Some(n) = s.name.strip_prefix("point:") {
                (&mut point, n, &points)
            } else if let Some(n) = s.name.strip_prefix("streamline:") {
                (&mut streamline, n, &streamlines)
            } else {
                continue;
            };
            let row_bytes = 4 * s.columns as u64;
            let a = (s.offset + rows.start * row_bytes).min(s.offset + s.len);
            let b = (s.offset + rows.end * row_bytes).clamp(a, s.offset + s.len);
            let data = self.bytes[a as usize..b as usize]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            list.push(DataArray {
                name: name.to_string(),
                columns: s.columns,
                data,
            });
        }
        (point, streamline)
    }

    /// The block array as words, borrowed from the map where it is 4-byte aligned (a mapped
    /// file on a little-endian machine always is: the section starts on a 16-byte boundary),
    /// else copied.
    pub fn block_words(&self) -> Cow<'_, [u32]> {
        if cfg!(target_endian = "little") {
            if let Ok(w) = bytemuck::try_cast_slice::<u8, u32>(self.block_bytes()) {
                return Cow::Borrowed(w);
            }
        }
        Cow::Owned(self.blocks())
    }

    /// Per-point and per-streamline arrays' names and columns, in file order.
    pub fn data_array_columns(&self) -> (ArrayColumns, ArrayColumns) {
        let columns = |v: Vec<DataArray>| v.into_iter().map(|a| (a.name, a.columns)).collect();
        let (point, streamline) = self.data_arrays_range(0..0, 0..0);
        (columns(point), columns(streamline))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes of the container (of the unpacked file, for an archive).
    pub fn container_len(&self) -> u64 {
        self.bytes.len() as u64
    }

    /// Writes this file's container to `path` as it is: a `.fiblet`, or an archive when the
    /// path ends in `.zst` (zstd level `archive_level`, else [`ARCHIVE_LEVEL`]). Nothing is
    /// re-encoded; a temporary file is renamed onto `path` once complete.
    pub fn write_container(
        &self,
        path: &Path,
        archive_level: Option<i32>,
    ) -> Result<(), FormatError> {
        let io = |e| FormatError::io(path, e);
        if let Some(level) = archive_level {
            check_archive_level(path, level)?;
        }
        if is_archive_path(path) {
            let level = archive_level.unwrap_or(ARCHIVE_LEVEL);
            return pack_archive(path, &self.bytes[..], level);
        }
        let tmp = OutputFile::create(path)?;
        {
            let mut out = BufWriter::with_capacity(1 << 20, tmp.reopen()?);
            out.write_all(&self.bytes).map_err(io)?;
            let file = out.into_inner().map_err(|e| io(e.into_error()))?;
            file.sync_all().map_err(io)?;
        }
        tmp.commit()
    }

    /// Decodes every fiber back to points in RAS+ mm, with the source's header and arrays.
    pub fn to_tractogram(&self) -> Result<Tractogram, FormatError> {
        let (points, offsets) =
            fiblet_codec::decode_sequential(&self.header, &self.block_words(), &self.fibers())
                .map_err(|e| {
                    FormatError::format(&self.path, Location::Byte(0), format!("decoding: {e}"))
                })?;
        let (point_data, streamline_data) = self.data_arrays();
        let mut t = Tractogram::new();
        t.points = points;
        t.offsets = offsets;
        t.point_data = point_data;
        t.streamline_data = streamline_data;
        t.groups = self.meta.groups.clone();
        t.spatial = self.meta.spatial.as_ref().map(SpatialHeader::from);
        t.header = self.meta.header.clone();
        t.check()
            .map_err(|e| FormatError::format(&self.path, Location::Byte(0), e))?;
        Ok(t)
    }
}

/// (name, columns) of each carried array, as [`crate::Meta`] lists them.
pub type ArrayColumns = Vec<(String, usize)>;

/// A `.fiblet` decoded chunk by chunk: whole fibers adding up to about `chunk_points` points
/// a chunk, each decoded from the mapped block array into a fresh chunk with its share of the
/// carried arrays, so that converting a file larger than memory holds one chunk (plus the
/// 16-byte-a-fiber table).
pub struct FibletChunks {
    file: FibletFile,
    fibers: Vec<FiberEntry>,
    /// The block array where the map cannot be borrowed as words (see `block_words`).
    owned_blocks: Option<Vec<u32>>,
    chunk_points: u64,
    next_fiber: usize,
    next_point: u64,
}

impl FibletChunks {
    pub fn new(file: FibletFile, chunk_points: usize) -> Result<FibletChunks, FormatError> {
        let fibers = file.fibers();
        let total: u64 = fibers.iter().map(|f| f.point_count as u64).sum();
        if total != file.header.point_count {
            return Err(FormatError::format(
                &file.path,
                Location::Byte(0),
                format!(
                    "the fiber table holds {total} points, the header claims {}",
                    file.header.point_count
                ),
            ));
        }
        let owned_blocks = match file.block_words() {
            Cow::Borrowed(_) => None,
            Cow::Owned(v) => Some(v),
        };
        Ok(FibletChunks {
            file,
            fibers,
            owned_blocks,
            chunk_points: chunk_points.max(1) as u64,
            next_fiber: 0,
            next_point: 0,
        })
    }

    pub fn file(&self) -> &FibletFile {
        &self.file
    }

    /// (fibers decoded, fibers in the file).
    pub fn progress(&self) -> (u64, u64) {
        (self.next_fiber as u64, self.fibers.len() as u64)
    }

    /// The next chunk (offsets from 0), or `None` after the last fiber.
    pub fn next_chunk(&mut self) -> Result<Option<Tractogram>, FormatError> {
        let n = self.fibers.len();
        if self.next_fiber >= n {
            return Ok(None);
        }
        let a = self.next_fiber;
        let mut b = a;
        let mut points = 0u64;
        while b < n && points < self.chunk_points {
            points += self.fibers[b].point_count as u64;
            b += 1;
        }
        let borrowed;
        let words: &[u32] = match &self.owned_blocks {
            Some(v) => v,
            None => {
                borrowed = self.file.block_words();
                &borrowed
            }
        };
        let mut t = Tractogram::new();
        fiblet_codec::decode_sequential_into(
            &self.file.header,
            words,
            &self.fibers,
            a..b,
            &mut t.points,
            &mut t.offsets,
        )
        .map_err(|e| {
            FormatError::format(
                &self.file.path,
                Location::Streamline {
                    index: a as u64,
                    byte: None,
                },
                format!("decoding fibers {a}..{b}: {e}"),
            )
        })?;
        let p = self.next_point;
        let (point_data, streamline_data) = self
            .file
            .data_arrays_range(p..p + points, a as u64..b as u64);
        t.point_data = point_data;
        t.streamline_data = streamline_data;
        t.spatial = self.file.meta.spatial.as_ref().map(SpatialHeader::from);
        t.header = self.file.meta.header.clone();
        self.next_fiber = b;
        self.next_point += points;
        Ok(Some(t))
    }
}
