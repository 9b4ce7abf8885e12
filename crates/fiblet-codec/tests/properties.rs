//! Properties of the codec; each would fail if the feature it covers were removed or broken.
#![allow(clippy::unwrap_used)]
mod common;
use fiblet_codec::*;
use proptest::prelude::*;

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn angle(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
        .clamp(-1.0, 1.0)
        .acos()
}

fn box150() -> BoxTransform {
    BoxTransform {
        origin_mm: [-75.0, -75.0, -75.0],
        scale_mm: 150.0,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// cap_map and cap_unmap are inverses inside the cap, for every cap and compander.
    #[test]
    fn cap_map_round_trip(cap in 1.0f64..150.0, gamma in 1.0f64..3.0,
                          frac in 0.0f64..1.0, phi in 0.0f64..std::f64::consts::TAU) {
        let theta = frac * cap.to_radians();
        let d = [theta.cos(), theta.sin() * phi.cos(), theta.sin() * phi.sin()];
        let (v, clamped) = cap_map(d, cap, gamma);
        prop_assert!(!clamped);
        prop_assert!(v[0] >= -1e-12, "hemisphere x ≥ 0: {:?}", v);
        let back = cap_unmap(v, cap, gamma);
        prop_assert!(angle(back, d) < 1e-6, "{:?} -> {:?} -> {:?}", d, v, back);
        // and the other way round, from the hemisphere
        let h = [frac, (1.0 - frac * frac).sqrt() * phi.cos(), (1.0 - frac * frac).sqrt() * phi.sin()];
        let (h2, _) = cap_map(cap_unmap(h, cap, gamma), cap, gamma);
        prop_assert!(angle(h2, h) < 1e-6);
        // directions beyond the cap go to its rim
        let out = [(cap.to_radians() + 0.1).min(3.1).cos(), (cap.to_radians() + 0.1).min(3.1).sin(), 0.0];
        let (r, c) = cap_map(out, cap, gamma);
        prop_assert!(c);
        prop_assert!((angle(cap_unmap(r, cap, gamma), [1.0, 0.0, 0.0]) - cap.to_radians()).abs() < 1e-6);
    }

    /// Octahedral codes: decode(encode(v)) lies within one cell (1/15 in each diagonal
    /// coordinate of the L1 projection); anchors within half a 16-bit step.
    #[test]
    fn quantise_within_cell(x in 0.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0,
                            p in 0.0f64..1.0) {
        prop_assume!(x * x + y * y + z * z > 1e-6);
        let v = unit([x, y, z]);
        let code = octa_encode(v);
        let w = octa_decode(code);
        let l1 = v[0].abs() + v[1].abs() + v[2].abs();
        let wl1 = w[0].abs() + w[1].abs() + w[2].abs();
        let (qy, qz) = (v[1] / l1, v[2] / l1);
        let (wy, wz) = (w[1] / wl1, w[2] / wl1);
        prop_assert!(((qy + qz) - (wy + wz)).abs() <= 1.0 / 15.0 + 1e-9);
        prop_assert!(((qy - qz) - (wy - wz)).abs() <= 1.0 / 15.0 + 1e-9);
        // anchors: a one-point fiber decodes to its quantised position
        let bx = BoxTransform { origin_mm: [0.0; 3], scale_mm: 100.0 };
        let pt = [(p * 100.0) as f32, 50.0, 0.0];
        let mut params = EncodeParams::paper();
        params.box_transform = Some(bx);
        let enc = encode(&[pt], &[0, 1], &params).unwrap();
        let (dec, _) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
        let cell_mm = 100.0 / 65535.0;
        prop_assert!(((dec[0][0] - pt[0]) as f64).abs() <= 0.5 * cell_mm + 1e-5, "{} vs {}", dec[0][0], pt[0]);
    }

    /// Propagating frames with the decoder's f32 product stays orthonormal over 10⁴ steps.
    #[test]
    fn frame_propagation_stays_orthonormal(seed in any::<u64>(), cap in 2.0f32..44.0, best in any::<bool>()) {
        let mode = if best { Mode::Best } else { Mode::Paper };
        let lut = rotation_table(mode, cap, if best { 1.5 } else { 1.0 });
        let mut g = [1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let mut r = seed;
        for _ in 0..10_000 {
            r = r.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            g = propagate_frame(&g, &lut[(r >> 56) as usize]);
        }
        for a in 0..3 {
            for b in 0..3 {
                let d: f32 = (0..3).map(|k| g[3 * k + a] * g[3 * k + b]).sum();
                let want = if a == b { 1.0 } else { 0.0 };
                prop_assert!((d - want).abs() < 2e-4, "column dot {a}{b} = {d}");
            }
        }
    }

    /// Parallel-prefix decode (widths 8 and 32) equals the sequential decode to float32 rounding,
    /// and both equal the f64 decode within 0.1 µm, in a 150 mm box.
    #[test]
    fn decoders_agree(seed in any::<u64>(), step in 0.1f32..1.0, turn in 0.0f32..25.0,
                      n4 in 3u16..=31, best in any::<bool>()) {
        let (pts, offs) = common::tractogram(seed, 6, 1..400, step, turn);
        let mut params = if best { EncodeParams::best() } else { EncodeParams::paper() };
        params.points_per_fiblet = n4 * 4;
        params.box_transform = Some(box150());
        params.irregular = Irregular::Encode;
        params.beam_width = 2;
        let enc = encode(&pts, &offs, &params).unwrap();
        let (seq, so) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
        prop_assert_eq!(&so, &offs);
        // float32 rounding: 0.1 µm up to the paper's 30 mm blocks (60 × 0.5 mm); beyond, the
        // rounding of the rotation products grows with the block's arc (lever arm)
        let arc_mm = (n4 * 4) as f64 * step as f64;
        let tol_um = if arc_mm <= 30.0 { 0.1 } else { 0.1 * arc_mm / 30.0 };
        for w in [8u32, 32] {
            let (par, po) = decode_parallel_prefix(&enc.header, &enc.blocks, &enc.fibers, w).unwrap();
            prop_assert_eq!(&po, &offs);
            let (_, max) = common::errors_um(&seq, &par);
            prop_assert!(max < tol_um, "width {w}: prefix vs sequential {max} µm (tolerance {tol_um})");
        }
        let (f64s, _) = decode_f64(&enc.header, &enc.blocks, &enc.fibers).unwrap();
        for (a, b) in seq.iter().zip(&f64s) {
            let e = (0..3).map(|k| (a[k] as f64 - b[k]).powi(2)).sum::<f64>().sqrt() * 1000.0;
            prop_assert!(e < tol_um, "f32 vs f64 {e} µm (tolerance {tol_um})");
        }
    }

    /// The encoder's reported error is the decoder's true error (never below it).
    #[test]
    fn reported_error_bounds_decode(seed in any::<u64>(), step in 0.05f32..2.0, turn in 0.0f32..40.0,
                                    best in any::<bool>(), beam in 1u16..6) {
        let (pts, offs) = common::tractogram(seed, 8, 0..300, step, turn);
        let mut params = if best { EncodeParams::best() } else { EncodeParams::paper() };
        params.beam_width = beam;
        params.irregular = Irregular::Encode;
        let enc = encode(&pts, &offs, &params).unwrap();
        let (dec, _) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
        let (mean, max) = common::errors_um(&pts, &dec);
        prop_assert!(max <= enc.report.max_error_um + 1e-9, "decoded max {max} > reported {}", enc.report.max_error_um);
        // the encoder simulates the decoder exactly: the same bits, hence the same maximum
        prop_assert_eq!(max, enc.report.max_error_um);
        prop_assert!((mean - enc.report.mean_error_um()).abs() <= 1e-6 * mean.max(1.0));
        prop_assert!(enc.report.p99_error_um() <= enc.report.max_error_um);
    }

    /// Corrupted blocks give errors or points, never a panic.
    #[test]
    fn corrupted_streams_do_not_panic(seed in any::<u64>(), flips in proptest::collection::vec((any::<usize>(), any::<u32>()), 1..8)) {
        let (pts, offs) = common::tractogram(seed, 4, 0..130, 0.5, 10.0);
        let enc = encode(&pts, &offs, &EncodeParams::best()).unwrap();
        let mut blocks = enc.blocks.clone();
        let mut fibers = enc.fibers.clone();
        for (i, v) in flips {
            if !blocks.is_empty() && i % 3 != 0 {
                let n = blocks.len();
                blocks[i % n] ^= v;
            } else if !fibers.is_empty() {
                let n = fibers.len();
                let f = &mut fibers[i % n];
                match v % 3 { 0 => f.point_count ^= v >> 8, 1 => f.first_block ^= v >> 8, _ => f.step = f32::from_bits(v) }
            }
        }
        let _ = decode_sequential(&enc.header, &blocks, &fibers);
        let _ = decode_parallel_prefix(&enc.header, &blocks, &fibers, 8);
        let _ = decode_f64(&enc.header, &blocks, &fibers);
        let w = enc.header.block_words as usize;
        if blocks.len() >= w && !fibers.is_empty() {
            let _ = decode_block(&enc.header, &blocks[..w], &fibers[0]);
        }
        let mut hb = enc.header.to_bytes();
        let n = hb.len();
        hb[(seed as usize) % n] ^= (seed >> 32) as u8 | 1;
        let _ = StreamHeader::from_bytes(&hb);
    }
}

/// Degenerate fibers never panic, keep their ids and are flagged.
#[test]
fn degenerate_fibers_are_encoded_and_reported() {
    let c = PAPER_FRAME_VECTOR;
    let mut fibers: Vec<Vec<[f32; 3]>> = vec![
        vec![],
        vec![[1.0, 2.0, 3.0]],
        vec![[1.0, 2.0, 3.0], [1.5, 2.0, 3.0]],
        vec![[1.0, 2.0, 3.0]; 5], // repeated points
        (0..40)
            .map(|i| {
                [
                    if i < 20 { i as f32 } else { 40.0 - i as f32 } * 0.5,
                    0.0,
                    0.0,
                ]
            })
            .collect(), // U-turn
        (0..70)
            .map(|i| {
                [
                    c[0] * i as f32 * 0.5,
                    c[1] * i as f32 * 0.5,
                    c[2] * i as f32 * 0.5,
                ]
            })
            .collect(), // along C
        (0..70).map(|i| [-(i as f32) * 0.5, 0.0, 0.0]).collect(), // along −X (minimal rotation's pole)
        vec![[f32::NAN, 0.0, 0.0], [0.0, 0.0, 0.0]],
    ];
    fibers.push(common::smooth_fiber(9, 100_000, 0.1, 5.0, [0.0; 3]));
    let mut pts = Vec::new();
    let mut offs = vec![0u64];
    for f in &fibers {
        pts.extend_from_slice(f);
        offs.push(pts.len() as u64);
    }
    for scale in [None, Some(1e-3f32), Some(1000.0)] {
        for mode in [Mode::Paper, Mode::Best] {
            let mut params = if mode == Mode::Paper {
                EncodeParams::paper()
            } else {
                EncodeParams::best()
            };
            params.irregular = Irregular::Encode;
            params.step = Some(StepChoice::PerFiber);
            if mode == Mode::Paper {
                params.step = Some(StepChoice::Fixed(0.5));
            }
            if let Some(s) = scale {
                params.box_transform = Some(BoxTransform {
                    origin_mm: [-s / 2.0; 3],
                    scale_mm: s,
                });
            }
            let enc = encode(&pts, &offs, &params).unwrap();
            assert_eq!(enc.fibers.len(), fibers.len());
            let (dec, doffs) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
            assert_eq!(doffs, offs, "topology kept ({mode:?}, {scale:?})");
            assert_eq!(dec.len(), pts.len());
            let w = enc.header.block_words as usize;
            for (id, f) in enc.fibers.iter().enumerate() {
                for b in 0..f.block_count(enc.header.points_per_fiblet) {
                    let blk = &enc.blocks[(f.first_block + b) as usize * w..][..w];
                    assert_eq!(blk[3] as usize, id, "fiber id in block");
                }
            }
            let flags = |i: usize| enc.fibers[i].flags;
            assert!(flags(0) & fiber_flags::DEGENERATE != 0);
            assert!(flags(1) & fiber_flags::DEGENERATE != 0);
            assert!(flags(3) & fiber_flags::DEGENERATE != 0);
            assert!(flags(7) & fiber_flags::DEGENERATE != 0);
            assert!(enc.report.flagged.iter().any(|f| f.fiber == 3));
            if scale.is_none() {
                // the U-turn is sharper than any cap: clamped and reported
                assert!(
                    flags(4) & fiber_flags::CLAMPED != 0,
                    "U-turn flags {}",
                    flags(4)
                );
                // straight fibers along C or −X decode well in both modes
                for i in [5usize, 6] {
                    let r = offs[i] as usize..offs[i + 1] as usize;
                    let (_, max) = common::errors_um(&pts[r.clone()], &dec[r]);
                    // paper mode has no code for "straight on" (16 levels): it zig-zags in a 44° cap
                    let grid_um = enc.header.box_transform.scale_mm as f64 / 65535.0 * 1000.0;
                    let bound = if mode == Mode::Paper {
                        40.0
                    } else {
                        3.0 * grid_um
                    };
                    assert!(max < bound, "fiber {i} ({mode:?}) max {max} µm");
                }
            }
            if scale == Some(1e-3) {
                assert!(flags(2) & fiber_flags::OUTSIDE_BOX != 0);
            }
        }
    }
}

/// A non-constant step is refused, naming the worst streamline; resampling fixes it.
#[test]
fn irregular_step_is_refused_then_resampled() {
    let (mut pts, offs) = common::tractogram(3, 5, 50..80, 0.5, 5.0);
    // stretch one segment of fiber 3
    let i = offs[3] as usize + 10;
    for p in &mut pts[i..offs[4] as usize] {
        p[0] += 0.2;
    }
    let err = encode(&pts, &offs, &EncodeParams::best()).unwrap_err();
    match &err {
        CodecError::StepNotConstant { fiber, .. } => assert_eq!(*fiber, 3),
        other => panic!("wrong error {other}"),
    }
    assert!(err.to_string().contains("resample"));
    let (rp, ro, rep) = resample(&pts, &offs, 0.5).unwrap();
    assert_eq!(ro.len(), offs.len());
    assert!(
        rep.max_error_um > 1.0 && rep.max_error_um < 200.0,
        "{rep:?}"
    );
    let m = measure(&rp, &ro).unwrap();
    assert!(
        m.worst_spread.is_none_or(|w| w.1 < 1e-3),
        "{:?}",
        m.worst_spread
    );
    encode(&rp, &ro, &EncodeParams::best()).unwrap();
    encode(&rp, &ro, &EncodeParams::paper()).unwrap();
}

/// Paper mode refuses a tractogram mixing steps; best mode encodes it with per-fiber steps.
#[test]
fn mixed_steps_need_best_mode() {
    let (mut pts, mut offs) = common::tractogram(4, 3, 100..101, 0.5, 5.0);
    let (p2, _) = common::tractogram(5, 1, 100..101, 1.0, 5.0);
    pts.extend_from_slice(&p2);
    offs.push(pts.len() as u64);
    assert!(matches!(
        encode(&pts, &offs, &EncodeParams::paper()),
        Err(CodecError::MixedSteps { fiber: 3, .. })
    ));
    let enc = encode(&pts, &offs, &EncodeParams::best()).unwrap();
    assert!(
        enc.report.max_error_um < 10.0,
        "{}",
        enc.report.max_error_um
    );
    assert!((enc.fibers[3].step / enc.fibers[0].step - 2.0).abs() < 1e-3);
}

/// The result does not depend on the number of threads, and streaming in chunks gives the same
/// stream as one call.
#[test]
fn deterministic_and_streamable() {
    let (pts, offs) = common::tractogram(7, 3000, 2..200, 0.5, 10.0);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| encode(&pts, &offs, &EncodeParams::best()).unwrap())
    };
    let a = run(1);
    let b = run(3);
    assert_eq!(a, b);
    let mut sp = StreamParams::best(a.header.box_transform);
    sp.caps_deg = a.header.caps_deg.clone();
    let mut enc = Encoder::new(sp).unwrap();
    let mut blocks = Vec::new();
    let mut fibers = Vec::new();
    for (lo, hi) in [(0usize, 1000usize), (1000, 1001), (1001, 3000)] {
        let base = offs[lo];
        let sub: Vec<u64> = offs[lo..=hi].iter().map(|o| o - base).collect();
        let c = enc
            .encode_fibers(&pts[offs[lo] as usize..offs[hi] as usize], &sub, lo as u64)
            .unwrap();
        blocks.extend(c.blocks);
        fibers.extend(c.fibers);
    }
    assert_eq!(blocks, a.blocks);
    assert_eq!(fibers, a.fibers);
    assert_eq!(enc.header(), &a.header);
    assert!(
        enc.encode_fibers(&pts[..0], &[0], 7).is_err(),
        "out-of-order chunk refused"
    );
}

