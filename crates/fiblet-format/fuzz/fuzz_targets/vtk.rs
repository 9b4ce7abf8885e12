//! Any bytes given to the .vtk parser return Ok or Err, never panic or hang.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = fiblet_format::read_bytes(
        data.to_vec(),
        fiblet_format::Format::Vtk,
        std::path::Path::new("fuzz.vtk"),
    );
});
