//! The offloaded paper-mode encoder (jobs prepared by the codec, closed loop elsewhere, results
//! checked and assembled by the codec) against the CPU encoder: the same blocks, fiber table and
//! report, bit for bit, chunk by chunk; bad results are refused.
#![allow(clippy::unwrap_used)]
mod common;
use fiblet_codec::*;
use proptest::prelude::*;

/// The stream parameters `encode` would choose for this input in paper mode.
fn paper_stream(pts: &[[f32; 3]], offs: &[u64], n: u16) -> StreamParams {
    let mut params = EncodeParams::paper();
    params.points_per_fiblet = n;
    params.irregular = Irregular::Encode;
    let m = measure(pts, offs).unwrap();
    plan_stream(&params, &m, BoxTransform::around(pts)).unwrap()
}

/// Encodes `chunks` (fiber ranges) with both encoders and compares every chunk.
fn compare(pts: &[[f32; 3]], offs: &[u64], sp: StreamParams, chunks: &[std::ops::Range<usize>]) {
    let mut cpu = Encoder::new(sp.clone()).unwrap();
    let mut off = Encoder::new(sp).unwrap();
    let tables = off.offload_tables().unwrap();
    for r in chunks {
        let base = offs[r.start];
        let o: Vec<u64> = offs[r.start..=r.end].iter().map(|v| v - base).collect();
        let p = &pts[base as usize..offs[r.end] as usize];
        let want = cpu.encode_fibers(p, &o, r.start as u64).unwrap();
        let job = off.prepare_offload(p, &o, r.start as u64).unwrap();
        let result = run_offload_on_cpu(&tables, &job.jobs, p);
        let got = off.finish_offload(job, &result).unwrap();
        assert_eq!(got.blocks, want.blocks, "blocks of chunk {r:?}");
        assert_eq!(got.fibers, want.fibers, "fiber table of chunk {r:?}");
        assert_eq!(got.report, want.report, "report of chunk {r:?}");
    }
    assert_eq!(off.header(), cpu.header());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn offloaded_encode_equals_the_cpu_encoder(seed in any::<u64>(),
                                               lens in proptest::collection::vec(
                                                   prop_oneof![0usize..=3, 4usize..130], 1..30),
                                               step in 0.05f32..1.5, turn in 0.0f32..60.0,
                                               n4 in 3u16..=31, split in 0usize..30) {
        let mut pts = Vec::new();
        let mut offs = vec![0u64];
        for (i, &n) in lens.iter().enumerate() {
            let h = seed.wrapping_add(i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            let start = [((h >> 8) % 40) as f32, ((h >> 16) % 40) as f32, ((h >> 24) % 40) as f32];
            pts.extend(common::smooth_fiber(h, n, step, turn, start));
            offs.push(pts.len() as u64);
        }
        let nf = lens.len();
        let s = split.min(nf);
        let sp = paper_stream(&pts, &offs, n4 * 4);
        compare(&pts, &offs, sp, &[0..s, s..nf]);
    }
}

/// Several report groups (1024 fibers each), U-turns beyond the cap (clamped codes) and points
/// outside a fixed box, so every flag and the group merge are compared.
#[test]
fn offloaded_encode_equals_the_cpu_encoder_on_many_fibers_and_flags() {
    let (pts, offs) = common::tractogram(11, 2600, 1..200, 0.5, 70.0);
    let mut sp = paper_stream(&pts, &offs, 60);
    // a box a little too small: the last points of some fibers fall outside
    sp.box_transform.scale_mm *= 0.97;
    sp.caps_deg = vec![20.0];
    compare(&pts, &offs, sp.clone(), &[0..2600]);
    let cpu = Encoder::new(sp.clone())
        .unwrap()
        .encode_fibers(&pts, &offs, 0)
        .unwrap();
    assert!(cpu.report.clamped_codes > 0, "the test must clamp codes");
    let outside = cpu
        .fibers
        .iter()
        .filter(|f| f.flags & fiber_flags::OUTSIDE_BOX != 0)
        .count();
    assert!(outside > 0, "the test must leave points outside the box");
    compare(&pts, &offs, sp, &[0..1000, 1000..2100, 2100..2600]);
}

#[test]
fn offloaded_results_are_checked() {
    let (pts, offs) = common::tractogram(3, 40, 50..130, 0.5, 20.0);
    let sp = paper_stream(&pts, &offs, 60);
    let mut enc = Encoder::new(sp).unwrap();
    let tables = enc.offload_tables().unwrap();
    let job = enc.prepare_offload(&pts, &offs, 0).unwrap();
    let good = run_offload_on_cpu(&tables, &job.jobs, &pts);

    let mut short = good.clone();
    short.squared_error_mm2.pop();
    assert!(matches!(
        enc.finish_offload(job.clone(), &short),
        Err(CodecError::Input(_))
    ));
    let mut moved = good.clone();
    moved.blocks[tables.block_words as usize * 3] ^= 1;
    let e = enc.finish_offload(job.clone(), &moved).unwrap_err();
    assert!(e.to_string().contains("block 3"), "{e}");
    // a refused result leaves the encoder where it was
    let chunk = enc.finish_offload(job.clone(), &good).unwrap();
    assert_eq!(chunk.first_fiber, 0);
    assert!(matches!(
        enc.finish_offload(job, &good),
        Err(CodecError::Parameter(_))
    ));
}

#[test]
fn best_mode_is_not_offloaded() {
    let (pts, offs) = common::tractogram(5, 10, 50..80, 0.5, 20.0);
    let m = measure(&pts, &offs).unwrap();
    let sp = plan_stream(&EncodeParams::best(), &m, BoxTransform::around(&pts)).unwrap();
    let enc = Encoder::new(sp).unwrap();
    assert!(matches!(
        enc.offload_tables(),
        Err(CodecError::Unsupported(_))
    ));
    assert!(enc.prepare_offload(&pts, &offs, 0).is_err());
}