/// Best mode beats paper mode on error at the same bytes (smooth synthetic tracts).
#[test]
fn best_beats_paper() {
    let (pts, offs) = common::tractogram(11, 300, 100..300, 0.5, 6.0);
    let p = encode(&pts, &offs, &EncodeParams::paper()).unwrap();
    let b = encode(&pts, &offs, &EncodeParams::best()).unwrap();
    assert!(b.report.bytes <= p.report.bytes);
    assert!(
        b.report.mean_error_um() < 0.8 * p.report.mean_error_um(),
        "{} vs {}",
        b.report.mean_error_um(),
        p.report.mean_error_um()
    );
}

/// The fast best-mode search keeps most of best mode's gain over paper mode, decodes within
/// its reported error, and is a narrower search than the default (beam, cap search).
#[test]
fn best_fast_between_paper_and_best() {
    let (pts, offs) = common::tractogram(11, 300, 100..300, 0.5, 6.0);
    let p = encode(&pts, &offs, &EncodeParams::paper()).unwrap();
    let b = encode(&pts, &offs, &EncodeParams::best()).unwrap();
    let f = encode(&pts, &offs, &EncodeParams::best_fast()).unwrap();
    let fp = EncodeParams::best_fast();
    assert!(fp.beam_width < EncodeParams::best().beam_width && fp.cap_search == 0);
    assert_eq!(f.header.mode, Mode::Best);
    assert_eq!(f.report.bytes, b.report.bytes);
    assert!(f.report.mean_error_um() < 0.8 * p.report.mean_error_um());
    let (dec, _) = decode_sequential(&f.header, &f.blocks, &f.fibers).unwrap();
    let (_, max) = common::errors_um(&pts, &dec);
    assert!(max <= f.report.max_error_um);
}

