//! fiblet-codec: compresses streamlines into fixed-size, GPU-decodable blocks ("fiblets") and
//! decodes them back, on plain slices (points in mm + offsets), with no I/O.
//!
//! The bitstream (version 1) is specified in `docs/bitstream.md`; this crate is its reference.
//!
//! ```
//! use fiblet_codec::{encode, decode_sequential, EncodeParams};
//! // one fiber of 5 points with a constant 0.5 mm step
//! let points: Vec<[f32; 3]> = (0..5).map(|i| [i as f32 * 0.5, 0.0, 0.0]).collect();
//! let offsets = [0u64, 5];
//! let enc = encode(&points, &offsets, &EncodeParams::default()).unwrap();
//! let (back, back_offsets) = decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
//! assert_eq!(back_offsets, offsets);
//! assert!((back[4][0] - 2.0).abs() < 0.01);
//! ```
//!
//! * [`encode`] measures the input (step constancy, sharpest turn), chooses the box, step and caps,
//!   and encodes in parallel over fibers (the result does not depend on the thread count).
//! * [`Encoder`] streams: the box, step policy and caps are fixed up front, then chunks of
//!   fibers are encoded one after another ([`Encoder::encode_fibers`]).
//! * [`decode_sequential`], [`decode_parallel_prefix`] (the GPU's operation order for a given
//!   subgroup width) and [`decode_f64`] (reference) decode; [`decode_block`] decodes one block;
//!   [`decode_sequential_into`] decodes a range of fibers into buffers the caller reuses (a
//!   stream larger than memory, chunk by chunk, checking only the chunk's fibers).
//! * [`Encoder::prepare_offload`] / [`Encoder::finish_offload`] let another processor (the GPU,
//!   `fiblet-gpu`'s `encode` module) run the code search of each block, one block a thread: the
//!   codec measures, checks and reports as [`Encoder::encode_fibers`] does, and the stream is
//!   the same bit for bit where that processor rounds f64 division and square root correctly
//!   ([`Encoder::run_offload_on_cpu`] is the search in Rust).
//! * Decoders are safe on untrusted input: a malformed block or table gives an error, never a
//!   panic, and no allocation is sized by an unchecked count.
#![forbid(unsafe_code)]

mod decode;
mod decode_batch;
mod encode;
mod input;
mod map;
mod offload;
mod plan;

pub use decode::{
    anchor_bounds_mm, decode_block, decode_f64, decode_parallel_prefix, decode_sequential,
    decode_sequential_into, propagate_frame, DecodeTables,
};
pub use encode::{
    encode, float32_margin_mm, paper_cap_deg, stream_bytes, worst_case_blocks, worst_case_bytes,
    Encoder,
};
pub use input::{measure, resample, step_slack_mm, FiberMeasure, InputMeasure, ResampleReport};
pub use map::{
    cap_map, cap_unmap, octa_decode, octa_encode, rotation_for_direction, rotation_table,
};
pub use offload::{
    BlockJob, OffloadChunk, OffloadResult, OffloadTables, OFFLOAD_MAX_BEAM, STATUS_OUTSIDE,
};
pub use plan::{merge_measures, plan_stream};

/// Version of the bitstream written by this crate (see `docs/bitstream.md`).
pub const FORMAT_VERSION: u16 = 1;

/// Anchors are unorm16: coordinate = q * ANCHOR_SCALE (one f32 multiply, correctly rounded on
/// CPU and in Vulkan, unlike a division).
pub const ANCHOR_SCALE: f32 = 1.0 / 65535.0;

/// The reference implementation's constant frame vector (paper mode), METHOD §7.
pub const PAPER_FRAME_VECTOR: [f32; 3] = [-0.703_023_16, 0.039_959_277, 0.710_043_45];

/// Paper-mode caps are limited below the 45.3° between [`PAPER_FRAME_VECTOR`] and the local
/// axis, where the paper's frame construction would become degenerate.
pub const PAPER_MAX_CAP_DEG: f32 = 44.0;

/// Best-mode caps (minimal-rotation frames have no degenerate direction) stop here so that the
/// closed loop keeps some forward motion.
pub const MAX_CAP_DEG: f32 = 150.0;

