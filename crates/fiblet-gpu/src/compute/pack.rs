//! The 64-bit visibility word: how depth and segment id share one `atomicMin` target.
//!
//! Layout, most significant bit first, for a stream of N points per fiblet and
//! s = ⌈log₂ N⌉ segment bits (s = 6 for the paper's N = 60, 7 for N = 124):
//!
//! | bits        | width  | field                                                         |
//! |-------------|--------|---------------------------------------------------------------|
//! | 63..34      | 30     | depth: the IEEE-754 bits of the float32 depth in [0, 1]       |
//! | 33..s       | 34 − s | fiblet index (position of the block in the block array)       |
//! | s−1..0      | s      | segment of the fiblet: k joins point k to k + 1; k = N − 1 joins the last point to the next fiblet's first |
//!
//! Why this split:
//! - A non-negative float32 orders like its bit pattern read as an unsigned integer, and every
//!   value in [0, 1] is at most `0x3F80_0000`, below 2³⁰: its two top bits (sign and the top
//!   exponent bit) are always zero. So 30 bits hold the float32 depth *exactly*: the test in the
//!   word is the very float comparison of the mesh pipeline's D32 depth test, and the resolve
//!   pass writes the float the rasterizer computed. A 24- or 26-bit unorm depth would lose
//!   precision where float32 depth already has the least (far away, where a brain seen whole
//!   sits); more than 30 bits would buy nothing.
//! - The other 34 bits name the segment. With N = 60 that is 28 bits of fiblet index
//!   (268 M fiblets, 16 G segments: twice the 8 G segments of the largest tractogram we target)
//!   and 6 of segment. For any N, 2ˢ < 2N, so the word names 2³⁴⁻ˢ·N > 2³³ = 8.6 G segments
//!   (16 G for N = 60 or 124). Depth 32 + fiblet 26 + segment 6 would stop at 67 M fiblets
//!   (4 G segments), too few.
//! - Ties in depth go to the smaller id, so the image does not depend on thread scheduling.
//!
//! The cleared buffer holds [`EMPTY`] (all ones), above every word a segment can write.

/// Bits of the depth field.
pub const DEPTH_BITS: u32 = 30;
/// Bits shared by fiblet index and segment.
pub const ID_BITS: u32 = 64 - DEPTH_BITS;
/// The value of a pixel no segment covers.
pub const EMPTY: u64 = u64::MAX;

const DEPTH_MASK: u32 = (1 << DEPTH_BITS) - 1;

// The packing relies on this: float32 1.0 needs only 30 bits.
const _: () = assert!(1.0f32.to_bits() <= DEPTH_MASK);

/// What a visibility word names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Depth in [0, 1] (0 = near plane), exactly as rasterised.
    pub depth: f32,
    /// Index of the fiblet in the block array.
    pub fiblet: u32,
    /// Segment of the fiblet: from point `segment` to point `segment + 1`.
    pub segment: u32,
}

/// The id split for one stream (it depends on the points per fiblet only).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Packing {
    /// s: bits of the segment field.
    pub segment_bits: u32,
}

impl Packing {
    /// The split for N points per fiblet (N segments per fiblet, the join included).
    pub fn for_points_per_fiblet(n: u32) -> Packing {
        let n = n.max(2);
        Packing {
            segment_bits: 32 - (n - 1).leading_zeros(),
        }
    }

    /// Bits of the fiblet index field.
    pub fn fiblet_bits(self) -> u32 {
        ID_BITS - self.segment_bits
    }

    /// How many fiblets the word can name.
    pub fn max_fiblets(self) -> u64 {
        1 << self.fiblet_bits()
    }

    /// Packs a sample. Depth is clamped to [0, 1] like the shader does (`-0.0` becomes 0);
    /// `fiblet` and `segment` are masked to their fields (callers check [`Self::max_fiblets`]
    /// up front).
    pub fn pack(self, depth: f32, fiblet: u32, segment: u32) -> u64 {
        // clamp() keeps -0.0, whose sign bit the mask drops, as `floatBitsToUint(..) & mask`
        // does in the shader.
        let depth_bits = depth.clamp(0.0, 1.0).to_bits() & DEPTH_MASK;
        let fiblet_mask = (1u64 << self.fiblet_bits()) - 1;
        let segment_mask = (1u64 << self.segment_bits) - 1;
        (u64::from(depth_bits) << ID_BITS)
            | ((u64::from(fiblet) & fiblet_mask) << self.segment_bits)
            | (u64::from(segment) & segment_mask)
    }