#[test]
fn header_round_trip_and_worst_case() {
    let (pts, offs) = common::tractogram(12, 50, 0..500, 0.3, 8.0);
    for params in [EncodeParams::paper(), EncodeParams::best()] {
        let enc = encode(&pts, &offs, &params).unwrap();
        let bytes = enc.header.to_bytes();
        let (h, used) = StreamHeader::from_bytes(&bytes).unwrap();
        assert_eq!(used, bytes.len());
        assert_eq!(h, enc.header);
        assert!(
            enc.report.bytes <= worst_case_bytes(pts.len() as u64, 50, params.points_per_fiblet)
        );
        for f in &enc.fibers {
            assert_eq!(FiberEntry::from_bytes(&f.to_bytes()), *f);
        }
        // single-block decode matches the stream decode
        let (all, _) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
        let f = enc.fibers.iter().position(|f| f.point_count > 70).unwrap();
        let w = enc.header.block_words as usize;
        let e = &enc.fibers[f];
        let second = decode_block(
            &enc.header,
            &enc.blocks[(e.first_block as usize + 1) * w..][..w],
            e,
        )
        .unwrap();
        let start = offs[f] as usize + 60;
        assert_eq!(&all[start..start + second.len()], &second[..]);
    }
    assert!(encode(
        &pts,
        &offs,
        &EncodeParams {
            points_per_fiblet: 62,
            ..EncodeParams::best()
        }
    )
    .is_err());
}