/// Points per fiblet: multiple of 4 in this range (124 keeps N + 1 ≤ 125 mesh vertices and the
/// count in 7 bits).
pub const MIN_POINTS_PER_FIBLET: u16 = 12;
/// See [`MIN_POINTS_PER_FIBLET`].
pub const MAX_POINTS_PER_FIBLET: u16 = 124;

/// Default cap table of best mode (degrees), indexed by the block's spare byte: geometric, 15 %
/// apart, so a block's cap is never much wider than its sharpest turn needs.
pub const BEST_CAPS_DEG: [f32; 32] = [
    2.00, 2.30, 2.64, 3.04, 3.49, 4.01, 4.61, 5.30, 6.09, 7.00, 8.05, 9.25, 10.64, 12.23, 14.06,
    16.16, 18.57, 21.34, 24.53, 28.20, 32.42, 37.26, 42.83, 49.23, 56.58, 65.04, 74.76, 85.93,
    98.77, 113.53, 130.50, 150.00,
];

/// Default radial compander exponent of best mode (1.0 = off).
pub const BEST_COMPANDER_GAMMA: f32 = 1.5;

/// Which coding tools a stream uses; recorded in the header.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Mode {
    /// The paper: one cap, reference frames built with [`PAPER_FRAME_VECTOR`], greedy closed loop.
    Paper = 0,
    /// Per-fiblet caps, radial compander, minimal-rotation frames, per-fiber step, beam search.
    #[default]
    Best = 1,
}

impl Mode {
    /// The byte stored in the header.
    pub fn to_byte(self) -> u8 {
        self as u8
    }
    /// `paper` or `best`, as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Paper => "paper",
            Mode::Best => "best",
        }
    }
    /// Parses the header byte.
    pub fn from_byte(b: u8) -> Result<Mode, CodecError> {
        match b {
            0 => Ok(Mode::Paper),
            1 => Ok(Mode::Best),
            other => Err(CodecError::Unsupported(format!(
                "mode byte {other} (this build knows 0 = paper, 1 = best); upgrade fiblet-codec"
            ))),
        }
    }
}

/// The isotropic box: mm = origin_mm + scale_mm * unit, with unit in [0,1]³.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxTransform {
    pub origin_mm: [f32; 3],
    /// Millimetres per box unit (the largest extent, one factor for all axes so δ stays one length).
    pub scale_mm: f32,
}

impl BoxTransform {
    /// The box of `points` as the reference chooses it: bbox centre at 0.5, one scale = the
    /// largest extent (a small margin keeps the extreme points inside after rounding).
    pub fn around(points: &[[f32; 3]]) -> BoxTransform {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points {
            for k in 0..3 {
                // plain comparisons (f64::min/max also handle NaN, excluded here); they may
                // keep a zero of the other sign, which changes neither the extent nor the centre
                let v = p[k] as f64;
                if v.is_finite() {
                    if v < lo[k] {
                        lo[k] = v;
                    }
                    if v > hi[k] {
                        hi[k] = v;
                    }
                }
            }
        }
        if lo[0] > hi[0] {
            return BoxTransform {
                origin_mm: [0.0; 3],
                scale_mm: 1.0,
            };
        }
        let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f64, f64::max);
        // a degenerate (single point) tractogram still needs a positive scale
        let scale = (extent * (1.0 + 1e-6)).max(1e-3);
        let mut origin = [0.0f32; 3];
        for k in 0..3 {
            origin[k] = ((lo[k] + hi[k]) * 0.5 - scale * 0.5) as f32;
        }
        BoxTransform {
            origin_mm: origin,
            scale_mm: scale as f32,
        }
    }
}

/// How the step δ is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepChoice {
    /// One δ for the whole stream: measured (mean segment length) by [`encode`].
    Global,
    /// One δ for the whole stream, given in mm.
    Fixed(f32),
    /// Each fiber's own mean segment length, stored in its [`FiberEntry`] (best mode default).
    PerFiber,
}

