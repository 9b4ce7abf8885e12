//! Colour maps for per-fiber values: viridis, magma, grey and a diverging blue–red (coolwarm),
//! with a range, a threshold and reversal. Matplotlib's maps sampled at tenths (fourths for
//! coolwarm), interpolated linearly in sRGB: within 2/255 of the full tables.

/// A named colour map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColorMap {
    Viridis,
    Magma,
    Grey,
    /// Diverging, blue through light grey to red (Moreland's cool–warm).
    Coolwarm,
}

const VIRIDIS: [u32; 11] = [
    0x440154, 0x482475, 0x414487, 0x355f8d, 0x2a788e, 0x21918c, 0x22a884, 0x44bf70, 0x7ad151,
    0xbddf26, 0xfde725,
];
const MAGMA: [u32; 11] = [
    0x000004, 0x140e36, 0x3b0f70, 0x641a80, 0x8c2981, 0xb73779, 0xde4968, 0xf7705c, 0xfe9f6d,
    0xfecf92, 0xfcfdbf,
];
const GREY: [u32; 2] = [0x000000, 0xffffff];
const COOLWARM: [u32; 5] = [0x3b4cc0, 0x7b9ff9, 0xdddddd, 0xf49a7b, 0xb40426];

impl ColorMap {
    pub fn parse(s: &str) -> Option<ColorMap> {
        match s.trim().to_ascii_lowercase().as_str() {
            "viridis" => Some(ColorMap::Viridis),
            "magma" => Some(ColorMap::Magma),
            "grey" | "gray" => Some(ColorMap::Grey),
            "coolwarm" | "diverging" => Some(ColorMap::Coolwarm),
            _ => None,
        }
    }

    pub const NAMES: &'static str = "viridis, magma, grey, coolwarm";

    fn anchors(self) -> &'static [u32] {
        match self {
            ColorMap::Viridis => &VIRIDIS,
            ColorMap::Magma => &MAGMA,
            ColorMap::Grey => &GREY,
            ColorMap::Coolwarm => &COOLWARM,
        }
    }

    /// The colour at `t` in [0, 1] (clamped).
    pub fn at(self, t: f32) -> [u8; 3] {
        let a = self.anchors();
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let x = t * (a.len() - 1) as f32;
        let i = (x.floor() as usize).min(a.len() - 2);
        let f = x - i as f32;
        let ch = |c: u32, k: u32| ((c >> (16 - 8 * k)) & 0xFF) as f32;
        let mut out = [0u8; 3];
        for (k, o) in out.iter_mut().enumerate() {
            let (lo, hi) = (ch(a[i], k as u32), ch(a[i + 1], k as u32));
            *o = (lo + (hi - lo) * f).round() as u8;
        }
        out
    }
}

/// How values become colours.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColorScale {
    pub map: ColorMap,
    /// Values mapped to the two ends; None: the values' own min and max.
    pub range: Option<(f32, f32)>,
    /// Values below it are drawn in [`BELOW_THRESHOLD`] grey.
    pub threshold: Option<f32>,
    pub reversed: bool,
}

/// The colour of values under the threshold (and of NaN).
pub const BELOW_THRESHOLD: [u8; 3] = [90, 90, 90];

impl ColorScale {
    pub fn new(map: ColorMap) -> ColorScale {
        ColorScale {
            map,
            range: None,
            threshold: None,
            reversed: false,
        }
    }

    /// The range used for `values`: the given one, else the finite min and max.
    pub fn resolved_range(&self, values: &[f32]) -> (f32, f32) {
        self.range.unwrap_or_else(|| {
            let finite = values.iter().copied().filter(|v| v.is_finite());
            let lo = finite.clone().fold(f32::INFINITY, f32::min);
            let hi = finite.fold(f32::NEG_INFINITY, f32::max);
            if lo <= hi {
                (lo, hi)
            } else {
                (0.0, 1.0)
            }
        })
    }

    /// One colour per value.
    pub fn colours(&self, values: &[f32]) -> Vec<[u8; 3]> {
        let (lo, hi) = self.resolved_range(values);
        let span = if hi > lo { hi - lo } else { 1.0 };
        values
            .iter()
            .map(|&v| {
                if v.is_nan() || self.threshold.is_some_and(|t| v < t) {
                    return BELOW_THRESHOLD;
                }
                let t = (v - lo) / span;
                self.map.at(if self.reversed { 1.0 - t } else { t })
            })
            .collect()
    }
}

/// Per-point values as one byte each over `range` (None: the values' finite min and max):
/// code 0 for NaN, 1..=255 for the range in 254 equal steps (values outside are clamped).
/// Returns the codes, the range, and the largest error of an in-range value (half a step).
pub fn quantise(values: &[f32], range: Option<(f32, f32)>) -> (Vec<u8>, (f32, f32), f32) {
    let (lo, hi) = ColorScale {
        range,
        ..ColorScale::new(ColorMap::Grey)
    }
    .resolved_range(values);
    let span = if hi > lo { hi - lo } else { 1.0 };
    let codes = values
        .iter()
        .map(|&v| {
            if v.is_nan() {
                0
            } else {
                1 + (((v - lo) / span).clamp(0.0, 1.0) * 254.0).round() as u8
            }
        })
        .collect();
    (codes, (lo, hi), span / 508.0)
}

impl ColorScale {
    /// The colour of every code of [`quantise`] over `range`: code 0 (NaN) and values under the
    /// threshold in [`BELOW_THRESHOLD`].
    pub fn code_colours(&self, range: (f32, f32)) -> [[u8; 3]; 256] {
        let (lo, hi) = range;
        let mut out = [BELOW_THRESHOLD; 256];
        let values: Vec<f32> = (1..256)
            .map(|c| lo + (c - 1) as f32 / 254.0 * (hi - lo))
            .collect();
        let scale = ColorScale {
            range: Some(range),
            ..*self
        };
        for (slot, c) in out[1..].iter_mut().zip(scale.colours(&values)) {
            *slot = c;
        }
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn ends_and_middle_are_matplotlibs() {
        assert_eq!(ColorMap::Viridis.at(0.0), [0x44, 0x01, 0x54]);
        assert_eq!(ColorMap::Viridis.at(1.0), [0xfd, 0xe7, 0x25]);
        assert_eq!(ColorMap::Viridis.at(0.5), [0x21, 0x91, 0x8c]);
        assert_eq!(ColorMap::Grey.at(0.5), [128, 128, 128]);
        let s = ColorScale {
            threshold: Some(2.0),
            reversed: true,
            ..ColorScale::new(ColorMap::Magma)
        };
        let c = s.colours(&[1.0, 2.0, 4.0, f32::NAN]);
        assert_eq!(c[0], BELOW_THRESHOLD);
        assert_eq!(c[1], ColorMap::Magma.at(1.0 - 1.0 / 3.0));
        assert_eq!(c[2], ColorMap::Magma.at(0.0));
        assert_eq!(c[3], BELOW_THRESHOLD);
    }
}
