//! Any bytes given to the legacy .vtk parser (ASCII and BINARY) return Ok or Err, never panic
//! or hang; an Ok tractogram is self-consistent.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    common::read_checked(data, fiblet_format::Format::Vtk, "fuzz.vtk");
});