/// What to do with a fiber whose step is not constant (beyond `step_tolerance`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Irregular {
    /// Refuse the input with [`CodecError::StepNotConstant`] naming the worst streamline.
    #[default]
    Refuse,
    /// Encode anyway; the fiber is flagged and its (larger) error is reported.
    Encode,
}

/// Parameters of [`encode`]; [`Default`] is best mode.
#[derive(Clone, Debug, PartialEq)]
pub struct EncodeParams {
    pub mode: Mode,
    /// N, a multiple of 4 in 12..=124 (the paper: 60).
    pub points_per_fiblet: u16,
    /// `None` chooses per mode: paper `Global`, best `PerFiber`.
    pub step: Option<StepChoice>,
    /// Allowed relative spread (max − min) / mean of a fiber's segment lengths, beyond what
    /// the coordinates' precision explains (see [`EncodeParams::coordinate_precision_mm`]).
    pub step_tolerance: f32,
    /// How far (mm) each input coordinate may be from the point it stands for: half the
    /// spacing of the grid it was rounded to (float16 positions; a decoded `.fiblet`'s
    /// anchors and error). The step check lets each segment length be off by
    /// 2·√3 times this, plus the same for this codec's own anchor grid; 0 for float32 data.
    pub coordinate_precision_mm: f32,
    pub irregular: Irregular,
    /// Best mode: partial code sequences kept by the beam search (1 = greedy).
    pub beam_width: u16,
    /// Best mode: radial compander exponent γ ≥ 1 (1 = off).
    pub compander_gamma: f32,
    /// Best mode: choose a cap per fiblet from [`BEST_CAPS_DEG`] (off: one cap from the data).
    pub per_fiblet_caps: bool,
    /// Best mode: also try this many smaller and this many larger caps per fiblet and keep the
    /// best (costs encode time).
    pub cap_search: u8,
    /// `None`: [`BoxTransform::around`] the points.
    pub box_transform: Option<BoxTransform>,
    /// A guaranteed bound (µm) on the distance from every decoded point to its input point,
    /// for every decoder order (sequential, f64, parallel-prefix at every subgroup width, with
    /// [`float32_margin_mm`] for the GPU's own rounding). `None` (the default) writes exactly
    /// the stream of earlier versions. Where a block cannot hold the bound, every cap is tried
    /// with a search that refuses any point beyond it; where none holds it, the stream is
    /// encoded again with shorter fiblets (fresh anchors more often); where not even
    /// [`MIN_POINTS_PER_FIBLET`] holds it, [`CodecError::MaxError`] names the streamline.
    pub max_error: Option<f64>,
}

impl Default for EncodeParams {
    fn default() -> Self {
        EncodeParams::best()
    }
}

impl EncodeParams {
    /// The paper's settings (N = 60, one cap from the sharpest turn, one step).
    pub fn paper() -> Self {
        EncodeParams {
            mode: Mode::Paper,
            points_per_fiblet: 60,
            step: None,
            step_tolerance: 0.02,
            coordinate_precision_mm: 0.0,
            irregular: Irregular::Refuse,
            beam_width: 1,
            compander_gamma: 1.0,
            per_fiblet_caps: false,
            cap_search: 0,
            box_transform: None,
            max_error: None,
        }
    }
    /// Best mode defaults.
    pub fn best() -> Self {
        EncodeParams {
            mode: Mode::Best,
            points_per_fiblet: 60,
            step: None,
            step_tolerance: 0.02,
            coordinate_precision_mm: 0.0,
            irregular: Irregular::Refuse,
            beam_width: 4,
            compander_gamma: BEST_COMPANDER_GAMMA,
            per_fiblet_caps: true,
            cap_search: 1,
            box_transform: None,
            max_error: None,
        }
    }
    /// Best mode with a narrower search: beam 2, no cap search (the cap of each fiblet from
    /// its own sharpest turn, wider only where a code clamps). About 4–6× faster to encode than
    /// [`EncodeParams::best`], at 1.05–1.12× its mean error and 1.11–1.50× its max on the peer
    /// files (BENCHMARKS.md); the same bitstream (the decoder does not know the difference).
    pub fn best_fast() -> Self {
        EncodeParams {
            beam_width: 2,
            cap_search: 0,
            ..EncodeParams::best()
        }
    }
}

