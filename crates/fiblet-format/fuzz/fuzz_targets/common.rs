//! Shared by the targets (`#[path]`-included, not a target itself).

use fiblet_format::{Format, FormatError, Tractogram, Warning};
use std::path::Path;

/// Parses `data` as `format` through `fiblet_format::read_bytes`; an Ok result must satisfy
/// the invariants writers rely on (offsets from 0, non-decreasing, ending at the point count;
/// data arrays of the right length; groups in range).
#[allow(dead_code)]
pub fn read_checked(data: &[u8], format: Format, name: &str) {
    let r = fiblet_format::read_bytes(data.to_vec(), format, Path::new(name));
    check(r);
}

/// An Ok tractogram must pass `Tractogram::check`; an Err is fine.
pub fn check(r: Result<(Tractogram, Vec<Warning>), FormatError>) {
    if let Ok((t, _)) = r {
        if let Err(e) = t.check() {
            panic!("parser returned Ok with an inconsistent tractogram: {e}");
        }
    }
}

/// Opens `bytes` as a `.fiblet` container, reads every accessor and decodes it.
#[allow(dead_code)]
pub fn fiblet_checked(bytes: Vec<u8>) {
    use fiblet_format::fiblet_file::FibletFile;
    let name = Path::new("fuzz.fiblet");
    let Ok(f) = FibletFile::from_bytes(bytes, name) else {
        return;
    };
    let _ = f.blocks();
    let fibers = f.fibers();
    assert_eq!(
        fibers.len() as u64,
        f.header.fiber_count,
        "fiber table length"
    );
    let _ = f.data_arrays();
    check(f.to_tractogram().map(|t| (t, Vec::new())));
}
