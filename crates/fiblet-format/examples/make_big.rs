//! Writes a large synthetic tractogram for read benchmarks, streamed through
//! `TractogramWriter` so memory stays small:
//! `cargo run --release -p fiblet-format --example make_big -- OUT.tck STREAMLINES POINTS`
//! Constant 0.5 mm steps of a smooth seeded random walk; the same arguments give the same file.

use fiblet_format::{Meta, SpatialHeader, Tractogram, TractogramWriter, WriteOptions};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 4 {
        return Err("usage: make_big OUT STREAMLINES POINTS_PER_STREAMLINE".into());
    }
    let out = PathBuf::from(&a[1]);
    let n: usize = a[2].parse()?;
    let m: usize = a[3].parse()?;
    let reference = SpatialHeader::from_affine(
        [
            [1.0, 0.0, 0.0, -80.0],
            [0.0, 1.0, 0.0, -100.0],
            [0.0, 0.0, 1.0, -70.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        [160, 200, 140],
    );
    let mut meta = Meta::of(fiblet_format::Format::Tck, &Tractogram::new());
    meta.spatial = Some(reference);
    let mut w = TractogramWriter::create(&out, &meta, &WriteOptions::default())?;
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut chunk = Tractogram::new();
    for i in 0..n {
        let mut p = [rnd() * 100.0, rnd() * 140.0, rnd() * 90.0];
        let mut d = [rnd(), rnd(), rnd()];
        let mut pts = Vec::with_capacity(m);
        for _ in 0..m {
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
            for c in 0..3 {
                d[c] /= l;
                p[c] += 0.5 * d[c];
                d[c] += 0.1 * rnd();
            }
            pts.push([p[0] as f32, p[1] as f32, p[2] as f32]);
        }
        chunk.push_streamline(&pts);
        if chunk.n_points() >= 1 << 20 || i + 1 == n {
            w.write_chunk(&chunk)?;
            chunk = Tractogram::new();
        }
    }
    for warning in w.finish()? {
        eprintln!("warning: {warning}");
    }
    Ok(())
}