/// Parameters of the streaming [`Encoder`]: everything decided up front.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamParams {
    pub mode: Mode,
    pub points_per_fiblet: u16,
    pub box_transform: BoxTransform,
    /// `Fixed(mm)` or `PerFiber` (`Global` is refused: a stream cannot measure ahead).
    pub step: StepChoice,
    /// Cap table in degrees: paper one entry (see [`paper_cap_deg`]); best up to 128 entries.
    pub caps_deg: Vec<f32>,
    pub compander_gamma: f32,
    /// Best mode: pick the cap per fiblet (else always index 0).
    pub per_fiblet_caps: bool,
    /// See [`EncodeParams::cap_search`].
    pub cap_search: u8,
    pub beam_width: u16,
    pub step_tolerance: f32,
    pub irregular: Irregular,
    /// See [`EncodeParams::max_error`] (µm); the streaming encoder returns
    /// [`CodecError::MaxError`] for a chunk it cannot hold at this N (the caller chooses a
    /// shorter N and starts again, as [`encode`] does).
    pub max_error: Option<f64>,
}

impl StreamParams {
    /// Paper mode with a cap for `max_turn_deg` (the tracker's angle limit) at step `step_mm`.
    pub fn paper(box_transform: BoxTransform, step_mm: f32, max_turn_deg: f32) -> Self {
        StreamParams {
            mode: Mode::Paper,
            points_per_fiblet: 60,
            box_transform,
            step: StepChoice::Fixed(step_mm),
            caps_deg: vec![paper_cap_deg(max_turn_deg, step_mm, box_transform.scale_mm)],
            compander_gamma: 1.0,
            per_fiblet_caps: false,
            cap_search: 0,
            beam_width: 1,
            step_tolerance: 0.02,
            irregular: Irregular::Refuse,
            max_error: None,
        }
    }
    /// Best mode defaults: per-fiber step, per-fiblet caps from [`BEST_CAPS_DEG`].
    pub fn best(box_transform: BoxTransform) -> Self {
        StreamParams {
            mode: Mode::Best,
            points_per_fiblet: 60,
            box_transform,
            step: StepChoice::PerFiber,
            caps_deg: BEST_CAPS_DEG.to_vec(),
            compander_gamma: BEST_COMPANDER_GAMMA,
            per_fiblet_caps: true,
            cap_search: 1,
            beam_width: 4,
            step_tolerance: 0.02,
            irregular: Irregular::Refuse,
            max_error: None,
        }
    }
}

/// Everything a decoder (CPU or GPU) needs besides the blocks and the fiber table.
/// Serialized by [`StreamHeader::to_bytes`] (the `.fiblet` container embeds those bytes).
#[derive(Clone, Debug, PartialEq)]
pub struct StreamHeader {
    pub version: u16,
    pub mode: Mode,
    pub points_per_fiblet: u16,
    /// 4 + N/4 words (19 for N = 60).
    pub block_words: u16,
    pub box_transform: BoxTransform,
    /// Global δ in box units (paper mode; every fiber entry repeats it). Best: 0 when per fiber.
    pub step: f32,
    /// Cap angles in degrees; the rotation table of each is derived (see [`rotation_table`]).
    pub caps_deg: Vec<f32>,
    pub compander_gamma: f32,
    pub fiber_count: u64,
    pub block_count: u64,
    pub point_count: u64,
}

/// Size of [`StreamHeader::to_bytes`] without the cap table.
pub const HEADER_FIXED_BYTES: usize = 64;
const HEADER_MAGIC: [u8; 4] = *b"FBLC";

