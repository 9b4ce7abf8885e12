//! Synthetic, brain-like tractograms at any scale, made where they are used.
//!
//! Benchmarks need the paper's scale (3 M fibers / 2.6 G segments at 0.1 mm, 10 M / 8.1 G) on a
//! machine that can receive only a few MiB from us, so the data is generated, not shipped. The
//! generator is pure (no I/O) and deterministic: fiber `i` depends only on `(seed, i)` through a
//! counter-based random stream, so the output is the same bytes whatever the thread count or the
//! chunking.
//!
//! What the fibers look like: a brain-sized ellipsoid (140 × 170 × 120 mm, RAS+ millimetres,
//! centred on the origin, see [`envelope`]) holding several bundles that follow smooth fields:
//! corpus-callosum-like arcs between the hemispheres, long anterior–posterior association bundles
//! (superior and inferior longitudinal, cingulum) and projection bundles fanning upward from the
//! brainstem. Every fiber has a constant step δ (computed in `f64`, each segment exactly δ before
//! rounding to `f32`), turning angles bounded by the maximum angle (with a margin for the `f32`
//! rounding), and a length in [20, 200] mm. [`Preset::Ifod`] jitters every step within the bound
//! like a probabilistic tracker; [`Preset::SdStream`] follows the field smoothly.
//!
//! ```
//! use fiblet_synth::{generate_range, SynthParams};
//! let params = SynthParams::new(100, 0.5);
//! let chunk = generate_range(&params, 0..100).unwrap();
//! assert_eq!(chunk.offsets.len(), 101); // one start per fiber plus the end
//! // Streaming at scale: chunks generated in parallel, handed over in order.
//! let mut points = 0usize;
//! fiblet_synth::for_each_chunk_ordered(
//!     &params,
//!     32,
//!     |chunk| Ok::<_, fiblet_synth::SynthError>(chunk.points.len()),
//!     |n| {
//!         points += n;
//!         Ok(())
//!     },
//! )
//! .unwrap();
//! assert_eq!(points, chunk.points.len());
//! ```
#![forbid(unsafe_code)]

use std::ops::Range;

/// The thread pool this crate runs on, re-exported so callers can size it (`ThreadPoolBuilder`)
/// without depending on rayon themselves.
pub use rayon;

use rayon::prelude::*;

/// Why a request cannot be generated.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SynthError {
    #[error("invalid synthesis parameters: {0}")]
    InvalidParams(String),
}

/// How fibers move between steps, named after the MRtrix3 trackers they imitate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Preset {
    /// Probabilistic: each step takes a random direction around the field, within the bound.
    #[default]
    Ifod,
    /// Deterministic streamlines: each step follows the field smoothly.
    SdStream,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Ifod => "ifod",
            Preset::SdStream => "sdstream",
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "ifod" | "ifod1" | "ifod2" => Ok(Preset::Ifod),
            "sdstream" | "sd_stream" => Ok(Preset::SdStream),
            _ => Err(SynthError::InvalidParams(format!(
                "unknown preset {s:?} (expected ifod or sdstream)"
            ))),
        }
    }
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthParams {
    /// Number of fibers (ids 0..fibers). At most `u32::MAX`, since fiber ids are 32-bit downstream.
    pub fibers: u64,
    /// Constant step δ between consecutive points, in millimetres, in (0, 2].
    pub step_mm: f64,
    /// Bound on the angle between consecutive segments, in degrees, in (0, 90].
    pub max_angle_deg: f64,
    pub preset: Preset,
    pub seed: u64,
}

/// Shortest and longest fiber, in millimetres.
pub const MIN_LENGTH_MM: f64 = 20.0;
pub const MAX_LENGTH_MM: f64 = 200.0;
/// Largest accepted step: above it the [`MIN_LENGTH_MM`] guarantee (which relies on seeds lying
/// at least 15 mm from the envelope) no longer holds.
pub const MAX_STEP_MM: f64 = 2.0;
/// Mean fiber length of the paper's tractograms (500 k fibers ≈ 0.43 G segments at 0.1 mm,
/// 3 M ≈ 2.6 G, 10 M ≈ 8.1 G); the length distribution is tuned to it.
pub const PAPER_MEAN_LENGTH_MM: f64 = 86.7;

impl SynthParams {
    /// `fibers` fibers at step `step_mm`, iFOD preset, seed 0, the default angle for that step.
    pub fn new(fibers: u64, step_mm: f64) -> Self {
        SynthParams {
            fibers,
            step_mm,
            max_angle_deg: Self::default_max_angle_deg(step_mm),
            preset: Preset::Ifod,
            seed: 0,
        }
    }

