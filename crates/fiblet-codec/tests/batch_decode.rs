//! The sequential decoder behind `decode_sequential` (blocks decoded in interleaved pairs,
//! sorted by length inside a window, each frame as column vectors) against the
//! one-block-at-a-time reference (`decode_block`, the scalar loop the encoder simulates): the
//! same bits, point for point, in both modes, with fibers of mixed lengths (full blocks, tails of
//! every length, one- and two-point fibers), on one thread (output grown window by window) and
//! on two (output split by groups of fibers); and `decode_sequential_into` of a range of fibers
//! into reused buffers (too short, exactly long enough and full of NaN, too long) against the
//! same range of the reference.
#![allow(clippy::unwrap_used)]
mod common;
use fiblet_codec::*;
use proptest::prelude::*;

/// Decodes every block on its own with `decode_block`: the reference order and arithmetic.
fn reference(enc: &Encoded) -> Vec<[f32; 3]> {
    let words = enc.header.block_words as usize;
    let mut out = Vec::new();
    for f in &enc.fibers {
        let nb = f.block_count(enc.header.points_per_fiblet) as usize;
        for b in 0..nb {
            let i = f.first_block as usize + b;
            out.extend(
                decode_block(&enc.header, &enc.blocks[i * words..(i + 1) * words], f).unwrap(),
            );
        }
    }
    out
}

fn bits(p: &[[f32; 3]]) -> Vec<[u32; 3]> {
    p.iter().map(|q| q.map(f32::to_bits)).collect()
}

fn first_difference(a: &[[f32; 3]], b: &[[f32; 3]]) -> Option<(usize, [f32; 3], [f32; 3])> {
    a.iter()
        .zip(b)
        .enumerate()
        .find(|(_, (x, y))| x.map(f32::to_bits) != y.map(f32::to_bits))
        .map(|(i, (x, y))| (i, *x, *y))
}

fn check(enc: &Encoded, offs: &[u64], range: std::ops::Range<usize>) -> Result<(), TestCaseError> {
    let want = reference(enc);
    let (a, b) = (offs[range.start] as usize, offs[range.end] as usize);
    let want_offs: Vec<u64> = offs[range.clone()]
        .iter()
        .chain(std::iter::once(&offs[range.end]))
        .map(|o| o - offs[range.start])
        .collect();
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let (got, got_offs) = pool
            .install(|| decode_sequential(&enc.header, &enc.blocks, &enc.fibers))
            .unwrap();
        prop_assert_eq!(&got_offs[..], offs);
        prop_assert_eq!(got.len(), want.len());
        prop_assert!(
            bits(&got) == bits(&want),
            "{threads} thread(s): first differing point (index, batched, reference): {:?}",
            first_difference(&got, &want)
        );
        // a chunk into buffers kept from an earlier chunk: every point must be written
        for start_len in [0, b - a, b - a + 7] {
            let mut points = vec![[f32::NAN; 3]; start_len];
            let mut got_offs = vec![99u64; 3];
            pool.install(|| {
                decode_sequential_into(
                    &enc.header,
                    &enc.blocks,
                    &enc.fibers,
                    range.clone(),
                    &mut points,
                    &mut got_offs,
                )
            })
            .unwrap();
            prop_assert_eq!(&got_offs, &want_offs);
            prop_assert!(
                bits(&points) == bits(&want[a..b]),
                "{threads} thread(s), fibers {range:?}, buffer of {start_len}: first differing point: {:?}",
                first_difference(&points, &want[a..b])
            );
        }
    }
    Ok(())
}

/// Fiber lengths mixing one- and two-point fibers, short tails and several full blocks.
fn lengths() -> impl Strategy<Value = Vec<usize>> {
    proptest::collection::vec(
        prop_oneof![1usize..=3, 4usize..70, 60usize..=61, 100usize..400],
        1..40,
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn batched_decode_is_bit_identical(seed in any::<u64>(), lens in lengths(),
                                       step in 0.05f32..1.5, turn in 0.0f32..40.0,
                                       n4 in 3u16..=31, best in any::<bool>(), beam in 1u16..=2,
                                       cut in (0.0f64..1.0, 0.0f64..1.0)) {
        let (pts, offs) = common::tractogram_of_lengths(seed, &lens, step, turn);
        let mut params = if best { EncodeParams::best() } else { EncodeParams::paper() };
        params.points_per_fiblet = n4 * 4;
        params.irregular = Irregular::Encode;
        params.beam_width = beam;
        params.cap_search = 0;
        let enc = encode(&pts, &offs, &params).unwrap();
        let n = lens.len() as f64;
        let (x, y) = ((cut.0 * n) as usize, (cut.1 * n) as usize);
        check(&enc, &offs, x.min(y)..x.max(y))?;
    }
}

/// Enough fibers for several groups of the parallel split and many windows, both modes.
#[test]
fn batched_decode_is_bit_identical_on_many_fibers() {
    for best in [false, true] {
        let (pts, offs) = common::tractogram(7, 4500, 1..200, 0.5, 20.0);
        let mut params = if best {
            EncodeParams::best()
        } else {
            EncodeParams::paper()
        };
        params.irregular = Irregular::Encode;
        params.beam_width = 1;
        params.cap_search = 0;
        let enc = encode(&pts, &offs, &params).unwrap();
        // a range over several groups of the parallel split, starting inside one
        check(&enc, &offs, 1234..4321).unwrap();
    }
}

/// A range outside the table, or whose fibers point outside the block array, is an error, not
/// a panic; a range's first fiber may start at any block, the next ones must follow it.
#[test]
fn bad_ranges_are_errors() {
    let (pts, offs) = common::tractogram(3, 50, 1..200, 0.5, 20.0);
    let params = EncodeParams {
        irregular: Irregular::Encode,
        beam_width: 1,
        cap_search: 0,
        ..EncodeParams::paper()
    };
    let enc = encode(&pts, &offs, &params).unwrap();
    let (mut p, mut o) = (Vec::new(), Vec::new());
    let run = |fibers: &[FiberEntry], r: std::ops::Range<usize>, p: &mut Vec<_>, o: &mut Vec<_>| {
        decode_sequential_into(&enc.header, &enc.blocks, fibers, r, p, o)
    };
    #[allow(clippy::reversed_empty_ranges)]
    let backwards = 5..2;
    assert!(matches!(
        run(&enc.fibers, backwards, &mut p, &mut o),
        Err(CodecError::Parameter(_))
    ));
    assert!(matches!(
        run(&enc.fibers, 40..51, &mut p, &mut o),
        Err(CodecError::Parameter(_))
    ));
    let mut broken = enc.fibers.clone();
    broken[20].first_block += 1;
    let e = run(&broken, 10..30, &mut p, &mut o).unwrap_err();
    assert!(e.to_string().contains("fiber 20"), "{e}");
    // the same fiber as a range's first one: its own blocks are checked (fiber id, counts)
    assert!(run(&broken, 20..30, &mut p, &mut o).is_err());
    let mut past = enc.fibers.clone();
    past[49].first_block = u32::MAX - 1;
    let e = run(&past, 49..50, &mut p, &mut o).unwrap_err();
    assert!(e.to_string().contains("the array holds"), "{e}");
    run(&enc.fibers, 49..50, &mut p, &mut o).unwrap();
    assert_eq!(o, vec![0, enc.fibers[49].point_count as u64]);
}