impl StreamHeader {
    /// Little-endian bytes: see `docs/bitstream.md` §Header.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER_FIXED_BYTES + 4 * self.caps_deg.len());
        b.extend_from_slice(&HEADER_MAGIC);
        b.extend_from_slice(&self.version.to_le_bytes());
        b.push(self.mode.to_byte());
        b.push(self.caps_deg.len() as u8);
        b.extend_from_slice(&self.points_per_fiblet.to_le_bytes());
        b.extend_from_slice(&self.block_words.to_le_bytes());
        for v in self.box_transform.origin_mm {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&self.box_transform.scale_mm.to_le_bytes());
        b.extend_from_slice(&self.step.to_le_bytes());
        b.extend_from_slice(&self.compander_gamma.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&self.fiber_count.to_le_bytes());
        b.extend_from_slice(&self.block_count.to_le_bytes());
        b.extend_from_slice(&self.point_count.to_le_bytes());
        for c in &self.caps_deg {
            b.extend_from_slice(&c.to_le_bytes());
        }
        b
    }

    /// Parses and validates [`StreamHeader::to_bytes`]; returns the header and the bytes used.
    pub fn from_bytes(bytes: &[u8]) -> Result<(StreamHeader, usize), CodecError> {
        if bytes.len() < HEADER_FIXED_BYTES {
            return Err(CodecError::Format {
                offset: bytes.len() as u64,
                what: format!(
                    "header truncated: {} of {HEADER_FIXED_BYTES} bytes",
                    bytes.len()
                ),
            });
        }
        if bytes[0..4] != HEADER_MAGIC {
            return Err(CodecError::Format {
                offset: 0,
                what: "not a fiblet stream header (magic FBLC missing)".into(),
            });
        }
        let u16_at = |o: usize| u16::from_le_bytes([bytes[o], bytes[o + 1]]);
        let f32_at =
            |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let u64_at = |o: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&bytes[o..o + 8]);
            u64::from_le_bytes(a)
        };
        let version = u16_at(4);
        if version != FORMAT_VERSION {
            return Err(CodecError::Unsupported(format!(
                "bitstream version {version}; this build reads version {FORMAT_VERSION}"
            )));
        }
        let mode = Mode::from_byte(bytes[6])?;
        let ncaps = bytes[7] as usize;
        let need = HEADER_FIXED_BYTES + 4 * ncaps;
        if bytes.len() < need {
            return Err(CodecError::Format {
                offset: bytes.len() as u64,
                what: format!(
                    "header cap table truncated: {} of {need} bytes",
                    bytes.len()
                ),
            });
        }
        let caps_deg = (0..ncaps)
            .map(|i| f32_at(HEADER_FIXED_BYTES + 4 * i))
            .collect();
        let h = StreamHeader {
            version,
            mode,
            points_per_fiblet: u16_at(8),
            block_words: u16_at(10),
            box_transform: BoxTransform {
                origin_mm: [f32_at(12), f32_at(16), f32_at(20)],
                scale_mm: f32_at(24),
            },
            step: f32_at(28),
            compander_gamma: f32_at(32),
            fiber_count: u64_at(40),
            block_count: u64_at(48),
            point_count: u64_at(56),
            caps_deg,
        };
        h.validate()?;
        Ok((h, need))
    }

    /// Checks the claims a decoder relies on.
    pub fn validate(&self) -> Result<(), CodecError> {
        check_points_per_fiblet(self.points_per_fiblet)?;
        let bad = |what: String| Err(CodecError::Format { offset: 0, what });
        if self.block_words != block_words(self.points_per_fiblet) {
            return bad(format!(
                "block_words {} does not match N = {} (expected {})",
                self.block_words,
                self.points_per_fiblet,
                block_words(self.points_per_fiblet)
            ));
        }
        if self.caps_deg.is_empty() || self.caps_deg.len() > 128 {
            return bad(format!("{} caps (1..=128 allowed)", self.caps_deg.len()));
        }
        let max_cap = if self.mode == Mode::Paper {
            PAPER_MAX_CAP_DEG
        } else {
            MAX_CAP_DEG
        };
        for &c in &self.caps_deg {
            if !(c > 0.0 && c <= max_cap) {
                return bad(format!("cap {c}° outside (0, {max_cap}]"));
            }
        }
        if !(self.compander_gamma >= 1.0 && self.compander_gamma <= 4.0) {
            return bad(format!(
                "compander γ {} outside [1, 4]",
                self.compander_gamma
            ));
        }
        let s = self.box_transform.scale_mm;
        if !(s.is_finite() && s > 0.0 && self.box_transform.origin_mm.iter().all(|v| v.is_finite()))
        {
            return bad("box transform not finite / scale not positive".into());
        }
        if !self.step.is_finite() || self.step < 0.0 {
            return bad(format!("step {} not finite and ≥ 0", self.step));
        }
        Ok(())
    }

    /// Bytes of one block.
    pub fn block_bytes(&self) -> usize {
        4 * self.block_words as usize
    }
}

