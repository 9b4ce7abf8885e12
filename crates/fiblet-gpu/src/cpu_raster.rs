//! A CPU reference rasterizer of polylines, to check the GPU pipelines pixel by pixel.
//!
//! Follows Vulkan's Bresenham line rule (the "diamond-exit" rule: a pixel is drawn when the
//! segment leaves the diamond |x − xc| + |y − yc| < ½ around its centre), clips in homogeneous
//! coordinates against the view volume, interpolates depth linearly in window space and keeps
//! the nearest fragment (depth test LESS, first drawn wins ties).

use glam::{Mat4, Vec3, Vec4};

/// Fiber id image (0: background, else fiber index + 1), rows top to bottom.
pub fn rasterize_polylines(
    points: &[[f32; 3]],
    offsets: &[u64],
    view_proj: Mat4,
    width: u32,
    height: u32,
) -> Vec<u32> {
    rasterize_polylines_where(
        points,
        offsets,
        view_proj,
        width,
        height,
        &|_| true,
        &|_| true,
    )
}

/// [`rasterize_polylines`] of the fibers `keep_fiber` keeps, where a fragment is written only
/// when `keep_point` keeps the RAS+ mm point under its pixel centre at its depth (the cuts'
/// reference: what lies behind a removed fragment shows).
pub fn rasterize_polylines_where(
    points: &[[f32; 3]],
    offsets: &[u64],
    view_proj: Mat4,
    width: u32,
    height: u32,
    keep_fiber: &dyn Fn(usize) -> bool,
    keep_point: &dyn Fn([f32; 3]) -> bool,
) -> Vec<u32> {
    rasterize_polylines_depth_where(
        points, offsets, view_proj, width, height, keep_fiber, keep_point,
    )
    .0
}

/// [`rasterize_polylines_where`] with the window depth of every pixel (infinity: background).
pub fn rasterize_polylines_depth_where(
    points: &[[f32; 3]],
    offsets: &[u64],
    view_proj: Mat4,
    width: u32,
    height: u32,
    keep_fiber: &dyn Fn(usize) -> bool,
    keep_point: &dyn Fn([f32; 3]) -> bool,
) -> (Vec<u32>, Vec<f32>) {
    let (w, h) = (width as usize, height as usize);
    let inverse = view_proj.inverse();
    let keep_pixel = |x: usize, y: usize, z: f32| {
        let ndc = Vec3::new(
            (x as f32 + 0.5) / width as f32 * 2.0 - 1.0,
            (y as f32 + 0.5) / height as f32 * 2.0 - 1.0,
            z,
        );
        keep_point(inverse.project_point3(ndc).to_array())
    };
    let mut ids = vec![0u32; w * h];
    let mut depth = vec![f32::INFINITY; w * h];
    for (fiber, range) in offsets.windows(2).enumerate() {
        let (a, b) = (range[0] as usize, range[1] as usize);
        if b > points.len() || a >= b || !keep_fiber(fiber) {
            continue;
        }
        let clip: Vec<Vec4> = points[a..b]
            .iter()
            .map(|p| view_proj * Vec3::from(*p).extend(1.0))
            .collect();
        for s in clip.windows(2) {
            if let Some((p0, p1)) = clip_segment(s[0], s[1]) {
                let to_window = |c: Vec4| {
                    Vec3::new(
                        (c.x / c.w + 1.0) * 0.5 * width as f32,
                        (c.y / c.w + 1.0) * 0.5 * height as f32,
                        c.z / c.w,
                    )
                };
                draw_segment(
                    to_window(p0),
                    to_window(p1),
                    fiber as u32 + 1,
                    w,
                    h,
                    &mut ids,
                    &mut depth,
                    &keep_pixel,
                );
            }
        }
    }
    (ids, depth)
}

/// Liang–Barsky clipping of the segment a–b (clip coordinates) against the view volume
/// (−w ≤ x, y ≤ w, 0 ≤ z ≤ w); `None` when nothing is left.
pub fn clip_segment(a: Vec4, b: Vec4) -> Option<(Vec4, Vec4)> {
    let planes = |p: Vec4| [p.w + p.x, p.w - p.x, p.w + p.y, p.w - p.y, p.z, p.w - p.z];
    let da = planes(a);
    let db = planes(b);
    let (mut t0, mut t1) = (0.0f32, 1.0f32);
    for k in 0..6 {
        if da[k] < 0.0 && db[k] < 0.0 {
            return None;
        }
        if da[k] < 0.0 {
            t0 = t0.max(da[k] / (da[k] - db[k]));
        } else if db[k] < 0.0 {
            t1 = t1.min(da[k] / (da[k] - db[k]));
        }
    }
    if t0 > t1 {
        return None;
    }
    Some((a + (b - a) * t0, a + (b - a) * t1))
}