    /// MRtrix3's default for iFOD1 / SD_STREAM, 90° × step / voxel size, for the paper's 1.25 mm
    /// voxels, kept within [1°, 60°] so that tiny or huge steps stay sensible.
    pub fn default_max_angle_deg(step_mm: f64) -> f64 {
        (90.0 * step_mm / 1.25).clamp(1.0, 60.0)
    }

    /// Parameters whose fiber count reaches about `target_segments` segments at `step_mm`
    /// (iFOD, seed 0, default angle). See [`SynthParams::fibers_for_segments`].
    pub fn for_segments(target_segments: u64, step_mm: f64) -> Result<Self, SynthError> {
        let mut params = Self::new(1, step_mm);
        params.fibers = params.fibers_for_segments(target_segments)?;
        Ok(params)
    }

    /// The paper's tractograms: `fibers` iFOD fibers at 0.1 mm (500 k ≈ 0.43 G segments,
    /// 3 M ≈ 2.58 G, 10 M ≈ 8.6 G; the paper's 10 M one has shorter fibers, 8.1 G: use
    /// [`SynthParams::for_segments`] to match a segment count instead).
    pub fn paper_scale(fibers: u64) -> Self {
        Self::new(fibers, 0.1)
    }

    /// The fiber count that makes about `target_segments` segments with these settings (step,
    /// angle, preset, seed), measured on the first fibers of this very seed, so the estimate is
    /// within about 1 % of what generation then makes.
    pub fn fibers_for_segments(&self, target_segments: u64) -> Result<u64, SynthError> {
        // About 4 M probe points whatever the step (4096 fibers at 0.1 mm).
        let probe_fibers =
            ((4e6 * self.step_mm / PAPER_MEAN_LENGTH_MM) as u64).clamp(256, SEGMENT_PROBE_FIBERS);
        let probe = SynthParams {
            fibers: probe_fibers,
            ..*self
        };
        let chunk = generate_range_par(&probe, 0..probe_fibers)?;
        let mean = chunk.segments() as f64 / probe_fibers as f64;
        let fibers = ((target_segments as f64 / mean).round() as u64).max(1);
        if fibers > u64::from(u32::MAX) {
            return Err(SynthError::InvalidParams(format!(
                "{target_segments} segments at {} mm need {fibers} fibers, more than 2^32 - 1",
                self.step_mm
            )));
        }
        Ok(fibers)
    }

    /// Checks the ranges documented on the fields.
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |msg: String| Err(SynthError::InvalidParams(msg));
        if self.fibers > u64::from(u32::MAX) {
            return bad(format!("{} fibers: at most 2^32 - 1", self.fibers));
        }
        if !(self.step_mm > 0.0 && self.step_mm <= MAX_STEP_MM) {
            return bad(format!(
                "step {} mm: must be in (0, {MAX_STEP_MM}] mm",
                self.step_mm
            ));
        }
        if !(self.max_angle_deg > 0.0 && self.max_angle_deg <= 90.0) {
            return bad(format!(
                "max angle {}°: must be in (0, 90]°",
                self.max_angle_deg
            ));
        }
        if self.step_mm < 1e-3 {
            return bad(format!(
                "step {} mm: under 0.001 mm float32 coordinates cannot hold a constant step",
                self.step_mm
            ));
        }
        let margin = rounding_margin_rad(self.step_mm);
        if self.max_angle_deg.to_radians() <= 2.0 * margin {
            return bad(format!(
                "max angle {}°: too small for float32 rounding at step {} mm (need > {:.4}°)",
                self.max_angle_deg,
                self.step_mm,
                (2.0 * margin).to_degrees()
            ));
        }
        Ok(())
    }
}

const SEGMENT_PROBE_FIBERS: u64 = 4096;

/// An axis-aligned box in millimetres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl Bounds {
    pub fn contains(&self, p: [f32; 3]) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
    }
}

/// Semi-axes of the brain ellipsoid: 140 × 170 × 120 mm.
const SEMI_AXES: [f64; 3] = [70.0, 85.0, 60.0];

/// The box every generated point lies in, whatever the parameters: the bounding box of the brain
/// ellipsoid, [-70, 70] × [-85, 85] × [-60, 60] mm. A streaming encoder can fix its normalisation
/// from it before the first fiber exists.
pub fn envelope() -> Bounds {
    // The ellipsoid test runs on the f32-rounded point, and the semi-axes are exact in f32, so
    // rounding (monotone) cannot push a coordinate past them.
    Bounds {
        min: SEMI_AXES.map(|a| -a as f32),
        max: SEMI_AXES.map(|a| a as f32),
    }
}

