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

#[test]
#[ignore]
fn where_are_the_worst_errors() {
    let files = std::env::var("FIBLET_REAL_DATA").unwrap_or_default();
    for f in files.split_whitespace() {
        let Some((pts, offs)) = common::read_tck(std::path::Path::new(f)) else {
            continue;
        };
        let enc = encode(&pts, &offs, &EncodeParams::best()).unwrap();
        let (dec, _) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
        let n = enc.header.points_per_fiblet as usize;
        let mut by_pos = vec![0u32; n];
        let mut worst = (0.0f64, 0usize, 0usize);
        for fi in 0..offs.len() - 1 {
            for i in offs[fi] as usize..offs[fi + 1] as usize {
                let e = (0..3)
                    .map(|k| (pts[i][k] as f64 - dec[i][k] as f64).powi(2))
                    .sum::<f64>()
                    .sqrt()
                    * 1000.0;
                let j = (i - offs[fi] as usize) % n;
                if e > 0.5 * enc.report.max_error_um {
                    by_pos[j] += 1;
                }
                if e > worst.0 {
                    worst = (e, fi, i - offs[fi] as usize);
                }
            }
        }
        let w = enc.header.block_words as usize;
        let fe = enc.fibers[worst.1];
        let b = fe.first_block as usize + worst.2 / n;
        let spare = (enc.blocks[b * w + 4] >> 8) & 127;
        let m = measure_one(&pts[offs[worst.1] as usize..offs[worst.1 + 1] as usize]);
        eprintln!("{f}: worst {:.2} µm fiber {} point {} (in block {}), cap {}°, fiber max turn {:.1}; errors > half max by position: {:?}",
            worst.0, worst.1, worst.2, worst.2 % n, enc.header.caps_deg[spare as usize], m, by_pos);
    }
}

fn measure_one(p: &[[f32; 3]]) -> f32 {
    measure(p, &[0, p.len() as u64]).unwrap().max_turn_deg
}

#[test]
#[ignore]
fn show_one_fiber() {
    let f = std::env::var("FIBLET_REAL_DATA").unwrap_or_default();
    let fiber: usize = std::env::var("FIBLET_FIBER")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let (pts, offs) = common::read_tck(std::path::Path::new(f.trim())).unwrap();
    let enc = encode(&pts, &offs, &EncodeParams::best()).unwrap();
    let (dec, _) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
    let r = offs[fiber] as usize..offs[fiber + 1] as usize;
    let p = &pts[r.clone()];
    for i in 0..p.len().min(12) {
        let e = (0..3)
            .map(|k| (p[i][k] as f64 - dec[r.start + i][k] as f64).powi(2))
            .sum::<f64>()
            .sqrt()
            * 1000.0;
        let turn = if i >= 2 {
            measure(&p[i - 2..=i], &[0, 3]).unwrap().max_turn_deg
        } else {
            0.0
        };
        let step = if i >= 1 {
            (0..3)
                .map(|k| (p[i][k] - p[i - 1][k]).powi(2))
                .sum::<f32>()
                .sqrt()
        } else {
            0.0
        };
        eprintln!("{i}: err {e:.2} µm turn {turn:.2}° step {step:.4}");
    }
    eprintln!(
        "box scale {} mm, cap of block 0: {}",
        enc.header.box_transform.scale_mm,
        enc.header.caps_deg[((enc.blocks
            [enc.fibers[fiber].first_block as usize * enc.header.block_words as usize + 4]
            >> 8)
            & 31) as usize]
    );
}
