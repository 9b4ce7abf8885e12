//! Any bytes given to the `.fiblet` container reader return Ok or Err, never panic; an Ok
//! container decodes (or refuses to decode) without panicking, to a self-consistent
//! tractogram. Most mutations stop at a checksum: `fiblet_crc` re-seals them first.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    common::fiblet_checked(data.to_vec());
});