/// Fibers `first_fiber..first_fiber + fiber_count()`: `points` of all of them end to end,
/// fiber `k` (local) being `points[offsets[k]..offsets[k + 1]]`; `offsets` starts at 0 and has
/// one entry more than there are fibers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Chunk {
    pub first_fiber: u64,
    pub points: Vec<[f32; 3]>,
    pub offsets: Vec<u64>,
}

impl Chunk {
    pub fn fiber_count(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Local fiber `k`'s points.
    pub fn fiber(&self, k: usize) -> &[[f32; 3]] {
        &self.points[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }

    /// Number of segments (points minus fibers).
    pub fn segments(&self) -> u64 {
        self.points.len() as u64 - self.fiber_count() as u64
    }
}

/// Generates fibers `fibers` (ids, a sub-range of `0..params.fibers`).
pub fn generate_range(params: &SynthParams, fibers: Range<u64>) -> Result<Chunk, SynthError> {
    let mut chunk = Chunk {
        first_fiber: fibers.start,
        ..Chunk::default()
    };
    generate_into(params, fibers, &mut chunk.points, &mut chunk.offsets)?;
    Ok(chunk)
}

/// Like [`generate_range`], appending to caller-owned buffers (so a loop can reuse them). Fiber
/// `k` of the range spans `points[offsets[j + k]..offsets[j + k + 1]]` where `j` is the length
/// `offsets` had before, minus one (or a 0 is pushed first when `offsets` was empty).
pub fn generate_into(
    params: &SynthParams,
    fibers: Range<u64>,
    points: &mut Vec<[f32; 3]>,
    offsets: &mut Vec<u64>,
) -> Result<(), SynthError> {
    params.validate()?;
    if fibers.end > params.fibers || fibers.start > fibers.end {
        return Err(SynthError::InvalidParams(format!(
            "fiber range {fibers:?} outside 0..{}",
            params.fibers
        )));
    }
    Tracker::new(params).append(params.seed, fibers, points, offsets);
    Ok(())
}

/// Like [`generate_range`] (the same bytes), but generated in parallel on the current rayon
/// pool: sub-ranges are made concurrently, then copied into one buffer concurrently. For
/// consumers that need one large contiguous chunk (an encoder that parallelises inside a chunk).
pub fn generate_range_par(params: &SynthParams, fibers: Range<u64>) -> Result<Chunk, SynthError> {
    params.validate()?;
    if fibers.end > params.fibers || fibers.start > fibers.end {
        return Err(SynthError::InvalidParams(format!(
            "fiber range {fibers:?} outside 0..{}",
            params.fibers
        )));
    }
    const PART: u64 = 256;
    let tracker = Tracker::new(params);
    let parts: Vec<Chunk> = (0..(fibers.end - fibers.start).div_ceil(PART) as usize)
        .into_par_iter()
        .map(|k| {
            let a = fibers.start + k as u64 * PART;
            let b = (a + PART).min(fibers.end);
            let mut c = Chunk {
                first_fiber: a,
                ..Chunk::default()
            };
            tracker.append(params.seed, a..b, &mut c.points, &mut c.offsets);
            c
        })
        .collect();
    let total: usize = parts.iter().map(|c| c.points.len()).sum();
    let mut out = Chunk {
        first_fiber: fibers.start,
        // Zeroed allocation: fresh pages, first touched by the parallel copy below.
        points: vec![[0f32; 3]; total],
        offsets: Vec::with_capacity((fibers.end - fibers.start) as usize + 1),
    };
    out.offsets.push(0);
    let mut slices = Vec::with_capacity(parts.len());
    let mut rest: &mut [[f32; 3]] = &mut out.points;
    for part in &parts {
        let base = *out.offsets.last().unwrap_or(&0);
        out.offsets
            .extend(part.offsets.iter().skip(1).map(|&o| o + base));
        let (head, tail) = rest.split_at_mut(part.points.len());
        slices.push(head);
        rest = tail;
    }
    slices
        .into_par_iter()
        .zip(parts.par_iter())
        .for_each(|(dst, part)| dst.copy_from_slice(&part.points));
    Ok(out)
}

/// Number of chunks of `chunk_fibers` fibers (the last may be shorter).
pub fn chunk_count(params: &SynthParams, chunk_fibers: u64) -> u64 {
    params.fibers.div_ceil(chunk_fibers.max(1))
}

/// The fiber ids of chunk `index`.
pub fn chunk_range(params: &SynthParams, chunk_fibers: u64, index: u64) -> Range<u64> {
    let chunk_fibers = chunk_fibers.max(1);
    let start = (index * chunk_fibers).min(params.fibers);
    start..(start + chunk_fibers).min(params.fibers)
}

/// All chunks as a rayon parallel iterator (in order when collected). For output that must be
/// written in order with bounded memory, use [`for_each_chunk_ordered`].
pub fn par_chunks(
    params: &SynthParams,
    chunk_fibers: u64,
) -> Result<impl IndexedParallelIterator<Item = Chunk> + '_, SynthError> {
    params.validate()?;
    // Chunk indices as usize: rayon's indexed ranges are not implemented for u64.
    Ok((0..chunk_count(params, chunk_fibers) as usize)
        .into_par_iter()
        .map(move |index| {
            let index = index as u64;
            let mut chunk = Chunk {
                first_fiber: chunk_range(params, chunk_fibers, index).start,
                ..Chunk::default()
            };
            Tracker::new(params).append(
                params.seed,
                chunk_range(params, chunk_fibers, index),
                &mut chunk.points,
                &mut chunk.offsets,
            );
            chunk
        }))
}

/// Streams the tractogram: chunks are generated and passed through `map` in parallel (on the
/// current rayon pool), and `consume` receives the results one at a time, in fiber order, while
/// the next batch is being made. At most two batches of mapped results exist at once: up to twice
/// the thread count of chunks each, fewer when chunks are large (a batch holds at most about
/// 128 M points; large chunks are then each generated in parallel), so memory stays bounded
/// whatever the tractogram's size.
pub fn for_each_chunk_ordered<T, E, M, C>(
    params: &SynthParams,
    chunk_fibers: u64,
    map: M,
    consume: C,
) -> Result<(), E>
where
    T: Send,
    E: Send + From<SynthError>,
    M: Fn(Chunk) -> Result<T, E> + Sync,
    C: FnMut(T) -> Result<(), E> + Send,
{
    ordered(params, chunk_fibers, BATCH_POINTS, map, consume)
}

fn ordered<T, E, M, C>(
    params: &SynthParams,
    chunk_fibers: u64,
    batch_points: f64,
    map: M,
    mut consume: C,
) -> Result<(), E>
where
    T: Send,
    E: Send + From<SynthError>,
    M: Fn(Chunk) -> Result<T, E> + Sync,
    C: FnMut(T) -> Result<(), E> + Send,
{
    params.validate()?;
    let chunks = chunk_count(params, chunk_fibers);
    let threads = rayon::current_num_threads() as u64;
    let chunk_points = chunk_fibers.max(1) as f64 * PAPER_MEAN_LENGTH_MM / params.step_mm;
    let batch = ((batch_points / chunk_points) as u64).clamp(2, (2 * threads).max(2));
    // Too few chunks per batch to keep every thread busy: parallelise inside each chunk.
    let inside = batch < threads;
    let tracker = Tracker::new(params);
    let make = |index: u64| {
        let range = chunk_range(params, chunk_fibers, index);
        let chunk = if inside {
            generate_range_par(params, range)?
        } else {
            let mut chunk = Chunk {
                first_fiber: range.start,
                ..Chunk::default()
            };
            tracker.append(params.seed, range, &mut chunk.points, &mut chunk.offsets);
            chunk
        };
        map(chunk)
    };
    let mut pending: Vec<Result<T, E>> = Vec::new();
    let mut next = 0u64;
    loop {
        let upcoming = next..(next + batch).min(chunks);
        next = upcoming.end;
        let drain = std::mem::take(&mut pending);
        let consume_ref = &mut consume;
        let (consumed, made) = rayon::join(
            move || -> Result<(), E> {
                for item in drain {
                    consume_ref(item?)?;
                }
                Ok(())
            },
            || upcoming.into_par_iter().map(make).collect::<Vec<_>>(),
        );
        consumed?;
        if made.is_empty() {
            return Ok(());
        }
        pending = made;
    }
}

/// Points one batch of [`for_each_chunk_ordered`] may hold (about 1.5 GiB of f32 points).
const BATCH_POINTS: f64 = (1u64 << 27) as f64;

/// The built-in demo: 20 000 iFOD fibers at 0.5 mm (about 3.4 M points), seed 0, small enough to
/// render interactively on a software rasterizer.
pub fn default_demo_params() -> SynthParams {
    SynthParams::new(20_000, 0.5)
}

/// Generates [`default_demo_params`] on the current rayon pool.
pub fn default_demo() -> Chunk {
    match generate_range_par(&default_demo_params(), 0..default_demo_params().fibers) {
        Ok(chunk) => chunk,
        // The demo parameters are constants inside the validated ranges.
        Err(_) => unreachable!("default_demo_params are valid"),
    }
}

/// Joins consecutive chunks into one.
pub fn concat(chunks: Vec<Chunk>) -> Chunk {
    let mut out = Chunk {
        first_fiber: chunks.first().map_or(0, |c| c.first_fiber),
        points: Vec::with_capacity(chunks.iter().map(|c| c.points.len()).sum()),
        offsets: vec![0],
    };
    for chunk in chunks {
        let base = out.points.len() as u64;
        out.offsets.extend(
            chunk
                .offsets
                .iter()
                .skip(1)
                .map(|&o| o - chunk.offsets[0] + base),
        );
        out.points.extend_from_slice(&chunk.points);
    }
    out
}

/// Largest error of one f32-rounded segment direction, in radians, at step `step`: each new
/// point is rounded once (positions are carried in their rounded form), so a segment's vector is
/// off by at most half an f32 unit (2^-17 mm for coordinates under 128 mm) per coordinate.
fn rounding_margin_rad(step: f64) -> f64 {
    let half_ulp = 0.5 * f64::powi(2.0, -17);
    let err = 3f64.sqrt() * half_ulp;
    // Two segments meet at each turn; a little slack for the f64 arithmetic.
    2.0 * (err / (step - err)) * 1.001 + 1e-12
}

/// The largest deviation between a segment's f32 length and the step: see
/// [`rounding_margin_rad`]. Tests and callers checking constancy can use it.
pub fn step_tolerance_mm() -> f64 {
    3f64.sqrt() * 0.5 * f64::powi(2.0, -17) * 1.001
}

// ---------------------------------------------------------------------------------------------
// Random numbers: SplitMix64, seeded per fiber from (seed, id), so fibers are independent.

#[derive(Clone, Copy)]
struct Rng(u64);

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    fn for_fiber(seed: u64, id: u64) -> Self {
        Rng(mix64(
            seed.wrapping_mul(GOLDEN) ^ mix64(id.wrapping_add(GOLDEN)),
        ))
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN);
        mix64(self.0)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    /// Three values uniform in [-1, 1) from one draw (21 bits each is plenty for jitter),
    /// built by placing the bits in the mantissa of a number in [2, 4), which is cheaper than
    /// integer-to-float conversions.
    #[inline(always)]
    fn cube(&mut self) -> [f64; 3] {
        let r = self.next_u64();
        let two = 0x4000_0000_0000_0000u64;
        let f = |bits: u64| f64::from_bits(two | ((bits & 0x1F_FFFF) << 31)) - 3.0;
        [f(r), f(r >> 21), f(r >> 42)]
    }
}

