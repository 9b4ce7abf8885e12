//! The sequential decoder behind `decode_sequential` (blocks decoded in interleaved pairs,
//! sorted by length inside a window, each frame as column vectors) against the
//! one-block-at-a-time reference (`decode_block`, the scalar loop the encoder simulates): the
//! same bits, point for point, in both modes, with fibers of mixed lengths (full blocks, tails of
//! every length, one- and two-point fibers), on one thread (output grown window by window) and
//! on two (output split by groups of fibers).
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

fn check(enc: &Encoded, offs: &[u64]) -> Result<(), TestCaseError> {
    let want = reference(enc);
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
                                       n4 in 3u16..=31, best in any::<bool>(), beam in 1u16..=2) {
        let (pts, offs) = common::tractogram_of_lengths(seed, &lens, step, turn);
        let mut params = if best { EncodeParams::best() } else { EncodeParams::paper() };
        params.points_per_fiblet = n4 * 4;
        params.irregular = Irregular::Encode;
        params.beam_width = beam;
        params.cap_search = 0;
        let enc = encode(&pts, &offs, &params).unwrap();
        check(&enc, &offs)?;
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
        check(&enc, &offs).unwrap();
    }
}
