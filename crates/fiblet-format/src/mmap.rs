//! The one place this crate uses `unsafe`: memory-mapping an input file.
#![allow(unsafe_code)]

use std::fs::File;
use std::io::Read;
use std::ops::Deref;

/// A whole input file as bytes: mapped when the OS allows it, read into memory otherwise
/// (pipes, special files) and for empty files, which cannot be mapped.
pub(crate) enum Mapped {
    Map(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Deref for Mapped {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Mapped::Map(m) => m,
            Mapped::Owned(v) => v,
        }
    }
}

pub(crate) fn map_file(file: &mut File) -> std::io::Result<Mapped> {
    let meta = file.metadata()?;
    if meta.is_file() && meta.len() > 0 {
        // SAFETY: the map is read-only and private to this process. Another process
        // truncating or rewriting the file while we read it could change or remove the
        // bytes under us; every parser bounds-checks each access against the slice it was
        // given (so a change of content gives at worst a format error), and a truncation
        // would raise SIGBUS. That is the usual trade-off of mmap readers (ripgrep, nibabel's
        // numpy memmap) and the input files here are not expected to change while read.
        let map = unsafe { memmap2::Mmap::map(&*file)? };
        #[cfg(unix)]
        let _ = map.advise(memmap2::Advice::Sequential);
        return Ok(Mapped::Map(map));
    }
    let mut v = Vec::new();
    file.read_to_end(&mut v)?;
    Ok(Mapped::Owned(v))
}