/// Words per block for N points per fiblet: 3 anchor words, fiber id, then bytes
/// meta, spare and N − 2 codes.
pub fn block_words(points_per_fiblet: u16) -> u16 {
    4 + points_per_fiblet / 4
}

pub(crate) fn check_points_per_fiblet(n: u16) -> Result<(), CodecError> {
    if !n.is_multiple_of(4) || !(MIN_POINTS_PER_FIBLET..=MAX_POINTS_PER_FIBLET).contains(&n) {
        return Err(CodecError::Parameter(format!(
            "points per fiblet {n}: use a multiple of 4 from {MIN_POINTS_PER_FIBLET} to \
             {MAX_POINTS_PER_FIBLET} (the paper uses 60)"
        )));
    }
    Ok(())
}

/// One entry of the per-fiber table (fiber id = index). 16 bytes, plain little-endian fields.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FiberEntry {
    /// Index of the fiber's first block in the block array.
    pub first_block: u32,
    /// Points of the fiber; its blocks are ceil(point_count / N).
    pub point_count: u32,
    /// δ in box units used by this fiber's blocks.
    pub step: f32,
    /// [`fiber_flags`] bits: what the encoder noticed about this fiber.
    pub flags: u32,
}

/// Bits of [`FiberEntry::flags`].
pub mod fiber_flags {
    /// Segment lengths spread beyond the tolerance (encoded anyway on request).
    pub const IRREGULAR_STEP: u32 = 1;
    /// Some code was clamped to the cap (a turn sharper than the cap, e.g. a U-turn).
    pub const CLAMPED: u32 = 2;
    /// Fewer than 2 points, or zero-length segments.
    pub const DEGENERATE: u32 = 4;
    /// Some point lay outside the box and was clamped to it.
    pub const OUTSIDE_BOX: u32 = 8;
}

/// Size of one [`FiberEntry`] in bytes.
pub const FIBER_ENTRY_BYTES: usize = 16;

impl FiberEntry {
    /// Little-endian bytes.
    pub fn to_bytes(&self) -> [u8; FIBER_ENTRY_BYTES] {
        let mut b = [0u8; FIBER_ENTRY_BYTES];
        b[0..4].copy_from_slice(&self.first_block.to_le_bytes());
        b[4..8].copy_from_slice(&self.point_count.to_le_bytes());
        b[8..12].copy_from_slice(&self.step.to_le_bytes());
        b[12..16].copy_from_slice(&self.flags.to_le_bytes());
        b
    }
    /// Parses [`FiberEntry::to_bytes`].
    pub fn from_bytes(b: &[u8; FIBER_ENTRY_BYTES]) -> FiberEntry {
        let w = |o: usize| [b[o], b[o + 1], b[o + 2], b[o + 3]];
        FiberEntry {
            first_block: u32::from_le_bytes(w(0)),
            point_count: u32::from_le_bytes(w(4)),
            step: f32::from_le_bytes(w(8)),
            flags: u32::from_le_bytes(w(12)),
        }
    }
    /// Blocks of this fiber for `points_per_fiblet` N.
    pub fn block_count(&self, points_per_fiblet: u16) -> u32 {
        self.point_count.div_ceil(points_per_fiblet as u32)
    }
}

/// An issue the encoder noticed about one fiber.
#[derive(Clone, Debug, PartialEq)]
pub struct FiberIssue {
    pub fiber: u64,
    /// [`fiber_flags`] bits.
    pub flags: u32,
}

/// Error histogram bin width (µm) used for the p99 estimate.
pub const ERROR_BIN_UM: f64 = 0.05;
const ERROR_BINS: usize = 20_000;