fn seg_dist(q: [f32; 3], a: [f32; 3], b: [f32; 3]) -> f64 {
    let w = |p: [f32; 3]| [p[0] as f64, p[1] as f64, p[2] as f64];
    let (q, a, b) = (w(q), w(a), w(b));
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let aq = [q[0] - a[0], q[1] - a[1], q[2] - a[2]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let t = if l2 > 0.0 {
        ((aq[0] * ab[0] + aq[1] * ab[1] + aq[2] * ab[2]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (0..3)
        .map(|k| (aq[k] - t * ab[k]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Brute force: each point of `from` to the nearest segment of the polyline `to` (µm), as
/// (mean over points, max).
fn polyline_distance_um(from: &[[f32; 3]], to: &[[f32; 3]]) -> (f64, f64) {
    let mut sum = 0.0;
    let mut max = 0.0f64;
    for &q in from {
        let d = to
            .windows(2)
            .map(|s| seg_dist(q, s[0], s[1]))
            .fold(f64::INFINITY, f64::min)
            * 1000.0;
        sum += d;
        max = max.max(d);
    }
    (sum, max)
}

/// Resampling keeps both end points of every fiber, even at the step the input already has
/// (where a walk of exact steps used to drop a last point short of one step), gives each
/// fiber a constant step, and reports the distance from the input points to the resampled
/// polyline as a brute-force search measures it; the resampled points lie on the input.
#[test]
fn resample_keeps_end_points_and_reports_true_distance() {
    let (mut pts, offs) = common::tractogram(11, 40, 20..120, 0.5, 8.0);
    // a mixed-step input: every third point of fiber 0..10 moved along its segment
    for f in 0..10 {
        let (a, b) = (offs[f] as usize, offs[f + 1] as usize);
        for i in (a + 1..b - 1).step_by(3) {
            let next = pts[i + 1];
            for (c, n) in pts[i].iter_mut().zip(next) {
                *c = 0.7 * *c + 0.3 * n;
            }
        }
    }
    for step in [0.5f32, 0.1, 0.83] {
        let (rp, ro, rep) = resample(&pts, &offs, step).unwrap();
        assert_eq!(ro.len(), offs.len());
        let (mut sum, mut max) = (0.0, 0.0f64);
        for f in 0..offs.len() - 1 {
            let a = &pts[offs[f] as usize..offs[f + 1] as usize];
            let b = &rp[ro[f] as usize..ro[f + 1] as usize];
            assert_eq!(b[0], a[0], "step {step}: fiber {f} lost its first point");
            assert_eq!(
                b[b.len() - 1],
                a[a.len() - 1],
                "step {step}: fiber {f} lost its last point"
            );
            let (s, m) = polyline_distance_um(a, b);
            sum += s;
            max = max.max(m);
            // the new points lie on the input polyline
            let (_, on) = polyline_distance_um(b, a);
            assert!(on < 0.05, "step {step}: fiber {f}: {on} µm off the input");
        }
        let mean = sum / pts.len() as f64;
        assert!(
            (rep.max_error_um - max).abs() < 1e-6 + 1e-6 * max,
            "step {step}: report max {} µm, measured {max} µm",
            rep.max_error_um
        );
        assert!(
            (rep.mean_error_um - mean).abs() < 1e-6 + 1e-6 * mean,
            "step {step}: report mean {} µm, measured {mean} µm",
            rep.mean_error_um
        );
        let m = measure(&rp, &ro).unwrap();
        assert!(
            m.worst_spread.is_none_or(|w| w.1 < 1e-3),
            "step {step}: {:?}",
            m.worst_spread
        );
        encode(&rp, &ro, &EncodeParams::best()).unwrap();
    }
}
