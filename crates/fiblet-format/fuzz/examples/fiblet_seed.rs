//! Writes small `.fiblet` seeds for the `fiblet` and `fiblet_crc` targets (no container is
//! committed under tests/data): `cargo run --example fiblet_seed -- OUT_DIR`.
//! Three helices of 40 points at 0.5 mm steps, one with a per-point and a per-streamline
//! array, a spatial header and text keys; one bare.

use fiblet_codec::{encode, EncodeParams};
use fiblet_format::fiblet_file::{write_fiblet, FibletMeta};
use fiblet_format::{DataArray, SpatialHeader};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or("usage: fiblet_seed OUT_DIR")?,
    );
    std::fs::create_dir_all(&out)?;
    let (mut pts, mut offsets) = (Vec::new(), vec![0u64]);
    for f in 0..3 {
        let (r, c) = (5.0f64, 1.0f64);
        let dt = 0.5 / (r * r + c * c).sqrt();
        for i in 0..40 {
            let t = i as f64 * dt + f as f64;
            pts.push([
                (r * t.cos() + f as f64 * 3.0) as f32,
                (r * t.sin()) as f32,
                (c * t) as f32,
            ]);
        }
        offsets.push(pts.len() as u64);
    }
    let enc = encode(&pts, &offsets, &EncodeParams::default())?;
    let fa = DataArray {
        name: "fa".into(),
        columns: 1,
        data: (0..enc.header.point_count)
            .map(|i| i as f32 * 0.25)
            .collect(),
    };
    let w = DataArray {
        name: "weight".into(),
        columns: 2,
        data: (0..2 * enc.header.fiber_count).map(|i| i as f32).collect(),
    };
    let spatial = SpatialHeader::from_affine(
        [
            [1.0, 0.0, 0.0, -10.0],
            [0.0, 1.0, 0.0, -10.0],
            [0.0, 0.0, 1.0, -10.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        [20, 20, 40],
    );
    let meta = FibletMeta {
        source_format: "tck".into(),
        spatial: Some((&spatial).into()),
        header: vec![("step_size".into(), "0.5".into())],
        groups: vec![("g".into(), vec![0, 2])],
    };
    write_fiblet(&out.join("helix_arrays.fiblet"), &enc, meta, &[fa], &[w])?;
    write_fiblet(
        &out.join("helix_bare.fiblet"),
        &enc,
        FibletMeta::default(),
        &[],
        &[],
    )?;
    Ok(())
}