/// Largest `s` with |p0 + s·d − c|₁ = ½: where the line leaves the diamond around `c`.
pub(crate) fn diamond_exit(p0: [f32; 2], d: [f32; 2], c: [f32; 2]) -> Option<f32> {
    let (ax, ay) = (p0[0] - c[0], p0[1] - c[1]);
    let mut best: Option<f32> = None;
    for sx in [-1.0f32, 1.0] {
        for sy in [-1.0f32, 1.0] {
            let den = sx * d[0] + sy * d[1];
            if den.abs() < 1e-12 {
                continue;
            }
            let s = (0.5 - sx * ax - sy * ay) / den;
            // the root is valid for this quadrant only if the signs agree there
            let (x, y) = (ax + s * d[0], ay + s * d[1]);
            if x * sx >= -1e-5 && y * sy >= -1e-5 {
                best = Some(best.map_or(s, |b: f32| b.max(s)));
            }
        }
    }
    best
}

#[allow(clippy::too_many_arguments)]
fn draw_segment(
    a: Vec3,
    b: Vec3,
    id: u32,
    w: usize,
    h: usize,
    ids: &mut [u32],
    depth: &mut [f32],
    keep_pixel: &dyn Fn(usize, usize, f32) -> bool,
) {
    let d = b - a;
    if d.x.abs() < 1e-9 && d.y.abs() < 1e-9 {
        return;
    }
    let x_major = d.x.abs() >= d.y.abs();
    // (major, minor) coordinates and their sizes
    let (a0, b0, da, db, n_major, n_minor) = if x_major {
        (a.x, a.y, d.x, d.y, w, h)
    } else {
        (a.y, a.x, d.y, d.x, h, w)
    };
    let lo = a0.min(a0 + da).floor() as i64 - 1;
    let hi = a0.max(a0 + da).floor() as i64 + 1;
    let lo = lo.max(0);
    let hi = hi.min(n_major as i64 - 1);
    for i in lo..=hi {
        let centre = i as f32 + 0.5;
        let t = (centre - a0) / da;
        let minor = b0 + t * db;
        let j = minor.floor() as i64;
        if j < 0 || j >= n_minor as i64 {
            continue;
        }
        let c = [centre, j as f32 + 0.5];
        let Some(s) = diamond_exit([a0, b0], [da, db], c) else {
            continue;
        };
        if !(s > 0.0 && s <= 1.0) {
            continue;
        }
        let z = a.z + t.clamp(0.0, 1.0) * d.z;
        let (x, y) = if x_major {
            (i as usize, j as usize)
        } else {
            (j as usize, i as usize)
        };
        let k = y * w + x;
        if z < depth[k] && keep_pixel(x, y, z) {
            depth[k] = z;
            ids[k] = id;
        }
    }
}

/// How two fiber-id images agree.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Agreement {
    /// Pixels that either image covers.
    pub covered: u64,
    /// Of those, the pixels where both hold the same id.
    pub same: u64,
}

impl Agreement {
    pub fn ratio(&self) -> f64 {
        if self.covered == 0 {
            1.0
        } else {
            self.same as f64 / self.covered as f64
        }
    }
}

pub fn compare_ids(a: &[u32], b: &[u32]) -> Agreement {
    let mut covered = 0;
    let mut same = 0;
    for (x, y) in a.iter().zip(b) {
        if *x != 0 || *y != 0 {
            covered += 1;
            if x == y {
                same += 1;
            }
        }
    }
    Agreement { covered, same }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn horizontal_line_covers_half_open_span() {
        let mut ids = vec![0; 16 * 4];
        let mut depth = vec![f32::INFINITY; 16 * 4];
        draw_segment(
            Vec3::new(2.5, 1.5, 0.5),
            Vec3::new(10.5, 1.5, 0.5),
            7,
            16,
            4,
            &mut ids,
            &mut depth,
            &|_, _, _| true,
        );
        let row: Vec<u32> = ids[16..32].to_vec();
        // pixels 2..=9 leave their diamond; pixel 10 holds the end point and is not drawn
        let expect: Vec<u32> = (0..16)
            .map(|x| if (2..10).contains(&x) { 7 } else { 0 })
            .collect();
        assert_eq!(row, expect);
    }

    #[test]
    fn diagonal_line_one_pixel_per_column() {
        let mut ids = vec![0; 8 * 8];
        let mut depth = vec![f32::INFINITY; 8 * 8];
        draw_segment(
            Vec3::new(0.2, 0.1, 0.5),
            Vec3::new(7.9, 5.0, 0.5),
            1,
            8,
            8,
            &mut ids,
            &mut depth,
            &|_, _, _| true,
        );
        for x in 0..8 {
            let n = (0..8).filter(|y| ids[y * 8 + x] != 0).count();
            assert!(n <= 1, "column {x} has {n} pixels");
        }
        assert!(ids.iter().filter(|&&v| v != 0).count() >= 7);
    }

    #[test]
    fn segment_behind_the_eye_is_clipped() {
        let a = Vec4::new(0.0, 0.0, 0.5, 1.0);
        let b = Vec4::new(0.0, 0.0, -0.5, -1.0);
        let (p, q) = clip_segment(a, b).expect("half visible");
        assert!(p.w > 0.0 && q.z >= -1e-6);
    }
}