// ---------------------------------------------------------------------------------------------
// Vector helpers on [f64; 3].

type V3 = [f64; 3];

#[inline(always)]
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline(always)]
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline(always)]
fn normalize(a: V3) -> V3 {
    scale(a, 1.0 / dot(a, a).sqrt())
}
#[inline(always)]
fn round_f32(a: V3) -> V3 {
    [a[0] as f32 as f64, a[1] as f32 as f64, a[2] as f32 as f64]
}

// ---------------------------------------------------------------------------------------------
// Fields: each fiber follows one smooth direction field (per fiber, so the bundle varies).

/// An arch: the fiber advances along axis `main`, its `height` coordinate curving down on both
/// sides of `main == apex` with radius `radius` (negative: curving up), and it fans out along
/// axis `side` away from `side_centre` the further it gets from the apex.
/// Fields are per fiber (drawn from the bundle's ranges), so fibers of a bundle differ.
#[derive(Clone, Copy)]
struct Arch {
    main: usize,
    side: usize,
    height: usize,
    apex: f64,
    inv_radius: f64,
    side_centre: f64,
    fan: f64,
    /// Drift along `side`, growing linearly away from the apex (the bundle bows).
    bow: f64,
}

/// A fan: the fiber moves away from `focus` (below the envelope: the brainstem's continuation),
/// spreading laterally more as it rises.
#[derive(Clone, Copy)]
struct Fan {
    focus: V3,
    spread: f64,
}

