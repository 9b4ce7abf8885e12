//! The parallel statistics scanner of `fiblet info` (`stats::scan_bytes`) on any bytes, as
//! `.tck` and as `.trk`: Ok or Err, never panic. Small chunks make even short inputs split
//! into several units of parallel work. Where the scan and the reader both succeed they
//! must count the same streamlines and points (the module promises equal results).
#![no_main]

use fiblet_format::stats::{scan_bytes, ScanOptions};
use fiblet_format::Format;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let opts = ScanOptions { chunk_bytes: 64 };
    for (format, name) in [(Format::Tck, "fuzz.tck"), (Format::Trk, "fuzz.trk")] {
        let name = Path::new(name);
        let Ok(Some(scan)) = scan_bytes(data.to_vec(), format, name, &opts) else {
            continue;
        };
        let s = &scan.stats;
        assert!(
            s.empty <= s.streamlines,
            "more empty streamlines than streamlines"
        );
        if s.streamlines > 0 {
            assert!(s.min_pts <= s.max_pts, "min_pts > max_pts");
        }
        if let Ok((t, _)) = fiblet_format::read_bytes(data.to_vec(), format, name) {
            assert_eq!(s.streamlines, t.n_streamlines() as u64, "streamline count");
            assert_eq!(s.points, t.n_points() as u64, "point count");
        }
    }
});
