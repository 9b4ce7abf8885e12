//! Behaviour the rest of the workspace relies on: determinism, constant step, bounded turns,
//! lengths, envelope, and the presence of the bundles.
#![allow(clippy::unwrap_used)]

use fiblet_synth::*;
use rayon::iter::ParallelIterator;

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

fn bytes(chunk: &Chunk) -> Vec<u8> {
    let mut out = Vec::new();
    for p in &chunk.points {
        for c in p {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    for o in &chunk.offsets {
        out.extend_from_slice(&o.to_le_bytes());
    }
    out
}

fn streamed(params: &SynthParams, chunk_fibers: u64) -> Vec<u8> {
    let mut out = Vec::new();
    let mut next_fiber = 0u64;
    for_each_chunk_ordered(params, chunk_fibers, Ok::<_, SynthError>, |chunk| {
        // Fiber ids arrive in order, without gaps.
        assert_eq!(chunk.first_fiber, next_fiber);
        next_fiber += chunk.fiber_count() as u64;
        out.push(chunk);
        Ok(())
    })
    .unwrap();
    bytes(&concat(out))
}

#[test]
fn same_seed_same_bytes_for_1_and_2_threads_and_any_chunking() {
    for preset in [Preset::Ifod, Preset::SdStream] {
        let params = SynthParams {
            preset,
            seed: 7,
            ..SynthParams::new(300, 0.2)
        };
        let one = pool(1).install(|| streamed(&params, 16));
        let two = pool(2).install(|| streamed(&params, 16));
        let other_chunks = pool(2).install(|| streamed(&params, 37));
        let par: Vec<Chunk> = pool(2).install(|| par_chunks(&params, 5).unwrap().collect());
        let serial = generate_range(&params, 0..300).unwrap();
        let par_one = pool(1).install(|| generate_range_par(&params, 0..300).unwrap());
        let par_two = pool(2).install(|| generate_range_par(&params, 0..300).unwrap());
        assert_eq!(par_one, serial);
        assert_eq!(par_two, serial);
        assert_eq!(
            pool(2).install(|| generate_range_par(&params, 17..299).unwrap()),
            generate_range(&params, 17..299).unwrap()
        );
        assert_eq!(one, two);
        assert_eq!(one, other_chunks);
        assert_eq!(one, bytes(&concat(par)));
        assert_eq!(one, bytes(&serial));
        // And a sub-range is the same fibers as inside the whole.
        let mid = generate_range(&params, 100..120).unwrap();
        for k in 0..20 {
            assert_eq!(mid.fiber(k), serial.fiber(100 + k));
        }
    }
}

#[test]
fn seeds_and_presets_change_the_output() {
    let a = generate_range(&SynthParams::new(50, 0.5), 0..50).unwrap();
    let b = generate_range(
        &SynthParams {
            seed: 1,
            ..SynthParams::new(50, 0.5)
        },
        0..50,
    )
    .unwrap();
    let c = generate_range(
        &SynthParams {
            preset: Preset::SdStream,
            ..SynthParams::new(50, 0.5)
        },
        0..50,
    )
    .unwrap();
    assert_ne!(a, b);
    assert_ne!(a, c);
}

fn seg(a: [f32; 3], b: [f32; 3]) -> [f64; 3] {
    [
        b[0] as f64 - a[0] as f64,
        b[1] as f64 - a[1] as f64,
        b[2] as f64 - a[2] as f64,
    ]
}
fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
fn angle_deg(u: [f64; 3], v: [f64; 3]) -> f64 {
    let c = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / (norm(u) * norm(v));
    c.clamp(-1.0, 1.0).acos().to_degrees()
}

/// Checks step, turns, lengths and envelope; returns (largest step error, largest turn).
fn check_geometry(params: &SynthParams, rel_step_tol: f64) -> (f64, f64) {
    let chunk = generate_range(params, 0..params.fibers).unwrap();
    let env = envelope();
    let mut worst_step = 0f64;
    let mut worst_turn = 0f64;
    for k in 0..chunk.fiber_count() {
        let f = chunk.fiber(k);
        assert!(f.len() >= 2, "fiber {k} has {} points", f.len());
        for p in f {
            assert!(env.contains(*p), "fiber {k}: {p:?} outside {env:?}");
        }
        let segs: Vec<[f64; 3]> = f.windows(2).map(|w| seg(w[0], w[1])).collect();
        for s in &segs {
            let err = (norm(*s) - params.step_mm).abs();
            assert!(
                err <= rel_step_tol * params.step_mm,
                "fiber {k}: segment {} vs step {}",
                norm(*s),
                params.step_mm
            );
            worst_step = worst_step.max(err / params.step_mm);
        }
        for w in segs.windows(2) {
            let a = angle_deg(w[0], w[1]);
            assert!(
                a <= params.max_angle_deg,
                "fiber {k}: turn {a}° > {}°",
                params.max_angle_deg
            );
            worst_turn = worst_turn.max(a);
        }
        let length: f64 = segs.iter().map(|s| norm(*s)).sum();
        assert!(
            (MIN_LENGTH_MM - 1e-3..=MAX_LENGTH_MM + 1e-3).contains(&length),
            "fiber {k}: length {length} mm"
        );
    }
    (worst_step, worst_turn)
}

#[test]
fn steps_are_constant_and_turns_bounded_at_one_mm() {
    // At 1 mm, f32 rounding of ~85 mm coordinates (2^-17 mm) is under 1e-5 of the step.
    for preset in [Preset::Ifod, Preset::SdStream] {
        let params = SynthParams {
            preset,
            max_angle_deg: 20.0,
            ..SynthParams::new(2000, 1.0)
        };
        let (_, turn) = check_geometry(&params, 1e-5);
        if preset == Preset::Ifod {
            // The jitter reaches the bound: the clamp, not luck, keeps turns under it.
            assert!(turn > 19.9, "largest turn {turn}°");
        }
    }
}

#[test]
fn steps_are_constant_to_f32_rounding_at_paper_step() {
    // At 0.1 mm the f32 grid itself limits constancy: |len - δ| ≤ √3/2 · 2^-17 mm.
    let params = SynthParams::new(300, 0.1);
    let tol = step_tolerance_mm() / params.step_mm;
    let (worst, turn) = check_geometry(&params, tol);
    assert!(worst > 0.0);
    // Default angle at 0.1 mm is MRtrix3's 90° × 0.1 / 1.25 = 7.2°, and iFOD reaches it.
    assert!((params.max_angle_deg - 7.2).abs() < 1e-12);
    assert!(turn > 7.1 && turn <= 7.2, "largest turn {turn}°");
}

#[test]
fn sharp_bound_small_step_and_large_step() {
    check_geometry(
        &SynthParams {
            max_angle_deg: 2.0,
            ..SynthParams::new(200, 0.05)
        },
        step_tolerance_mm() / 0.05,
    );
    check_geometry(
        &SynthParams {
            max_angle_deg: 60.0,
            ..SynthParams::new(2000, 2.0)
        },
        1e-5,
    );
}

#[test]
fn bundles_present() {
    let params = SynthParams::new(3000, 0.5);
    let chunk = generate_range(&params, 0..params.fibers).unwrap();
    let mut left = 0;
    let mut right = 0;
    let mut crossing = 0; // corpus-callosum-like: from x < -20 to x > 20 over the midline, high
    let mut anterior_posterior = 0; // association: spans 80 mm in y within one hemisphere
    let mut rising = 0; // projection: from near the brainstem (low z) up 70 mm
    for k in 0..chunk.fiber_count() {
        let f = chunk.fiber(k);
        let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
        for p in f {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
            if p[0] < 0.0 {
                left += 1
            } else {
                right += 1
            }
        }
        let at_midline = f
            .windows(2)
            .any(|w| (w[0][0] < 0.0) != (w[1][0] < 0.0) && w[0][2] > 5.0);
        if lo[0] < -20.0 && hi[0] > 20.0 && at_midline {
            crossing += 1;
        }
        if hi[1] - lo[1] > 80.0 && (lo[0] > 5.0 || hi[0] < -5.0) {
            anterior_posterior += 1;
        }
        if lo[2] < -40.0 && hi[2] - lo[2] > 70.0 {
            rising += 1;
        }
    }
    let n = chunk.fiber_count();
    assert!(
        left > chunk.points.len() / 3 && right > chunk.points.len() / 3,
        "{left} / {right}"
    );
    assert!(crossing > n / 10, "{crossing} callosal fibers of {n}");
    assert!(
        anterior_posterior > n / 10,
        "{anterior_posterior} association fibers of {n}"
    );
    assert!(rising > n / 10, "{rising} projection fibers of {n}");
}

#[test]
fn mean_length_matches_the_paper_and_segment_targets_are_met() {
    let params = SynthParams::new(20_000, 0.5);
    let chunk = generate_range(&params, 0..params.fibers).unwrap();
    let mean_mm = chunk.segments() as f64 * 0.5 / chunk.fiber_count() as f64;
    assert!(
        (mean_mm - PAPER_MEAN_LENGTH_MM).abs() < 3.0,
        "mean length {mean_mm} mm"
    );

    let target = 2_000_000;
    let sized = SynthParams::for_segments(target, 0.5).unwrap();
    let made = generate_range(&sized, 0..sized.fibers).unwrap().segments();
    let rel = (made as f64 - target as f64).abs() / target as f64;
    assert!(rel < 0.03, "asked {target} segments, made {made}");
}

#[test]
fn invalid_parameters_are_refused_not_panicked_on() {
    for bad in [
        SynthParams::new(10, 0.0),
        SynthParams::new(10, -1.0),
        SynthParams::new(10, f64::NAN),
        SynthParams::new(10, 5.0),
        SynthParams {
            max_angle_deg: 0.0,
            ..SynthParams::new(10, 0.1)
        },
        SynthParams {
            max_angle_deg: 120.0,
            ..SynthParams::new(10, 0.1)
        },
        SynthParams::new(u64::from(u32::MAX) + 1, 0.1),
    ] {
        assert!(generate_range(&bad, 0..1).is_err(), "{bad:?}");
    }
    let ok = SynthParams::new(10, 0.1);
    assert!(generate_range(&ok, 5..11).is_err());
    assert!("bogus".parse::<Preset>().is_err());
    assert_eq!("sdstream".parse::<Preset>().unwrap(), Preset::SdStream);
}

#[test]
fn demo_is_small_and_valid() {
    let demo = default_demo();
    assert_eq!(demo.fiber_count(), 20_000);
    assert!(demo.points.len() > 2_000_000 && demo.points.len() < 5_000_000);
    let env = envelope();
    assert!(demo.points.iter().all(|p| env.contains(*p)));
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
    /// Any accepted setting keeps the guarantees (step, bound, lengths, envelope).
    #[test]
    fn any_valid_setting_keeps_the_guarantees(
        step in 0.02f64..2.0,
        angle in 0.5f64..90.0,
        sd in proptest::bool::ANY,
        seed in 0u64..u64::MAX,
    ) {
        let params = SynthParams {
            fibers: 40,
            max_angle_deg: angle,
            preset: if sd { Preset::SdStream } else { Preset::Ifod },
            seed,
            ..SynthParams::new(40, step)
        };
        if params.validate().is_ok() {
            check_geometry(&params, step_tolerance_mm() / step);
        }
    }
}
