//! Any bytes given to the `.fft` reader (the reference implementation's file) return Ok or
//! Err, never panic; an Ok file decodes to a self-consistent tractogram whose first fiber
//! has as many points as `fiber_box` gives.
#![no_main]

use fiblet_format::fft::{FftFile, RotationTable};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let Ok(f) = FftFile::from_bytes(data.to_vec(), Path::new("fuzz.fft")) else {
        return;
    };
    let r = f.to_tractogram();
    if let (Ok((t, _)), false) = (&r, f.fibers().is_empty()) {
        let table = RotationTable::new(f.header().ratio);
        let first = f
            .fiber_box(0, &table)
            .expect("fiber 0 decoded once already");
        assert_eq!(first.len(), t.streamline(0).len(), "fiber 0 point count");
    }
    common::check(r);
});