    /// Unpacks a word; `None` for [`EMPTY`].
    pub fn unpack(self, word: u64) -> Option<Sample> {
        if word == EMPTY {
            return None;
        }
        let id = word & ((1u64 << ID_BITS) - 1);
        Some(Sample {
            // The shift leaves 30 bits, so the casts cannot truncate.
            depth: f32::from_bits((word >> ID_BITS) as u32),
            fiblet: (id >> self.segment_bits) as u32,
            segment: (id & ((1u64 << self.segment_bits) - 1)) as u32,
        })
    }
}

/// Depth of a word, 1.0 (the far plane, the cleared depth) for [`EMPTY`].
pub fn depth_of(word: u64) -> f32 {
    if word == EMPTY {
        1.0
    } else {
        f32::from_bits((word >> ID_BITS) as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P60: Packing = Packing { segment_bits: 6 };

    #[test]
    fn split_follows_points_per_fiblet() {
        assert_eq!(Packing::for_points_per_fiblet(60), P60);
        assert_eq!(Packing::for_points_per_fiblet(64).segment_bits, 6);
        assert_eq!(Packing::for_points_per_fiblet(124).segment_bits, 7);
        assert_eq!(Packing::for_points_per_fiblet(12).segment_bits, 4);
        assert_eq!(P60.max_fiblets(), 1 << 28);
        for n in (12..=124).step_by(4) {
            let p = Packing::for_points_per_fiblet(n);
            assert!(1u64 << p.segment_bits >= u64::from(n));
            assert!(p.max_fiblets() * u64::from(n) > 1 << 33, "N = {n}");
        }
    }

    #[test]
    fn round_trips_exactly() {
        for &d in &[0.0f32, 1e-30, 0.1, 0.5, 0.999_999_94, 1.0] {
            for &(f, s) in &[
                (0u32, 0u32),
                (1, 59),
                (123_456_789, 17),
                ((1 << 28) - 1, 63),
            ] {
                let got = P60
                    .unpack(P60.pack(d, f, s))
                    .expect("a packed sample is never EMPTY");
                assert_eq!(got.depth.to_bits(), d.to_bits());
                assert_eq!((got.fiblet, got.segment), (f, s));
                assert_eq!(depth_of(P60.pack(d, f, s)).to_bits(), d.to_bits());
            }
        }
        let p124 = Packing::for_points_per_fiblet(124);
        let got = p124
            .unpack(p124.pack(0.3, (1 << 27) - 1, 123))
            .expect("not EMPTY");
        assert_eq!((got.fiblet, got.segment), ((1 << 27) - 1, 123));
    }

    #[test]
    fn orders_by_depth_first_then_id() {
        let depths = [0.0f32, 1e-7, 0.25, 0.250_000_1, 0.7, 0.999_999_9, 1.0];
        for w in depths.windows(2) {
            // Nearer always wins, whatever the ids.
            assert!(P60.pack(w[0], (1 << 28) - 1, 63) < P60.pack(w[1], 0, 0));
        }
        assert!(P60.pack(0.5, 3, 9) < P60.pack(0.5, 4, 0));
        assert!(P60.pack(0.5, 3, 9) < P60.pack(0.5, 3, 10));
        assert!(P60.pack(1.0, (1 << 28) - 1, 63) < EMPTY);
    }

    #[test]
    fn clamps_depth_like_the_shader() {
        assert_eq!(P60.pack(-0.0, 1, 2), P60.pack(0.0, 1, 2));
        assert_eq!(P60.pack(-3.0, 1, 2), P60.pack(0.0, 1, 2));
        assert_eq!(P60.pack(7.0, 1, 2), P60.pack(1.0, 1, 2));
        assert_eq!(P60.unpack(EMPTY), None);
        assert_eq!(depth_of(EMPTY), 1.0);
    }
}
