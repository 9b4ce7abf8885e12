//! Three orthographic density projections (axial, coronal, sagittal) of a synthetic tractogram
//! as one grayscale PNG, to eyeball the bundles: `cargo run --release -p fiblet-synth --example
//! preview -- OUT.png [FIBERS] [STEP_MM] [ifod|sdstream]`.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).cloned().unwrap_or_else(|| "preview.png".into());
    let fibers: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(5000);
    let step: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0.5);
    let preset = args
        .get(4)
        .and_then(|s| s.parse().ok())
        .unwrap_or(fiblet_synth::Preset::Ifod);
    let params = fiblet_synth::SynthParams {
        preset,
        ..fiblet_synth::SynthParams::new(fibers, step)
    };
    let chunk = fiblet_synth::generate_range(&params, 0..fibers).expect("valid parameters");
    let env = fiblet_synth::envelope();
    let px = 2.0f32; // pixels per mm
    let size = |k: usize| ((env.max[k] - env.min[k]) * px) as usize + 1;
    // Panels: axial (x right, y up), coronal (x right, z up), sagittal (y right, z up).
    let panels = [(0usize, 1usize), (0, 2), (1, 2)];
    let widths: Vec<usize> = panels.iter().map(|&(a, _)| size(a)).collect();
    let height = panels.iter().map(|&(_, b)| size(b)).max().unwrap_or(1);
    let width: usize = widths.iter().sum();
    let mut density = vec![0u32; width * height];
    let mut x0 = 0;
    for (i, &(a, b)) in panels.iter().enumerate() {
        for p in &chunk.points {
            let u = ((p[a] - env.min[a]) * px) as usize;
            let v = ((env.max[b] - p[b]) * px) as usize;
            density[v * width + x0 + u] += 1;
        }
        x0 += widths[i];
    }
    let max = density.iter().copied().max().unwrap_or(1).max(1) as f32;
    let file = std::io::BufWriter::new(std::fs::File::create(out)?);
    let mut encoder = png::Encoder::new(file, width as u32, height as u32);
    encoder.set_color(png::ColorType::Grayscale);
    let bytes: Vec<u8> = density
        .iter()
        .map(|&d| ((d as f32).ln_1p() / max.ln_1p() * 255.0) as u8)
        .collect();
    encoder.write_header()?.write_image_data(&bytes)?;
    Ok(())
}