trait Field {
    /// Direction (not normalised, never zero inside the envelope) at `p`.
    fn at(&self, p: V3) -> V3;
}

impl Field for Arch {
    #[inline(always)]
    fn at(&self, p: V3) -> V3 {
        let along = (p[self.main] - self.apex) * self.inv_radius;
        let mut d = [0.0; 3];
        d[self.main] = 1.0;
        d[self.height] = -along;
        d[self.side] =
            self.fan * (p[self.side] - self.side_centre) * along * along + self.bow * along;
        d
    }
}

impl Field for Fan {
    #[inline(always)]
    fn at(&self, p: V3) -> V3 {
        let rise = p[2] - self.focus[2];
        [
            (p[0] - self.focus[0]) * (1.0 + self.spread * rise),
            p[1] - self.focus[1],
            rise,
        ]
    }
}

#[derive(Clone, Copy)]
enum AnyField {
    Arch(Arch),
    Fan(Fan),
}

/// Per-run constants of the stepping.
struct Tracker {
    step: f64,
    cos_max: f64,
    sin_max: f64,
    /// Half-width of the per-step jitter cube (0 for SD_STREAM).
    jitter: f64,
    min_steps: usize,
    max_steps: usize,
    inv_axes2: V3,
    /// Steps between field evaluations.
    field_block: usize,
    /// [`Tracker::ellipsoid`] value under which a whole block of steps stays inside: a point
    /// at level s < 1 is at least (1 − s) × 60 mm from the surface (the ellipsoid contains the
    /// s-scaled one plus a ball of its smallest semi-axis, scaled by 1 − s).
    deep_inside: f64,
}

