//! Byte sources the binary readers pull from: a mapped file (whole-file reads, no copy) or a
//! buffered file (streaming reads in bounded memory).

use crate::mmap::Mapped;
use std::fs::File;
use std::io::Read;

pub(crate) enum Source {
    Map { map: Mapped, pos: usize },
    File(FileSource),
}

pub(crate) struct FileSource {
    file: File,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    pos: u64,
    len: u64,
}

/// Streaming reads refill in blocks of this size: big enough to amortise syscalls, small
/// enough to keep memory bounded.
const FILE_BLOCK: usize = 4 << 20;

impl Source {
    pub fn from_map(map: Mapped, pos: usize) -> Source {
        Source::Map { map, pos }
    }

    pub fn from_file(file: File, pos: u64, len: u64) -> Source {
        Source::File(FileSource {
            file,
            buf: Vec::new(),
            start: 0,
            end: 0,
            pos,
            len,
        })
    }

    pub fn pos(&self) -> u64 {
        match self {
            Source::Map { pos, .. } => *pos as u64,
            Source::File(f) => f.pos,
        }
    }

    pub fn len(&self) -> u64 {
        match self {
            Source::Map { map, .. } => map.len() as u64,
            Source::File(f) => f.len,
        }
    }

    pub fn remaining(&self) -> u64 {
        self.len().saturating_sub(self.pos())
    }

    pub fn is_mapped(&self) -> bool {
        matches!(self, Source::Map { .. })
    }

    /// Up to `n` bytes; fewer only at the end of the file.
    pub fn take(&mut self, n: usize) -> std::io::Result<&[u8]> {
        match self {
            Source::Map { map, pos } => {
                let start = *pos;
                let end = start.saturating_add(n).min(map.len());
                *pos = end;
                Ok(&map[start..end])
            }
            Source::File(f) => f.take(n),
        }
    }
}

impl FileSource {
    fn take(&mut self, n: usize) -> std::io::Result<&[u8]> {
        let n = n.min(self.len.saturating_sub(self.pos) as usize);
        if self.end - self.start < n {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
            let want = n.max(FILE_BLOCK);
            if self.buf.len() < want {
                self.buf.resize(want, 0);
            }
            while self.end < n {
                let got = self.file.read(&mut self.buf[self.end..])?;
                if got == 0 {
                    break;
                }
                self.end += got;
            }
        }
        let k = n.min(self.end - self.start);
        let s = self.start;
        self.start += k;
        self.pos += k as u64;
        Ok(&self.buf[s..s + k])
    }
}
