//! Any bytes given to the NIfTI-1 header reader (`read_reference` on `.nii` and `.nii.gz`)
//! return Ok or Err, never panic; an Ok header has a finite affine.
//!
//! The reader only takes a path, so the input is written to a temporary file (one per
//! fuzzing process) under both names.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

fn base() -> &'static PathBuf {
    static BASE: OnceLock<PathBuf> = OnceLock::new();
    BASE.get_or_init(|| {
        std::env::temp_dir().join(format!("fiblet-fuzz-nifti-{}", std::process::id()))
    })
}

fuzz_target!(|data: &[u8]| {
    for ext in ["nii", "nii.gz"] {
        let path = base().with_extension(ext);
        std::fs::write(&path, data).expect("write the temporary input");
        if let Ok(sh) = fiblet_format::read_reference(&path) {
            assert!(
                sh.vox_to_ras.iter().flatten().all(|v| v.is_finite()),
                "Ok with a non-finite affine"
            );
        }
    }
});
