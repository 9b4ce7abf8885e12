mod common;
use fiblet_codec::*;

#[test]
fn smoke_modes() {
    let (pts, offs) = common::tractogram(1, 200, 20..300, 0.5, 8.0);
    for params in [EncodeParams::paper(), EncodeParams::best()] {
        let enc = encode(&pts, &offs, &params).unwrap();
        let (dec, doffs) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
        assert_eq!(doffs, offs);
        let (mean, max) = common::errors_um(&pts, &dec);
        eprintln!(
            "{:?}: mean {mean:.3} max {max:.3} reported mean {:.3} max {:.3} B/pt {:.3} caps {:?}",
            params.mode,
            enc.report.mean_error_um(),
            enc.report.max_error_um,
            enc.report.bytes_per_point(),
            enc.header.caps_deg
        );
        for w in [8, 32] {
            let (p, _) = decode_parallel_prefix(&enc.header, &enc.blocks, &enc.fibers, w).unwrap();
            let (m, x) = common::errors_um(&p, &dec);
            eprintln!("  prefix {w}: vs seq mean {m:.6} max {x:.6}");
        }
        let (p64, _) = decode_f64(&enc.header, &enc.blocks, &enc.fibers).unwrap();
        let p64f: Vec<[f32; 3]> = p64
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
            .collect();
        let (m, x) = common::errors_um(&p64f, &dec);
        eprintln!("  f64 vs seq mean {m:.6} max {x:.6}");
    }
}
