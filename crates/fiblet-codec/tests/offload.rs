//! The offloaded encoder (jobs prepared by the codec, code search elsewhere, results checked and
//! assembled by the codec) against the CPU encoder, in paper mode and in best mode (caps per
//! fiblet, cap search, beams): the same blocks, fiber table and report, bit for bit, chunk by
//! chunk; bad results are refused.
#![allow(clippy::unwrap_used)]
mod common;
use fiblet_codec::*;
use proptest::prelude::*;

/// The stream parameters `encode` would choose for this input.
fn stream(pts: &[[f32; 3]], offs: &[u64], mut params: EncodeParams) -> StreamParams {
    params.irregular = Irregular::Encode;
    let m = measure(pts, offs).unwrap();
    plan_stream(&params, &m, BoxTransform::around(pts)).unwrap()
}

fn paper_stream(pts: &[[f32; 3]], offs: &[u64], n: u16) -> StreamParams {
    let mut params = EncodeParams::paper();
    params.points_per_fiblet = n;
    stream(pts, offs, params)
}

/// Encodes `chunks` (fiber ranges) with both encoders and compares every chunk.
fn compare(pts: &[[f32; 3]], offs: &[u64], sp: StreamParams, chunks: &[std::ops::Range<usize>]) {
    let mut cpu = Encoder::new(sp.clone()).unwrap();
    let mut off = Encoder::new(sp).unwrap();
    for r in chunks {
        let base = offs[r.start];
        let o: Vec<u64> = offs[r.start..=r.end].iter().map(|v| v - base).collect();
        let p = &pts[base as usize..offs[r.end] as usize];
        let want = cpu.encode_fibers(p, &o, r.start as u64).unwrap();
        let job = off.prepare_offload(p, &o, r.start as u64).unwrap();
        let result = off.run_offload_on_cpu(&job.jobs, p);
        let got = off.finish_offload(job, &result).unwrap();
        assert_eq!(got.blocks, want.blocks, "blocks of chunk {r:?}");
        assert_eq!(got.fibers, want.fibers, "fiber table of chunk {r:?}");
        assert_eq!(got.report, want.report, "report of chunk {r:?}");
    }
    assert_eq!(off.header(), cpu.header());
}

fn lengths() -> impl Strategy<Value = Vec<usize>> {
    proptest::collection::vec(prop_oneof![0usize..=3, 4usize..130], 1..30)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn offloaded_encode_equals_the_cpu_encoder(seed in any::<u64>(), lens in lengths(),
                                               step in 0.05f32..1.5, turn in 0.0f32..60.0,
                                               n4 in 3u16..=31, split in 0usize..30) {
        let (pts, offs) = common::tractogram_of_lengths(seed, &lens, step, turn);
        let nf = lens.len();
        let s = split.min(nf);
        let sp = paper_stream(&pts, &offs, n4 * 4);
        compare(&pts, &offs, sp, &[0..s, s..nf]);
    }

    #[test]
    fn offloaded_best_mode_equals_the_cpu_encoder(seed in any::<u64>(), lens in lengths(),
                                                  step in 0.05f32..1.5, turn in 0.0f32..60.0,
                                                  n4 in 3u16..=31, beam in 1u16..=8,
                                                  cap_search in 0u8..=2, per_fiblet in any::<bool>(),
                                                  gamma in prop_oneof![Just(1.0f32), Just(1.5f32), 1.0f32..4.0],
                                                  split in 0usize..30) {
        let (pts, offs) = common::tractogram_of_lengths(seed, &lens, step, turn);
        let nf = lens.len();
        let s = split.min(nf);
        let params = EncodeParams {
            points_per_fiblet: n4 * 4,
            beam_width: beam,
            cap_search,
            per_fiblet_caps: per_fiblet,
            compander_gamma: gamma,
            ..EncodeParams::best()
        };
        compare(&pts, &offs, stream(&pts, &offs, params), &[0..s, s..nf]);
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
    compare(&pts, &offs, sp.clone(), &[0..1300, 1300..2600]);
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
    let good = enc.run_offload_on_cpu(&job.jobs, &pts);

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

/// Best mode's cap choice comes back in the spare byte: a cap beyond the table is refused.
#[test]
fn offloaded_best_mode_caps_are_checked() {
    let (pts, offs) = common::tractogram(4, 30, 50..130, 0.5, 30.0);
    let mut enc = Encoder::new(stream(&pts, &offs, EncodeParams::best())).unwrap();
    let tables = enc.offload_tables().unwrap();
    let job = enc.prepare_offload(&pts, &offs, 0).unwrap();
    let mut bad = enc.run_offload_on_cpu(&job.jobs, &pts);
    bad.blocks[tables.block_words as usize * 2 + 4] |= 0x7f00;
    assert!(matches!(
        enc.finish_offload(job, &bad),
        Err(CodecError::Format { .. })
    ));
}

#[test]
fn wide_beams_and_paper_beams_are_not_offloaded() {
    let (pts, offs) = common::tractogram(5, 10, 50..80, 0.5, 20.0);
    let wide = stream(
        &pts,
        &offs,
        EncodeParams {
            beam_width: OFFLOAD_MAX_BEAM + 1,
            ..EncodeParams::best()
        },
    );
    // `plan_stream` keeps paper mode greedy; a stream made by hand may not be
    let mut paper_beam = paper_stream(&pts, &offs, 60);
    paper_beam.beam_width = 2;
    for sp in [wide, paper_beam] {
        let enc = Encoder::new(sp).unwrap();
        assert!(matches!(
            enc.offload_tables(),
            Err(CodecError::Unsupported(_))
        ));
        assert!(enc.prepare_offload(&pts, &offs, 0).is_err());
    }
}