/// What the encoder measured: sizes and the exact error of the sequential decode.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct EncodeReport {
    pub fibers: u64,
    pub points: u64,
    pub blocks: u64,
    /// Blocks + fiber table.
    pub bytes: u64,
    pub sum_error_um: f64,
    pub max_error_um: f64,
    /// Fiber holding the largest error.
    pub worst_fiber: u64,
    /// Histogram of point errors, [`ERROR_BIN_UM`] wide bins (last bin: everything above).
    pub error_histogram: Vec<u64>,
    pub clamped_codes: u64,
    /// Flagged fibers (the first 1000; `flagged_count` counts all).
    pub flagged: Vec<FiberIssue>,
    pub flagged_count: u64,
    /// With a bound ([`EncodeParams::max_error`]): the largest error (µm) over every decoder
    /// order the encoder checked, margin included (≤ the bound); 0 without one.
    pub checked_max_error_um: f64,
}

impl EncodeReport {
    pub fn mean_error_um(&self) -> f64 {
        if self.points == 0 {
            0.0
        } else {
            self.sum_error_um / self.points as f64
        }
    }
    /// 99th percentile of point errors: the upper edge of its histogram bin, clamped to the
    /// exact max (a bin's edge can lie above every error in it).
    pub fn p99_error_um(&self) -> f64 {
        quantile_from_histogram(&self.error_histogram, 0.99).min(self.max_error_um)
    }
    pub fn bytes_per_point(&self) -> f64 {
        if self.points == 0 {
            0.0
        } else {
            self.bytes as f64 / self.points as f64
        }
    }
    pub(crate) fn record_error(&mut self, e_um: f64, fiber: u64) {
        if self.error_histogram.is_empty() {
            self.error_histogram = vec![0; ERROR_BINS];
        }
        self.sum_error_um += e_um;
        if e_um > self.max_error_um {
            self.max_error_um = e_um;
            self.worst_fiber = fiber;
        }
        let bin = ((e_um / ERROR_BIN_UM) as usize).min(ERROR_BINS - 1);
        self.error_histogram[bin] += 1;
    }
    pub(crate) fn flag(&mut self, fiber: u64, flags: u32) {
        if flags != 0 {
            self.flagged_count += 1;
            if self.flagged.len() < 1000 {
                self.flagged.push(FiberIssue { fiber, flags });
            }
        }
    }
    /// Adds a later chunk's report (order matters only for ties of the worst fiber).
    pub fn merge(&mut self, other: &EncodeReport) {
        self.fibers += other.fibers;
        self.points += other.points;
        self.blocks += other.blocks;
        self.bytes += other.bytes;
        self.sum_error_um += other.sum_error_um;
        if other.max_error_um > self.max_error_um {
            self.max_error_um = other.max_error_um;
            self.worst_fiber = other.worst_fiber;
        }
        if !other.error_histogram.is_empty() {
            if self.error_histogram.is_empty() {
                self.error_histogram = vec![0; ERROR_BINS];
            }
            for (a, b) in self.error_histogram.iter_mut().zip(&other.error_histogram) {
                *a += b;
            }
        }
        self.clamped_codes += other.clamped_codes;
        self.checked_max_error_um = self.checked_max_error_um.max(other.checked_max_error_um);
        self.flagged_count += other.flagged_count;
        for f in &other.flagged {
            if self.flagged.len() < 1000 {
                self.flagged.push(f.clone());
            }
        }
    }
}

pub(crate) fn quantile_from_histogram(h: &[u64], q: f64) -> f64 {
    let total: u64 = h.iter().sum();
    if total == 0 {
        return 0.0;
    }
    let target = (q * total as f64).ceil() as u64;
    let mut acc = 0u64;
    for (i, c) in h.iter().enumerate() {
        acc += c;
        if acc >= target {
            return (i + 1) as f64 * ERROR_BIN_UM;
        }
    }
    h.len() as f64 * ERROR_BIN_UM
}

