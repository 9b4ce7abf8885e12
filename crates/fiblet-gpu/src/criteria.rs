//! Per-fiber criteria and colours computed on the host from the decoded points: length, the
//! distance to a zone (a point and radius, or a closed mesh), thresholds on per-streamline
//! properties, and the end-to-end direction colour. The results become the fiber state words
//! of [`crate::interact::Interaction`], so changing a criterion re-uploads one word a fiber,
//! never the tractogram.

use glam::Vec3;

use crate::interact::{Cut, FIBER_HIDDEN};
use crate::surface::SurfaceSdf;

/// Length of every fiber in mm (sum of its segment lengths).
pub fn fiber_lengths(points: &[[f32; 3]], offsets: &[u64]) -> Vec<f32> {
    offsets
        .windows(2)
        .map(|w| {
            let p = &points[w[0] as usize..w[1] as usize];
            p.windows(2)
                .map(|s| (Vec3::from(s[1]) - Vec3::from(s[0])).length())
                .sum()
        })
        .collect()
}

/// The smallest distance (mm) from any point of each fiber to `centre`.
pub fn distances_to_point(points: &[[f32; 3]], offsets: &[u64], centre: [f32; 3]) -> Vec<f32> {
    let c = Vec3::from(centre);
    offsets
        .windows(2)
        .map(|w| {
            points[w[0] as usize..w[1] as usize]
                .iter()
                .map(|p| (Vec3::from(*p) - c).length())
                .fold(f32::INFINITY, f32::min)
        })
        .collect()
}

/// The smallest distance (mm) from any point of each fiber to a closed mesh's surface, 0 for
/// a fiber with a point inside (the grid's trilinear distance, as the GPU's cut test).
pub fn distances_to_mesh(points: &[[f32; 3]], offsets: &[u64], sdf: &SurfaceSdf) -> Vec<f32> {
    offsets
        .windows(2)
        .map(|w| {
            points[w[0] as usize..w[1] as usize]
                .iter()
                .map(|p| sdf.distance(*p).max(0.0))
                .fold(f32::INFINITY, f32::min)
        })
        .collect()
}

/// Whether each fiber has a point inside the closed mesh.
pub fn touches_mesh(points: &[[f32; 3]], offsets: &[u64], sdf: &SurfaceSdf) -> Vec<bool> {
    offsets
        .windows(2)
        .map(|w| {
            points[w[0] as usize..w[1] as usize]
                .iter()
                .any(|p| sdf.inside(*p))
        })
        .collect()
}

/// A comparison of a per-streamline property with a value (`--where FA>=0.2`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Compare {
    Less,
    LessEqual,
    Greater,
    GreaterEqual,
    Equal,
}

impl Compare {
    pub fn holds(self, a: f32, b: f32) -> bool {
        match self {
            Compare::Less => a < b,
            Compare::LessEqual => a <= b,
            Compare::Greater => a > b,
            Compare::GreaterEqual => a >= b,
            Compare::Equal => a == b,
        }
    }

    /// Splits `NAME>=V` into (name, comparison, value).
    pub fn parse_condition(s: &str) -> Option<(String, Compare, f32)> {
        for (op, c) in [
            (">=", Compare::GreaterEqual),
            ("<=", Compare::LessEqual),
            ("==", Compare::Equal),
            (">", Compare::Greater),
            ("<", Compare::Less),
            ("=", Compare::Equal),
        ] {
            if let Some((name, value)) = s.split_once(op) {
                let v: f32 = value.trim().parse().ok()?;
                let name = name.trim();
                if name.is_empty() || !v.is_finite() {
                    return None;
                }
                return Some((name.to_string(), c, v));
            }
        }
        None
    }
}

/// Which fibers are shown: every condition must hold.
#[derive(Clone, Debug, Default)]
pub struct Criteria {
    pub min_length: Option<f32>,
    pub max_length: Option<f32>,
    /// The fiber passes within `radius` mm of `centre`.
    pub near: Vec<([f32; 3], f32)>,
    /// The fiber has a point inside the mesh.
    pub through: Vec<std::sync::Arc<SurfaceSdf>>,
    /// A per-streamline value (one per fiber) compared with a constant.
    pub properties: Vec<(Vec<f32>, Compare, f32)>,
    /// Only these fibers (0-based), when given.
    pub ids: Option<Vec<u32>>,
}

impl Criteria {
    pub fn is_empty(&self) -> bool {
        self.min_length.is_none()
            && self.max_length.is_none()
            && self.near.is_empty()
            && self.through.is_empty()
            && self.properties.is_empty()
            && self.ids.is_none()
    }

