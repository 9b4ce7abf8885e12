//! Reads a tractogram chunk by chunk and prints its counts: the reader's own throughput,
//! without `fiblet info`'s statistics. `cargo run --release -p fiblet-format --example read_only -- FILE [whole]`

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let path = std::path::Path::new(a.get(1).ok_or("usage: read_only FILE [whole]")?);
    let t0 = std::time::Instant::now();
    let (mut n, mut p) = (0usize, 0usize);
    if a.get(2).map(String::as_str) == Some("whole") {
        let t = fiblet_format::read(path)?;
        n = t.n_streamlines();
        p = t.n_points();
    } else {
        let mut r = fiblet_format::TractogramReader::open(path)?;
        while let Some(c) = r.next_chunk()? {
            n += c.n_streamlines();
            p += c.n_points();
        }
    }
    let s = t0.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(path)?.len() as f64;
    println!(
        "{n} streamlines, {p} points, {s:.3} s, {:.2} GB/s",
        bytes / s / 1e9
    );
    Ok(())
}