/// A whole encoded tractogram.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoded {
    pub header: StreamHeader,
    /// The block array exactly as the GPU reads it: `header.block_words` little-endian u32 words
    /// per block, blocks of one fiber consecutive, fibers in id order.
    pub blocks: Vec<u32>,
    /// Per-fiber table, indexed by fiber id.
    pub fibers: Vec<FiberEntry>,
    pub report: EncodeReport,
}

/// One chunk from [`Encoder::encode_fibers`]: append `blocks` and `fibers` to the stream.
#[derive(Clone, Debug, PartialEq)]
pub struct EncodedChunk {
    /// First fiber id of this chunk.
    pub first_fiber: u64,
    pub blocks: Vec<u32>,
    /// Entries with `first_block` already absolute in the whole stream.
    pub fibers: Vec<FiberEntry>,
    pub report: EncodeReport,
}

/// Errors; each message says what to do.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CodecError {
    /// The caller passed parameters that cannot work.
    #[error("invalid parameter: {0}")]
    Parameter(String),
    /// The points/offsets slices disagree.
    #[error("invalid input: {0}")]
    Input(String),
    /// A streamline's step is not constant; the worst one is named.
    #[error(
        "streamline {fiber} has segment lengths from {min_mm} to {max_mm} mm (spread {spread:.3} > \
         tolerance {tolerance}, beyond the coordinates' precision); the codec needs a constant \
         step: resample to one step, or encode anyway (larger error, reported)"
    )]
    StepNotConstant {
        fiber: u64,
        min_mm: f32,
        max_mm: f32,
        spread: f32,
        tolerance: f32,
    },
    /// Paper mode needs one step for all fibers.
    #[error(
        "paper mode needs one step for the whole tractogram, but streamline {fiber} has step \
         {fiber_step_mm} mm against {global_step_mm} mm; use best mode (per-fiber step) or resample"
    )]
    MixedSteps {
        fiber: u64,
        fiber_step_mm: f32,
        global_step_mm: f32,
    },
    /// Malformed encoded data.
    #[error("malformed fiblet data at {offset}: {what}")]
    Format { offset: u64, what: String },
    /// A size limit of the bitstream was exceeded.
    #[error("limit exceeded: {0}")]
    Limit(String),
    /// A feature this build does not know.
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// A streamline whose points cannot all be held within the bound at this N (with
    /// [`EncodeParams::max_error`]); `reached_um` is the smallest worst error the encoder found
    /// for its failing fiblet, a bound that would have held there.
    #[error(
        "streamline {fiber}: no code sequence holds every point within {bound_um} µm at \
         {points_per_fiblet} points per fiblet (fresh anchors every {points_per_fiblet} points; \
         the closest reached is {reached_um:.3} µm){hint}",
        hint = if *points_per_fiblet <= MIN_POINTS_PER_FIBLET {
            format!(": the bound reachable is about {:.3} µm, ask for that or more", reached_um)
        } else {
            String::new()
        }
    )]
    MaxError {
        fiber: u64,
        bound_um: f64,
        reached_um: f64,
        points_per_fiblet: u16,
    },
}

/// Checks points/offsets consistency: offsets has fibers + 1 entries, starts at 0, is
/// non-decreasing and ends at points.len().
pub(crate) fn check_offsets(points: &[[f32; 3]], offsets: &[u64]) -> Result<(), CodecError> {
    if offsets.is_empty() {
        return Err(CodecError::Input(
            "offsets is empty; it needs fibers + 1 entries starting at 0 (use [0] for no fibers)"
                .into(),
        ));
    }
    if offsets[0] != 0 {
        return Err(CodecError::Input(format!(
            "offsets[0] = {}, must be 0",
            offsets[0]
        )));
    }
    for (i, w) in offsets.windows(2).enumerate() {
        if w[1] < w[0] {
            return Err(CodecError::Input(format!(
                "offsets decrease at fiber {i} ({} then {}); offsets must be non-decreasing",
                w[0], w[1]
            )));
        }
    }
    let last = offsets[offsets.len() - 1];
    if last != points.len() as u64 {
        return Err(CodecError::Input(format!(
            "offsets end at {last} but there are {} points",
            points.len()
        )));
    }
    Ok(())
}