/// Seeds lie within this fraction of the ellipsoid, so at least (1 - 0.75) × 60 = 15 mm from its
/// surface: each half of a fiber can run 15 mm before leaving, which with step ≤ 2 mm keeps every
/// fiber at least 20 mm long.
const SEED_DEPTH: f64 = 0.75;

impl Tracker {
    fn new(params: &SynthParams) -> Self {
        let step = params.step_mm;
        let alpha = params.max_angle_deg.to_radians() - rounding_margin_rad(step);
        let jitter = match params.preset {
            // A cube of half-width w deviates a unit vector by at most atan(√3 w): keep that at
            // 3/4 of the bound (and under 30°), so most turns stay within it and some hit it.
            Preset::Ifod => (0.75 * alpha).min(30f64.to_radians()).tan() / 3f64.sqrt(),
            Preset::SdStream => 0.0,
        };
        let field_block = ((0.4 / step) as usize).clamp(1, 8);
        Tracker {
            step,
            cos_max: alpha.cos(),
            sin_max: alpha.sin(),
            jitter,
            min_steps: (MIN_LENGTH_MM / step).ceil() as usize,
            max_steps: (MAX_LENGTH_MM / step).floor() as usize,
            inv_axes2: SEMI_AXES.map(|a| 1.0 / (a * a)),
            field_block,
            deep_inside: {
                // A block's points lie within block × step of its start, plus f32 rounding.
                let reach = field_block as f64 * step * (1.0 + 1e-9) + 1e-4;
                let level = 1.0 - reach / SEMI_AXES[2];
                level * level
            },
        }
    }

    fn append(
        &self,
        seed: u64,
        fibers: Range<u64>,
        points: &mut Vec<[f32; 3]>,
        offsets: &mut Vec<u64>,
    ) {
        if offsets.is_empty() {
            offsets.push(points.len() as u64);
        }
        let count = (fibers.end - fibers.start) as usize;
        offsets.reserve(count);
        points.reserve(count * (PAPER_MEAN_LENGTH_MM / self.step) as usize);
        for id in fibers {
            self.fiber(seed, id, points);
            offsets.push(points.len() as u64);
        }
    }

    /// (x/a)² + (y/b)² + (z/c)²: ≤ 1 inside the envelope.
    #[inline(always)]
    fn ellipsoid(&self, p: V3) -> f64 {
        p[0] * p[0] * self.inv_axes2[0]
            + p[1] * p[1] * self.inv_axes2[1]
            + p[2] * p[2] * self.inv_axes2[2]
    }

    #[inline(always)]
    fn inside(&self, p: V3) -> bool {
        p[0] * p[0] * self.inv_axes2[0]
            + p[1] * p[1] * self.inv_axes2[1]
            + p[2] * p[2] * self.inv_axes2[2]
            <= 1.0
    }

