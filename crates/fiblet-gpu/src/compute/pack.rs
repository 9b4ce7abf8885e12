//! The 64-bit visibility word: how depth and segment id share one `atomicMin` target.
//!
//! Layout, most significant bit first:
//!
//! | bits   | width | field                                                        |
//! |--------|-------|--------------------------------------------------------------|
//! | 63..34 | 30    | depth: the IEEE-754 bits of the float32 depth in [0, 1]       |
//! | 33..6  | 28    | fiblet index (position of the block in the block array)       |
//! | 5..0   | 6     | segment within the fiblet (0..=59; the last one joins the next fiblet) |
//!
//! Why this split:
//! - A non-negative float32 orders like its bit pattern read as an unsigned integer, and every
//!   value in [0, 1] is at most `0x3F80_0000`, below 2³⁰: its two top bits (sign and the top
//!   exponent bit) are always zero. So 30 bits hold the float32 depth *exactly*: the depth test in
//!   the word is the float comparison the mesh pipeline's D32 depth test does, and the resolve pass
//!   writes the very float the rasterizer computed. A 24- or 26-bit unorm depth would lose
//!   precision at the far end, where float32 depth already has the least.
//! - 28 bits of fiblet index name 268 M fiblets, 16 G segments at 60 per fiblet: twice the 8 G
//!   segments of the largest tractogram we target. Depth 32 + fiblet 26 would stop at 67 M
//!   fiblets (4 G segments), too few.
//! - 6 bits name a segment of a 60-point fiblet (59 inner segments plus the join to the next
//!   fiblet's first point), so the resolve pass can recompute that segment's tangent.
//! - Ties in depth go to the smaller id, so the image does not depend on thread scheduling.
//!
//! The cleared buffer holds [`EMPTY`] (all ones), above every word a segment can write.

/// Bits of the depth field.
pub const DEPTH_BITS: u32 = 30;
/// Bits of the fiblet index field.
pub const FIBLET_BITS: u32 = 28;
/// Bits of the segment-within-fiblet field.
pub const SEGMENT_BITS: u32 = 6;
/// The most fiblets a compute-rasterised tractogram may hold.
pub const MAX_FIBLETS: u64 = 1 << FIBLET_BITS;
/// The value of a pixel no segment covers.
pub const EMPTY: u64 = u64::MAX;

const DEPTH_SHIFT: u32 = FIBLET_BITS + SEGMENT_BITS;
const FIBLET_MASK: u64 = (1 << FIBLET_BITS) - 1;
const SEGMENT_MASK: u64 = (1 << SEGMENT_BITS) - 1;
const DEPTH_MASK: u32 = (1 << DEPTH_BITS) - 1;

// The packing relies on this: float32 1.0 needs only 30 bits.
const _: () = assert!(1.0f32.to_bits() <= DEPTH_MASK);
const _: () = assert!(DEPTH_BITS + FIBLET_BITS + SEGMENT_BITS == 64);

/// What a visibility word names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Depth in [0, 1] (0 = near plane), exactly as rasterised.
    pub depth: f32,
    /// Index of the fiblet in the block array.
    pub fiblet: u32,
    /// Segment within the fiblet: from point `segment` to point `segment + 1`.
    pub segment: u32,
}

/// Packs a sample. Depth is clamped to [0, 1] (the same clamp as the shader: `-0.0` becomes 0);
/// `fiblet` and `segment` are masked to their fields (callers check [`MAX_FIBLETS`] up front).
pub fn pack(depth: f32, fiblet: u32, segment: u32) -> u64 {
    // clamp() keeps -0.0, whose sign bit the mask then drops, as GLSL's floatBitsToUint & mask does.
    let depth_bits = depth.clamp(0.0, 1.0).to_bits() & DEPTH_MASK;
    (u64::from(depth_bits) << DEPTH_SHIFT)
        | ((u64::from(fiblet) & FIBLET_MASK) << SEGMENT_BITS)
        | (u64::from(segment) & SEGMENT_MASK)
}

/// Unpacks a word; `None` for [`EMPTY`].
pub fn unpack(word: u64) -> Option<Sample> {
    if word == EMPTY {
        return None;
    }
    Some(Sample {
        // The shift leaves 30 bits, so the cast cannot truncate.
        depth: f32::from_bits((word >> DEPTH_SHIFT) as u32),
        fiblet: ((word >> SEGMENT_BITS) & FIBLET_MASK) as u32,
        segment: (word & SEGMENT_MASK) as u32,
    })
}

/// Depth of a word, 1.0 (the far plane, the cleared depth) for [`EMPTY`].
pub fn depth_of(word: u64) -> f32 {
    unpack(word).map_or(1.0, |s| s.depth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_exactly() {
        for &d in &[0.0f32, 1e-30, 0.1, 0.5, 0.999_999_94, 1.0] {
            for &(f, s) in &[(0u32, 0u32), (1, 59), (123_456_789, 17), ((1 << 28) - 1, 63)] {
                let got = unpack(pack(d, f, s)).expect("a packed sample is never EMPTY");
                assert_eq!(got.depth.to_bits(), d.to_bits());
                assert_eq!((got.fiblet, got.segment), (f, s));
            }
        }
    }

    #[test]
    fn orders_by_depth_first_then_id() {
        let depths = [0.0f32, 1e-7, 0.25, 0.2500001, 0.7, 0.9999999, 1.0];
        for w in depths.windows(2) {
            // Nearer always wins, whatever the ids.
            assert!(pack(w[0], (1 << 28) - 1, 63) < pack(w[1], 0, 0));
        }
        assert!(pack(0.5, 3, 9) < pack(0.5, 4, 0));
        assert!(pack(0.5, 3, 9) < pack(0.5, 3, 10));
        assert!(pack(1.0, (1 << 28) - 1, 63) < EMPTY);
    }

    #[test]
    fn clamps_depth_like_the_shader() {
        assert_eq!(pack(-0.0, 1, 2), pack(0.0, 1, 2));
        assert_eq!(pack(-3.0, 1, 2), pack(0.0, 1, 2));
        assert_eq!(pack(7.0, 1, 2), pack(1.0, 1, 2));
        assert_eq!(unpack(EMPTY), None);
        assert_eq!(depth_of(EMPTY), 1.0);
    }
}