    /// One flag per fiber: whether it is kept.
    pub fn keep(&self, points: &[[f32; 3]], offsets: &[u64]) -> Vec<bool> {
        let n = offsets.len().saturating_sub(1);
        let mut keep = vec![true; n];
        if let Some(ids) = &self.ids {
            keep = vec![false; n];
            for &i in ids {
                if let Some(k) = keep.get_mut(i as usize) {
                    *k = true;
                }
            }
        }
        if self.min_length.is_some() || self.max_length.is_some() {
            for (k, l) in keep.iter_mut().zip(fiber_lengths(points, offsets)) {
                *k &= self.min_length.is_none_or(|m| l >= m)
                    && self.max_length.is_none_or(|m| l <= m);
            }
        }
        for &(c, r) in &self.near {
            for (k, d) in keep.iter_mut().zip(distances_to_point(points, offsets, c)) {
                *k &= d <= r;
            }
        }
        for sdf in &self.through {
            for (k, t) in keep.iter_mut().zip(touches_mesh(points, offsets, sdf)) {
                *k &= t;
            }
        }
        for (values, cmp, v) in &self.properties {
            for (k, x) in keep.iter_mut().zip(values) {
                *k &= cmp.holds(*x, *v);
            }
        }
        keep
    }
}

/// Fibers kept by `criteria` that also keep at least one point through every cut (what
/// `extract` writes for the same options as `render`).
pub fn visible_fibers(
    points: &[[f32; 3]],
    offsets: &[u64],
    criteria: &Criteria,
    cuts: &[Cut],
) -> Vec<bool> {
    let mut keep = criteria.keep(points, offsets);
    if !cuts.is_empty() {
        for (k, w) in keep.iter_mut().zip(offsets.windows(2)) {
            *k &= points[w[0] as usize..w[1] as usize]
                .iter()
                .any(|p| !crate::interact::removes(cuts, *p));
        }
    }
    keep
}

/// State words hiding the fibers not kept (other bits zero).
pub fn hidden_states(keep: &[bool]) -> Vec<u32> {
    keep.iter()
        .map(|&k| if k { 0 } else { FIBER_HIDDEN })
        .collect()
}

/// The end-to-end colour of each fiber (DIPY's and mrview's "endpoints"): |last − first|,
/// normalised, as R, G, B.
pub fn endpoint_colours(points: &[[f32; 3]], offsets: &[u64]) -> Vec<[u8; 3]> {
    offsets
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0] as usize, w[1] as usize);
            if b <= a + 1 {
                return [128, 128, 128];
            }
            let d = (Vec3::from(points[b - 1]) - Vec3::from(points[a])).abs();
            let d = d.normalize_or_zero();
            [d.x, d.y, d.z].map(|c| (c * 255.0).round() as u8)
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn criteria_keep_what_each_condition_says() {
        // Fiber 0: 10 mm along x; fiber 1: 2 mm along y, far away.
        let pts = vec![
            [0.0, 0.0, 0.0],
            [5.0, 0.0, 0.0],
            [10.0, 0.0, 0.0],
            [50.0, 50.0, 0.0],
            [50.0, 52.0, 0.0],
        ];
        let offs = [0, 3, 5];
        assert_eq!(fiber_lengths(&pts, &offs), vec![10.0, 2.0]);
        let c = Criteria {
            min_length: Some(5.0),
            ..Default::default()
        };
        assert_eq!(c.keep(&pts, &offs), vec![true, false]);
        let c = Criteria {
            near: vec![([50.0, 51.0, 0.0], 1.5)],
            ..Default::default()
        };
        assert_eq!(c.keep(&pts, &offs), vec![false, true]);
        let c = Criteria {
            properties: vec![(vec![0.1, 0.7], Compare::GreaterEqual, 0.5)],
            ..Default::default()
        };
        assert_eq!(c.keep(&pts, &offs), vec![false, true]);
        assert_eq!(
            Compare::parse_condition("sift2 >= 0.25"),
            Some(("sift2".into(), Compare::GreaterEqual, 0.25))
        );
        assert_eq!(
            endpoint_colours(&pts, &offs),
            vec![[255, 0, 0], [0, 255, 0]]
        );
        // A sphere of 4 mm around (50, 51, 0): fiber 1 passes through it; fiber 0's nearest
        // point (10, 0, 0) is about 60.8 mm from its surface (outside the grid, through the
        // grid's box).
        let sphere = crate::surface::uv_sphere([50.0, 51.0, 0.0], 4.0, 24, 48);
        let sdf = SurfaceSdf::build(&sphere, 64).unwrap();
        let d = distances_to_mesh(&pts, &offs, &sdf);
        let want = (40.0f32.powi(2) + 51.0f32.powi(2)).sqrt() - 4.0;
        assert!(
            d[0] <= want + 0.05 && d[0] > want - 5.0,
            "{d:?} against {want}"
        );
        assert_eq!(d[1], 0.0);
        // Inside the grid the distance is the trilinear one: 1 mm off the surface.
        let near = distances_to_mesh(&[[55.0, 51.0, 0.0]], &[0, 1], &sdf)[0];
        assert!((near - 1.0).abs() < 0.05, "{near}");
    }
}