    /// Appends fiber `id`'s points.
    fn fiber(&self, seed: u64, id: u64, out: &mut Vec<[f32; 3]>) {
        let mut rng = Rng::for_fiber(seed, id);
        let (field, start) = pick_bundle(&mut rng);
        // Lengths: a skewed distribution on [20, 200] mm whose mean, after fibers cut short by
        // the envelope, is close to the paper's 86.7 mm.
        let u = rng.unit();
        let length = MIN_LENGTH_MM + (MAX_LENGTH_MM - MIN_LENGTH_MM) * u.powf(LENGTH_SKEW);
        let steps = ((length / self.step).round() as usize).clamp(self.min_steps, self.max_steps);
        match field {
            AnyField::Arch(f) => self.bidirectional(&f, start, steps, &mut rng, out),
            AnyField::Fan(f) => self.bidirectional(&f, start, steps, &mut rng, out),
        }
    }

    /// Tracks both ways from `start`: backward first (then reversed in place), then forward with
    /// what is left of the step budget, so fibers cut by the envelope on one side grow on the
    /// other.
    fn bidirectional<F: Field>(
        &self,
        field: &F,
        start: V3,
        steps: usize,
        rng: &mut Rng,
        out: &mut Vec<[f32; 3]>,
    ) {
        let mut p = start;
        let g = p[0] * p[0] * self.inv_axes2[0]
            + p[1] * p[1] * self.inv_axes2[1]
            + p[2] * p[2] * self.inv_axes2[2];
        if g > SEED_DEPTH * SEED_DEPTH {
            p = scale(p, SEED_DEPTH / g.sqrt());
        }
        let p = round_f32(p);
        let first = out.len();
        out.push(p.map(|c| c as f32));
        let d0 = normalize(field.at(p));
        let (back_steps, back_first) =
            self.track(field, -1.0, p, scale(d0, -1.0), steps / 2, rng, out);
        out[first..].reverse();
        let forward_dir = if back_steps > 0 {
            scale(back_first, -1.0)
        } else {
            d0
        };
        self.track(field, 1.0, p, forward_dir, steps - back_steps, rng, out);
    }

    /// Steps from `p` (f32-exact) with previous direction `dir`, following `sign × field`, for at
    /// most `steps` steps or until the next point would leave the envelope. Returns the steps
    /// taken and the first step's direction.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn track<F: Field>(
        &self,
        field: &F,
        sign: f64,
        mut p: V3,
        mut dir: V3,
        steps: usize,
        rng: &mut Rng,
        out: &mut Vec<[f32; 3]>,
    ) -> (usize, V3) {
        let mut first_dir = dir;
        // The field is evaluated once per block of `field_block` steps (≤ 0.4 mm) and used in
        // the next block: that spares its cost on most steps and takes the long chain (field,
        // normalisation) off the path from one point to the next, so the CPU overlaps steps.
        // The lag stays far under the fields' radii of curvature (≥ 28 mm).
        let mut field_dir = normalize(scale(field.at(p), sign));
        let mut taken = 0;
        while taken < steps {
            let next_field_dir = normalize(scale(field.at(p), sign));
            let block_end = (taken + self.field_block).min(steps);
            // Deep inside, no point of this block can reach the surface: skip the test.
            let near_surface = self.ellipsoid(p) > self.deep_inside;
            while taken < block_end {
                let mut t = field_dir;
                if self.jitter > 0.0 {
                    t = normalize(add(t, scale(rng.cube(), self.jitter)));
                }
                let c = dot(dir, t);
                let d = if c >= self.cos_max {
                    t
                } else {
                    // Turn by exactly the bound, towards t: cos·dir + sin·(unit part of t ⟂ dir).
                    let mut w = add(t, scale(dir, -c));
                    let w2 = dot(w, w);
                    if w2 < 1e-24 {
                        // t is opposite to dir: any perpendicular will do.
                        w = if dir[0].abs() < 0.9 {
                            [0.0, -dir[2], dir[1]]
                        } else {
                            [dir[2], 0.0, -dir[0]]
                        };
                    }
                    // Unit already (dir ⟂ ŵ, cos² + sin² = 1) to f64 rounding, which does not
                    // accumulate: the next clamp rebuilds from cos·dir, shrinking any error.
                    add(scale(dir, self.cos_max), scale(normalize(w), self.sin_max))
                };
                let q = round_f32(add(p, scale(d, self.step)));
                if near_surface && !self.inside(q) {
                    return (taken, first_dir);
                }
                out.push(q.map(|c| c as f32));
                if taken == 0 {
                    first_dir = d;
                }
                p = q;
                dir = d;
                taken += 1;
            }
            field_dir = next_field_dir;
        }
        (steps, first_dir)
    }
}

