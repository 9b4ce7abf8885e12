//! `EncodeParams::max_error`: every decoder's points within the bound, or a typed error naming
//! the streamline; without a bound (or with one that the first choice already holds) the same
//! bytes as before.
#![allow(clippy::unwrap_used)]
mod common;
use fiblet_codec::*;
use proptest::prelude::*;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [-1, 1).
    fn signed(&mut self) -> f64 {
        2.0 * self.next() - 1.0
    }
}

/// Fibers at a constant step with smooth turns up to `turn_deg`, a sharp turn (up to
/// `sharp_deg`) with probability `sharp_p` at each point, and `noise_mm` of jitter on every
/// point, spread over a box of `extent_mm` around `centre`.
#[allow(clippy::too_many_arguments)]
fn fibers(
    seed: u64,
    count: usize,
    len: std::ops::Range<usize>,
    step: f64,
    turn_deg: f64,
    sharp_deg: f64,
    sharp_p: f64,
    noise_mm: f64,
    extent_mm: f64,
    centre: f64,
) -> (Vec<[f32; 3]>, Vec<u64>) {
    let mut r = Rng(seed ^ 0x5DEE_CE66);
    let mut pts = Vec::new();
    let mut offs = vec![0u64];
    for _ in 0..count {
        let n = len.start + (r.next() * (len.end - len.start) as f64) as usize;
        let mut p = [
            centre + extent_mm * r.signed() * 0.5,
            centre + extent_mm * r.signed() * 0.5,
            centre + extent_mm * r.signed() * 0.5,
        ];
        let mut d = [r.signed(), r.signed(), r.signed() + 0.1];
        for _ in 0..n {
            pts.push([
                (p[0] + noise_mm * r.signed()) as f32,
                (p[1] + noise_mm * r.signed()) as f32,
                (p[2] + noise_mm * r.signed()) as f32,
            ]);
            let k = if r.next() < sharp_p {
                sharp_deg
            } else {
                turn_deg
            }
            .to_radians();
            let w = [r.signed(), r.signed(), r.signed()];
            d = [d[0] + k * w[0], d[1] + k * w[1], d[2] + k * w[2]];
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-12);
            d = [d[0] / l, d[1] / l, d[2] / l];
            for c in 0..3 {
                p[c] += step * d[c];
            }
        }
        offs.push(pts.len() as u64);
    }
    (pts, offs)
}

/// The largest point distance (µm) of every decoder we ship from the input: sequential,
/// f64, and the parallel-prefix order at every subgroup width.
fn worst_of_every_decoder(enc: &Encoded, pts: &[[f32; 3]], offs: &[u64]) -> f64 {
    let (seq, o) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
    assert_eq!(o, offs);
    let mut worst = common::errors_um(pts, &seq).1;
    let (f64s, _) = decode_f64(&enc.header, &enc.blocks, &enc.fibers).unwrap();
    for (a, b) in pts.iter().zip(&f64s) {
        let e = (0..3)
            .map(|k| (a[k] as f64 - b[k]).powi(2))
            .sum::<f64>()
            .sqrt()
            * 1000.0;
        worst = worst.max(e);
    }
    for w in [1u32, 2, 4, 8, 16, 32, 64, 128] {
        let (par, _) = decode_parallel_prefix(&enc.header, &enc.blocks, &enc.fibers, w).unwrap();
        worst = worst.max(common::errors_um(pts, &par).1);
    }
    worst
}

