//! Measurements on peer tractograms (not in the repository): run with
//! `FIBLET_REAL_DATA="a.tck b.tck" cargo test -p fiblet-codec --test real_data -- --ignored --nocapture`.
#![allow(clippy::unwrap_used)]
mod common;
use fiblet_codec::*;

#[test]
#[ignore]
fn paper_vs_best_on_real_tractograms() {
    let files = std::env::var("FIBLET_REAL_DATA").unwrap_or_default();
    for f in files.split_whitespace() {
        let Some((pts, offs)) = common::read_tck(std::path::Path::new(f)) else {
            eprintln!("{f}: unreadable");
            continue;
        };
        let m = measure(&pts, &offs).unwrap();
        eprintln!(
            "{f}: {} points, {} fibers, step {:.4} mm, max turn {:.1}°, worst spread {:?}",
            pts.len(),
            offs.len() - 1,
            m.mean_step_mm,
            m.max_turn_deg,
            m.worst_spread
        );
        let mut variants: Vec<(String, EncodeParams)> =
            vec![("paper".into(), EncodeParams::paper())];
        let extra = std::env::var("FIBLET_VARIANTS").unwrap_or_default();
        variants.push(("best".into(), EncodeParams::best()));
        if extra == "1" {
            for cs in [0u8, 2] {
                let mut p = EncodeParams::best();
                p.cap_search = cs;
                variants.push((format!("best capsearch {cs}"), p));
            }
            for k in [1u16, 8] {
                let mut p = EncodeParams::best();
                p.beam_width = k;
                variants.push((format!("best beam {k}"), p));
            }
            {
                let g = 1.0f32;
                let mut p = EncodeParams::best();
                p.compander_gamma = g;
                variants.push((format!("best gamma {g}"), p));
            }
            let mut p = EncodeParams::best();
            p.per_fiblet_caps = false;
            variants.push(("best one cap".into(), p));
        }
        for (name, mut p) in variants {
            p.irregular = Irregular::Encode;
            let t = std::time::Instant::now();
            match encode(&pts, &offs, &p) {
                Ok(enc) => {
                    let dt = t.elapsed().as_secs_f64();
                    let t2 = std::time::Instant::now();
                    let (dec, _) =
                        decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
                    let dd = t2.elapsed().as_secs_f64();
                    let (mean, max) = common::errors_um(&pts, &dec);
                    eprintln!("  {name:14} B/pt {:.3}  mean {mean:.3} p99 {:.2} max {max:.2} µm  enc {:.2} Mpt/s dec {:.1} Mpt/s caps {:?}",
                        enc.report.bytes_per_point(), enc.report.p99_error_um(), pts.len() as f64 / dt / 1e6, pts.len() as f64 / dd / 1e6,
                        if enc.header.caps_deg.len() == 1 { enc.header.caps_deg.clone() } else { vec![] });
                }
                Err(e) => eprintln!("  {name}: {e}"),
            }
        }
    }
}