/// Exponent of the length distribution 20 + 180 u^k (u uniform); tuned so the mean length after
/// envelope cuts is about [`PAPER_MEAN_LENGTH_MM`].
const LENGTH_SKEW: f64 = 1.35;

/// Chooses a bundle and a seed point in it. Weights: corpus callosum 25 %, association bundles
/// 37 %, projection bundles 38 %.
fn pick_bundle(rng: &mut Rng) -> (AnyField, V3) {
    let which = rng.unit();
    let hemi = if rng.next_u64() & 1 == 0 { 1.0 } else { -1.0 };
    if which < 0.25 {
        // Corpus callosum: arcs over the midline from one hemisphere to the other, the further
        // lateral the lower, fanning forward/backward (forceps) at the front and back.
        let y = rng.range(-38.0, 36.0);
        let z = rng.range(12.0, 30.0);
        let field = Arch {
            main: 0,
            side: 1,
            height: 2,
            apex: 0.0,
            inv_radius: 1.0 / rng.range(28.0, 40.0),
            side_centre: -1.0,
            fan: 0.012,
            bow: 0.0,
        };
        (AnyField::Arch(field), [0.0, y, z])
    } else if which < 0.62 {
        let kind = rng.unit();
        // (x, z, apex y, radius of the arch, fan, bow): seeds anywhere along the bundle, so
        // no cross-section is denser than the rest.
        let (x, z, apex, radius, fan, bow) = if kind < 0.4 {
            // Superior longitudinal fasciculus / arcuate: lateral, high, strongly arched, its
            // ends turning inward.
            (
                hemi * rng.range(24.0, 44.0),
                rng.range(10.0, 36.0),
                -15.0,
                rng.range(70.0, 110.0),
                0.015,
                -0.35,
            )
        } else if kind < 0.8 {
            // Inferior longitudinal / fronto-occipital: low, long, nearly flat, slightly
            // sagging, bowing outward.
            (
                hemi * rng.range(22.0, 46.0),
                rng.range(-28.0, -2.0),
                -5.0,
                -rng.range(180.0, 300.0),
                0.012,
                0.2,
            )
        } else {
            // Cingulum: close to the midline, above the callosum.
            (
                hemi * rng.range(4.0, 13.0),
                rng.range(30.0, 42.0),
                -5.0,
                rng.range(55.0, 70.0),
                0.004,
                0.0,
            )
        };
        let y = rng.range(-60.0, 45.0);
        let field = Arch {
            main: 1,
            side: 0,
            height: 2,
            apex,
            inv_radius: 1.0 / radius,
            side_centre: hemi * 18.0,
            fan,
            bow: hemi * bow,
        };
        (AnyField::Arch(field), [x, y, z])
    } else {
        // Projection (corticospinal, thalamic radiations): from a focus under the brainstem,
        // fanning up and out into the hemisphere (corona radiata).
        let focus = [hemi * 8.0, -18.0, -95.0];
        let lateral = hemi * rng.range(0.0, 0.45);
        let forward = rng.range(-0.45, 0.4);
        let height = rng.range(-38.0, -18.0);
        let rise = height - focus[2];
        let start = [focus[0] + lateral * rise, focus[1] + forward * rise, height];
        let field = Fan {
            focus,
            spread: 0.004,
        };
        (AnyField::Fan(field), start)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod unit {
    use super::*;

    #[test]
    fn rng_streams_differ_per_fiber_and_seed() {
        let a = Rng::for_fiber(0, 0).next_u64();
        assert_ne!(a, Rng::for_fiber(0, 1).next_u64());
        assert_ne!(a, Rng::for_fiber(1, 0).next_u64());
    }

    #[test]
    fn large_chunks_made_in_parallel_inside_are_the_same() {
        let p = SynthParams::new(500, 0.5);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(4)
            .build()
            .unwrap();
        let mut got = Vec::new();
        // A budget of one point per batch forces batches of 2 chunks on 4 threads.
        pool.install(|| {
            ordered(&p, 120, 1.0, Ok::<_, SynthError>, |c| {
                got.push(c);
                Ok(())
            })
        })
        .unwrap();
        assert_eq!(got.len(), 5);
        assert_eq!(concat(got), generate_range(&p, 0..500).unwrap());
    }

    #[test]
    fn concat_rebases_offsets() {
        let p = SynthParams::new(10, 1.0);
        let whole = generate_range(&p, 0..10).unwrap();
        let parts = vec![
            generate_range(&p, 0..3).unwrap(),
            generate_range(&p, 3..10).unwrap(),
        ];
        assert_eq!(concat(parts), whole);
    }
}