fn params(best: bool, bound: Option<f64>) -> EncodeParams {
    let mut p = if best {
        EncodeParams::best()
    } else {
        EncodeParams::paper()
    };
    p.irregular = Irregular::Encode;
    p.max_error = bound;
    p
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Sharp turns, noise, tiny and huge extents: with a bound, every decoder's every point is
    /// within it (and the report says what was checked), or the encoder names a streamline
    /// it cannot hold and a bound it reached.
    #[test]
    fn every_decoder_within_the_bound(seed in any::<u64>(), best in any::<bool>(),
                                      step in 0.05f64..1.0, sharp in 0.0f64..120.0,
                                      noise_um in 0.0f64..20.0, bound in 0.5f64..40.0,
                                      extent_exp in -1.0f64..4.5) {
        let extent = 10f64.powf(extent_exp);
        let (pts, offs) = fibers(seed, 3, 1..150, step, 4.0, sharp, 0.05, noise_um / 1000.0,
                                 extent, 0.0);
        match encode(&pts, &offs, &params(best, Some(bound))) {
            Ok(enc) => {
                let worst = worst_of_every_decoder(&enc, &pts, &offs);
                prop_assert!(worst <= bound, "decoded {worst} µm beyond the bound {bound} µm");
                prop_assert!(enc.report.max_error_um <= bound);
                prop_assert!(enc.report.checked_max_error_um <= bound);
                prop_assert!(enc.report.checked_max_error_um >= worst * (1.0 - 1e-9),
                             "checked {} < decoded {worst}", enc.report.checked_max_error_um);
            }
            Err(CodecError::MaxError { fiber, bound_um, reached_um, points_per_fiblet }) => {
                prop_assert!(fiber < offs.len() as u64 - 1);
                prop_assert_eq!(bound_um, bound);
                prop_assert!(reached_um > bound, "reached {reached_um} ≤ bound {bound}");
                prop_assert_eq!(points_per_fiblet, MIN_POINTS_PER_FIBLET);
            }
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }

    /// Near-zero extents (steps of 0.1–10 µm, boxes down to the 1 µm minimum scale): the bound
    /// holds in every decoder.
    #[test]
    fn tiny_tractograms_within_the_bound(seed in any::<u64>(), best in any::<bool>(),
                                         step_um in 0.1f64..10.0, sharp in 0.0f64..90.0,
                                         bound in 0.01f64..2.0) {
        let (pts, offs) = fibers(seed, 3, 1..100, step_um / 1000.0, 5.0, sharp, 0.05, 0.0,
                                 step_um / 1000.0, 1.0);
        match encode(&pts, &offs, &params(best, Some(bound))) {
            Ok(enc) => {
                let worst = worst_of_every_decoder(&enc, &pts, &offs);
                prop_assert!(worst <= bound, "decoded {worst} µm beyond the bound {bound} µm");
            }
            Err(CodecError::MaxError { reached_um, .. }) => prop_assert!(reached_um > bound),
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }

    /// A bound the first choice already holds changes nothing: the same header, blocks and
    /// fiber table as without a bound.
    #[test]
    fn a_loose_bound_writes_the_same_bytes(seed in any::<u64>(), best in any::<bool>(),
                                           turn in 0.0f32..25.0) {
        let (pts, offs) = common::tractogram(seed, 5, 1..200, 0.5, turn);
        let free = encode(&pts, &offs, &params(best, None)).unwrap();
        let loose = encode(&pts, &offs, &params(best, Some(1e6))).unwrap();
        prop_assert_eq!(&free.header, &loose.header);
        prop_assert!(free.blocks == loose.blocks);
        prop_assert!(free.fibers == loose.fibers);
        prop_assert_eq!(free.report.max_error_um, loose.report.max_error_um);
        prop_assert_eq!(free.report.checked_max_error_um, 0.0);
        prop_assert!(loose.report.checked_max_error_um >= loose.report.max_error_um);
    }
}

/// A bound under what the default encoding reaches is held, by other caps or shorter fiblets:
/// the feature does something.
#[test]
fn a_tight_bound_is_held_where_the_default_misses_it() {
    // sharp turns (other caps, wider searches), then smooth drift (shorter fiblets)
    for (best, sharp, part) in [(true, 30.0, 0.9), (false, 30.0, 0.9), (true, 0.0, 0.8)] {
        let (pts, offs) = fibers(7, 6, 80..200, 0.5, 6.0, sharp, 0.03, 0.0, 80.0, 0.0);
        let free = encode(&pts, &offs, &params(best, None)).unwrap();
        let free_worst = worst_of_every_decoder(&free, &pts, &offs);
        let bound = free_worst * part;
        eprintln!("best {best}: default worst {free_worst:.2} µm, bound {bound:.2} µm");
        let enc = encode(&pts, &offs, &params(best, Some(bound))).unwrap();
        let worst = worst_of_every_decoder(&enc, &pts, &offs);
        assert!(
            worst <= bound,
            "best {best}: {worst} µm beyond the bound {bound} µm (default {free_worst})"
        );
        eprintln!(
            "  held: {worst:.2} µm at N = {}, {:.3} → {:.3} bytes/point",
            enc.header.points_per_fiblet,
            free.report.bytes_per_point(),
            enc.report.bytes_per_point()
        );
        // the price is the N chosen (a shorter N can even waste less of each fiber's last
        // fiblet): the bytes are those of that N
        assert_eq!(
            enc.report.bytes,
            stream_bytes(&offs, enc.header.points_per_fiblet)
        );
    }
}

/// A huge box: the 16-bit anchor grid alone misses a 1 µm bound, even with fresh anchors:
/// a typed error naming the streamline and a bound reachable, which then holds (a streamline
/// of one point is only its anchor).
#[test]
fn an_anchor_grid_coarser_than_the_bound_is_an_error() {
    let pts = vec![[50.0f32, 50.0, 50.0], [12_345.678, 777.77, 31.3]];
    let offs = [0u64, 1, 2];
    let mut p = params(true, Some(1.0));
    // 1.5 mm between grid lines; the first point lies on one
    p.box_transform = Some(BoxTransform {
        origin_mm: [50.0, 50.0, 50.0],
        scale_mm: 1.0e5,
    });
    let err = encode(&pts, &offs, &p).unwrap_err();
    let CodecError::MaxError {
        fiber, reached_um, ..
    } = err
    else {
        panic!("expected MaxError, got {err}");
    };
    assert_eq!(fiber, 1, "{err}");
    assert!(reached_um > 1.0);
    let text = err.to_string();
    assert!(
        text.contains("streamline 1") && text.contains("reachable"),
        "{text}"
    );
    p.max_error = Some(reached_um * 1.001);
    let enc = encode(&pts, &offs, &p).unwrap();
    assert!(worst_of_every_decoder(&enc, &pts, &offs) <= reached_um * 1.001);
}

/// Bounds that are not positive numbers are parameter errors, not panics.
#[test]
fn a_bound_must_be_positive() {
    let (pts, offs) = common::tractogram(1, 2, 10..20, 0.5, 5.0);
    for b in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            encode(&pts, &offs, &params(true, Some(b))),
            Err(CodecError::Parameter(_))
        ));
    }
}
