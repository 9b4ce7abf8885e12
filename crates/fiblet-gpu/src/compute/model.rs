//! A CPU model of the compute rasterizer: the same frustum test, segment rule, visibility words,
//! depth pyramid, occlusion test and two-pass schedule as `shaders/compute_*.glsl`, written
//! plainly. It is what the shaders are checked against in unit tests, and where the culling
//! argument ("two-pass culling never drops a visible pixel") is tested without a GPU.

use glam::{Mat4, Vec3, Vec4, Vec4Swizzles};

use super::pack::{self, Packing, EMPTY};
use crate::cpu_raster::diamond_exit;

// Clipping and the diamond-exit rule are the CPU reference's own, so both draw the same pixels.
pub use crate::cpu_raster::clip_segment;

/// A decoded fiblet, as the rasterizer sees it.
#[derive(Clone, Debug)]
pub struct ModelFiblet {
    /// Fiber id written to the G-buffer (fiber index; the G-buffer stores it + 1).
    pub fiber: u32,
    /// Decoded points, followed by the next fiblet's first point when the fiber goes on:
    /// segment k joins `points[k]` and `points[k + 1]`.
    pub points: Vec<Vec3>,
}

/// The six planes of the clip volume of `view_proj` (Vulkan: −w ≤ x, y ≤ w, 0 ≤ z ≤ w), each as
/// (n, d) with |n| = 1 and "inside" meaning n·p + d ≥ 0.
pub fn frustum_planes(view_proj: &Mat4) -> [Vec4; 6] {
    let r0 = view_proj.row(0);
    let r1 = view_proj.row(1);
    let r2 = view_proj.row(2);
    let r3 = view_proj.row(3);
    let raw = [r3 + r0, r3 - r0, r3 + r1, r3 - r1, r2, r3 - r2];
    raw.map(|p| {
        let len = p.xyz().length();
        if len > 0.0 {
            p / len
        } else {
            p
        }
    })
}

/// METHOD §4 frustum culling: keep a fiblet when its bounding sphere (centre = first point,
/// radius R_S) meets the frustum, i.e. when the centre is inside the frustum dilated by R_S.
/// For a symmetric perspective this is the paper's |x_h| < w_h + R_S / sin(Hfov_x) test.
pub fn sphere_in_frustum(planes: &[Vec4; 6], centre: Vec3, radius: f32) -> bool {
    planes.iter().all(|p| p.xyz().dot(centre) + p.w >= -radius)
}

/// A visibility buffer: one 64-bit word per pixel, rows top to bottom.
#[derive(Clone, Debug)]
pub struct Visibility {
    pub width: u32,
    pub height: u32,
    pub words: Vec<u64>,
}

impl Visibility {
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            words: vec![EMPTY; width as usize * height as usize],
        }
    }

    /// The shader's write: a plain read, then `atomicMin` only when the new word is nearer.
    pub fn write(&mut self, x: u32, y: u32, word: u64) {
        let i = (y * self.width + x) as usize;
        if word < self.words[i] {
            self.words[i] = word;
        }
    }

    /// The fiber-id image the resolve pass writes: 0 = background, fiber index + 1.
    pub fn fiber_ids(&self, packing: Packing, fiber_of_fiblet: impl Fn(u32) -> u32) -> Vec<u32> {
        self.words
            .iter()
            .map(|&w| {
                packing
                    .unpack(w)
                    .map_or(0, |s| fiber_of_fiblet(s.fiblet) + 1)
            })
            .collect()
    }
}

/// The columns (major-axis pixel indices) whose diamond the segment may leave. With |slope| ≤ 1
/// a segment moving towards +major leaves a diamond through its two forward edges, at a major
/// coordinate x in [c, c + ½] (c the centre), and x must lie in (a0, a0 + da]: so
/// c ∈ (a0 − ½, a0 + da], likewise backwards. `cpu_raster` scans one more column on each side
/// (and finds nothing there); this range keeps a 10⁻³ pixel cushion for rounding.
pub fn major_range(a0: f32, da: f32) -> (i64, i64) {
    const EPS: f32 = 1e-3;
    if da > 0.0 {
        (
            (a0 - EPS).floor() as i64,
            (a0 + da - 0.5 + EPS).floor() as i64,
        )
    } else {
        (
            (a0 + da - 0.5 - EPS).ceil() as i64,
            (a0 + EPS).ceil() as i64 - 1,
        )
    }
}

/// Rasterises one segment (clip coordinates) into `vis` with `word_of(depth)`.
///
/// The rule of `cpu_raster.rs` and of `compute_raster.comp.glsl`, operation for operation:
/// Vulkan's Bresenham "diamond-exit" rule (along the major axis, a pixel is lit when the
/// segment leaves the diamond |x − xc| + |y − yc| < ½ around its centre within (0, 1] of its
/// length), depth linear in window space at the pixel's major-axis centre.
pub fn raster_segment(vis: &mut Visibility, a: Vec4, b: Vec4, word_of: impl Fn(f32) -> u64) {
    let Some((a, b)) = clip_segment(a, b) else {
        return;
    };
    if !(a.w > 0.0 && b.w > 0.0) {
        return;
    }
    let (w, h) = (vis.width as f32, vis.height as f32);
    let to_window = |c: Vec4| {
        Vec3::new(
            (c.x / c.w + 1.0) * 0.5 * w,
            (c.y / c.w + 1.0) * 0.5 * h,
            c.z / c.w,
        )
    };
    let pa = to_window(a);
    let d = to_window(b) - pa;
    if d.x.abs() < 1e-9 && d.y.abs() < 1e-9 {
        return;
    }
    let x_major = d.x.abs() >= d.y.abs();
    let (a0, b0, da, db, n_major, n_minor) = if x_major {
        (pa.x, pa.y, d.x, d.y, vis.width, vis.height)
    } else {
        (pa.y, pa.x, d.y, d.x, vis.height, vis.width)
    };
    let (lo, hi) = major_range(a0, da);
    let lo = lo.max(0);
    let hi = hi.min(i64::from(n_major) - 1);
    for i in lo..=hi {
        let centre = i as f32 + 0.5;
        let t = (centre - a0) / da;
        let j = (b0 + t * db).floor() as i64;
        if j < 0 || j >= i64::from(n_minor) {
            continue;
        }
        let Some(s) = diamond_exit([a0, b0], [da, db], [centre, j as f32 + 0.5]) else {
            continue;
        };
        if !(s > 0.0 && s <= 1.0) {
            continue;
        }
        let z = pa.z + t.clamp(0.0, 1.0) * d.z;
        let (x, y) = if x_major {
            (i as u32, j as u32)
        } else {
            (j as u32, i as u32)
        };
        vis.write(x, y, word_of(z));
    }
}

/// Rasterises a whole fiblet (every segment, the join included).
pub fn raster_fiblet(
    vis: &mut Visibility,
    view_proj: &Mat4,
    packing: Packing,
    index: u32,
    fiblet: &ModelFiblet,
) {
    for (k, seg) in fiblet.points.windows(2).enumerate() {
        let a = *view_proj * seg[0].extend(1.0);
        let b = *view_proj * seg[1].extend(1.0);
        raster_segment(vis, a, b, |z| packing.pack(z, index, k as u32));
    }
}

/// The max-reduction depth pyramid: level 0 is the per-pixel depth (1.0 where empty); texel
/// (i, j) of level l covers pixels [i·2ˡ, (i+1)·2ˡ) × [j·2ˡ, (j+1)·2ˡ) and holds the farthest
/// depth among them, so "nearer than the texel" is a conservative "maybe visible".
#[derive(Clone, Debug)]
pub struct Pyramid {
    /// (width, height, depths) per level, level 0 first, down to 1×1.
    pub levels: Vec<(u32, u32, Vec<f32>)>,
}

impl Pyramid {
    pub fn build(vis: &Visibility) -> Self {
        let mut levels = vec![(
            vis.width,
            vis.height,
            vis.words
                .iter()
                .map(|&w| pack::depth_of(w))
                .collect::<Vec<f32>>(),
        )];
        loop {
            let (pw, ph, prev) = levels.last().expect("level 0 exists");
            if *pw == 1 && *ph == 1 {
                break;
            }
            let (w, h) = (pw.div_ceil(2), ph.div_ceil(2));
            let mut next = vec![0.0f32; (w * h) as usize];
            for y in 0..h {
                for x in 0..w {
                    let mut m = 0.0f32;
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let (sx, sy) = (2 * x + dx, 2 * y + dy);
                        if sx < *pw && sy < *ph {
                            m = m.max(prev[(sy * pw + sx) as usize]);
                        }
                    }
                    next[(y * w + x) as usize] = m;
                }
            }
            levels.push((w, h, next));
        }
        Self { levels }
    }

    /// Farthest depth over the pixel rectangle [x0, x1] × [y0, y1] (inclusive, on screen), read
    /// from the coarsest level where it spans at most 2×2 texels.
    pub fn max_over(&self, x0: u32, y0: u32, x1: u32, y1: u32) -> f32 {
        let mut level = 0usize;
        while level + 1 < self.levels.len()
            && ((x1 >> level) - (x0 >> level) > 1 || (y1 >> level) - (y0 >> level) > 1)
        {
            level += 1;
        }
        let (w, _, d) = &self.levels[level];
        let mut m = 0.0f32;
        for ty in (y0 >> level)..=(y1 >> level) {
            for tx in (x0 >> level)..=(x1 >> level) {
                m = m.max(d[(ty * w + tx) as usize]);
            }
        }
        m
    }
}

/// Occlusion test of a bounding sphere against the pyramid. The sphere's world-aligned bounding
/// cube is projected: x/w, y/w and z/w are linear-fractional, so over the cube (all in front of
/// the camera) their extremes are at its corners, and the corners' screen rectangle and nearest
/// depth bound the sphere's. Returns true only when the whole sphere is behind the pyramid.
pub fn sphere_occluded(pyramid: &Pyramid, view_proj: &Mat4, centre: Vec3, radius: f32) -> bool {
    let (w, h, _) = pyramid.levels[0];
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for corner in 0..8 {
        let s = Vec3::new(
            if corner & 1 == 0 { -1.0 } else { 1.0 },
            if corner & 2 == 0 { -1.0 } else { 1.0 },
            if corner & 4 == 0 { -1.0 } else { 1.0 },
        );
        let c = *view_proj * (centre + s * radius).extend(1.0);
        if c.w <= 0.0 || c.z < 0.0 {
            // Crosses the near plane (or the eye): cannot be occluded by anything drawn.
            return false;
        }
        let n = c.xyz() / c.w;
        let p = Vec3::new(
            (n.x * 0.5 + 0.5) * w as f32,
            (n.y * 0.5 + 0.5) * h as f32,
            n.z,
        );
        lo = lo.min(p);
        hi = hi.max(p);
    }
    // One pixel of margin on each side covers the DDA's rounding at the rectangle's edge.
    let x0 = (lo.x.floor() - 1.0).max(0.0);
    let y0 = (lo.y.floor() - 1.0).max(0.0);
    let x1 = (hi.x.floor() + 1.0).min(w as f32 - 1.0);
    let y1 = (hi.y.floor() + 1.0).min(h as f32 - 1.0);
    if x0 > x1 || y0 > y1 {
        // Off screen: nothing of it can be drawn, so nothing can be lost by culling it.
        return true;
    }
    lo.z > pyramid.max_over(x0 as u32, y0 as u32, x1 as u32, y1 as u32)
}

/// What one frame of the model did, the same counters the GPU keeps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub tested: u32,
    pub frustum_culled: u32,
    pub occlusion_culled: u32,
    pub decoded: u32,
    pub segments: u32,
}

/// The culling schemes are the mesh pipeline's ([`crate::raster::Culling`]). The CPU model has
/// no coverage buffer and draws `Paper` as `Frustum`; the GPU tests measure what it culls.
pub use crate::raster::Culling;

/// One frame of the model: clears, runs the schedule, updates `visible` (one flag per fiblet:
/// "drawn and not occluded last frame") and returns the visibility buffer and counters.
pub fn render_frame(
    fiblets: &[ModelFiblet],
    radius: f32,
    view_proj: &Mat4,
    width: u32,
    height: u32,
    culling: Culling,
    visible: &mut [bool],
) -> (Visibility, Counters) {
    let planes = frustum_planes(view_proj);
    let packing = Packing::for_points_per_fiblet(64);
    let mut vis = Visibility::new(width, height);
    let mut n = Counters::default();
    let draw = |vis: &mut Visibility, n: &mut Counters, i: usize| {
        n.decoded += 1;
        n.segments += fiblets[i].points.len().saturating_sub(1) as u32;
        raster_fiblet(vis, view_proj, packing, i as u32, &fiblets[i]);
    };
    let in_frustum = |i: usize| {
        culling == Culling::None || sphere_in_frustum(&planes, fiblets[i].points[0], radius)
    };
    if culling != Culling::TwoPass {
        for i in 0..fiblets.len() {
            n.tested += 1;
            if in_frustum(i) {
                draw(&mut vis, &mut n, i);
            } else {
                n.frustum_culled += 1;
            }
        }
        return (vis, n);
    }
    // Pass 1: what was visible last frame, frustum-tested only.
    let mut drawn = vec![false; fiblets.len()];
    for i in 0..fiblets.len() {
        if visible[i] && in_frustum(i) {
            draw(&mut vis, &mut n, i);
            drawn[i] = true;
        }
    }
    // Pass 2: everything against the pyramid of pass 1's depth (never nearer than the final
    // depth, so "behind it" means "behind the final image"); draws what pass 1 missed.
    let pyramid = Pyramid::build(&vis);
    for i in 0..fiblets.len() {
        n.tested += 1;
        if !in_frustum(i) {
            n.frustum_culled += 1;
            visible[i] = false;
            continue;
        }
        let occluded = sphere_occluded(&pyramid, view_proj, fiblets[i].points[0], radius);
        visible[i] = !occluded;
        if occluded {
            n.occlusion_culled += 1;
        } else if !drawn[i] {
            draw(&mut vis, &mut n, i);
        }
    }
    (vis, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Packing = Packing { segment_bits: 6 };

    /// A small deterministic generator (xorshift), so the tests need no extra crate.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
        fn unit(&mut self) -> Vec3 {
            loop {
                let v = Vec3::new(self.next(), self.next(), self.next()) * 2.0 - 1.0;
                if v.length_squared() > 0.01 && v.length_squared() <= 1.0 {
                    return v.normalize();
                }
            }
        }
    }

    /// Smooth random fibers in a ball of radius 1, cut into 60-point fiblets that end on the
    /// next fiblet's first point, as the decoder hands them over.
    fn scene(fibers: usize, step: f32, seed: u64) -> Vec<ModelFiblet> {
        let mut rng = Rng(seed);
        let mut out = Vec::new();
        for fiber in 0..fibers {
            let mut p = rng.unit() * 0.8 * rng.next();
            let mut d = rng.unit();
            let n = 100 + (rng.next() * 300.0) as usize;
            let mut pts = Vec::with_capacity(n);
            for _ in 0..n {
                pts.push(p);
                d = (d + rng.unit() * 0.15).normalize();
                if p.length() > 1.0 {
                    d = (d - p.normalize() * 0.3).normalize();
                }
                p += d * step;
            }
            for start in (0..n - 1).step_by(59) {
                let end = (start + 60).min(n);
                out.push(ModelFiblet {
                    fiber: fiber as u32,
                    points: pts[start..end].to_vec(),
                });
            }
        }
        out
    }

    fn camera(azimuth_deg: f32, distance: f32, width: u32, height: u32) -> Mat4 {
        let a = azimuth_deg.to_radians();
        let eye = Vec3::new(a.cos() * distance, a.sin() * distance, 0.4 * distance);
        let view = Mat4::look_at_rh(eye, Vec3::ZERO, Vec3::Z);
        let proj =
            Mat4::perspective_rh(45f32.to_radians(), width as f32 / height as f32, 0.05, 20.0);
        proj * view
    }

    #[test]
    fn horizontal_segment_lights_the_diamonds_it_leaves() {
        let mut vis = Visibility::new(8, 4);
        // Screen x from 1.2 to 5.7 on row 2 (NDC: x = px/4 − 1, y = py/2 − 1).
        let a = Vec4::new(1.2 / 4.0 - 1.0, 2.5 / 2.0 - 1.0, 0.5, 1.0);
        let b = Vec4::new(5.7 / 4.0 - 1.0, 2.5 / 2.0 - 1.0, 0.5, 1.0);
        raster_segment(&mut vis, a, b, |z| P.pack(z, 7, 3));
        let lit: Vec<(u32, u32)> = (0..32u32)
            .filter(|&i| vis.words[i as usize] != EMPTY)
            .map(|i| (i % 8, i / 8))
            .collect();
        // Pixel 5's diamond holds the end point (5.7): the segment never leaves it.
        assert_eq!(lit, vec![(1, 2), (2, 2), (3, 2), (4, 2)]);
        let s = P.unpack(vis.words[2 * 8 + 3]).expect("lit");
        assert_eq!((s.fiblet, s.segment), (7, 3));
        assert!((s.depth - 0.5).abs() < 1e-6);
    }

    #[test]
    fn nearer_segment_wins_whatever_the_order() {
        for order in [[0usize, 1], [1, 0]] {
            let mut vis = Visibility::new(16, 16);
            let segs = [(0.3f32, 1u32), (0.6, 2)];
            for &k in &order {
                let (z, id) = segs[k];
                let a = Vec4::new(-0.9, 0.0, z, 1.0);
                let b = Vec4::new(0.9, 0.1, z, 1.0);
                raster_segment(&mut vis, a, b, |z| P.pack(z, id, 0));
            }
            let ids: Vec<u32> = vis.fiber_ids(P, |f| f);
            assert!(
                ids.iter().all(|&i| i == 0 || i == 2),
                "fiblet 1 (+1) must win everywhere"
            );
            assert!(ids.iter().filter(|&&i| i == 2).count() >= 14);
        }
    }

    #[test]
    fn segment_through_the_near_plane_is_clipped_not_dropped() {
        let mut vis = Visibility::new(32, 32);
        // One end behind the camera (w < 0): the visible half still draws.
        let a = Vec4::new(0.0, 0.0, 0.5, 1.0);
        let b = Vec4::new(0.5, 0.2, -1.5, -1.0);
        raster_segment(&mut vis, a, b, |z| P.pack(z, 0, 0));
        let lit = vis.words.iter().filter(|&&w| w != EMPTY).count();
        assert!(lit > 0);
        for w in &vis.words {
            if let Some(s) = P.unpack(*w) {
                assert!((0.0..=1.0).contains(&s.depth));
            }
        }
        // Entirely behind: nothing.
        let mut none = Visibility::new(32, 32);
        raster_segment(&mut none, -a, b, |z| P.pack(z, 0, 0));
        assert!(none.words.iter().all(|&w| w == EMPTY));
    }

    #[test]
    fn off_screen_parts_are_skipped_without_wrapping() {
        let mut vis = Visibility::new(10, 10);
        let a = Vec4::new(-3.0, -0.95, 0.5, 1.0);
        let b = Vec4::new(3.0, 0.95, 0.5, 1.0);
        raster_segment(&mut vis, a, b, |z| P.pack(z, 0, 0));
        // On screen the line spans every column once, within the middle rows (y ∈ ±0.32 NDC),
        // with nothing wrapped around from the off-screen parts.
        for x in 0..10 {
            let rows: Vec<u32> = (0..10)
                .filter(|&y| vis.words[(y * 10 + x) as usize] != EMPTY)
                .collect();
            assert_eq!(rows.len(), 1, "column {x}");
            assert!((3..=6).contains(&rows[0]), "column {x}: row {}", rows[0]);
        }
    }

    #[test]
    fn dilated_frustum_keeps_spheres_that_touch_it() {
        let vp = camera(0.0, 3.0, 64, 64);
        let planes = frustum_planes(&vp);
        assert!(sphere_in_frustum(&planes, Vec3::ZERO, 0.0));
        // Far behind the camera.
        assert!(!sphere_in_frustum(&planes, Vec3::new(30.0, 0.0, 12.0), 0.1));
        // Just outside a side plane, but its sphere reaches in.
        let eye = Vec3::new(3.0, 0.0, 1.2);
        let fwd = (Vec3::ZERO - eye).normalize();
        let side = fwd.cross(Vec3::Z).normalize();
        let out = eye + fwd * 2.0 + side * 1.2;
        assert!(!sphere_in_frustum(&planes, out, 0.0));
        assert!(sphere_in_frustum(&planes, out, 1.0));
    }

    #[test]
    fn frustum_culling_alone_changes_no_pixel() {
        let fiblets = scene(150, 0.004, 3);
        let radius = 60.0 * 0.004 * 1.01;
        let (w, h) = (96, 96);
        let mut vis_flags = vec![true; fiblets.len()];
        for az in [0.0f32, 37.0, 200.0] {
            // Close enough that part of the scene is off screen.
            let vp = camera(az, 1.2, w, h);
            let (full, _) =
                render_frame(&fiblets, radius, &vp, w, h, Culling::None, &mut vis_flags);
            let (culled, n) = render_frame(
                &fiblets,
                radius,
                &vp,
                w,
                h,
                Culling::Frustum,
                &mut vis_flags,
            );
            assert_eq!(full.words, culled.words);
            assert!(
                n.frustum_culled > 0,
                "the view should cut some of the scene"
            );
        }
    }

    #[test]
    fn two_pass_culling_loses_no_pixel_over_steps_and_jumps() {
        let fiblets = scene(1000, 0.003, 11);
        let radius = 60.0 * 0.003 * 1.01;
        let (w, h) = (64, 64);
        let mut visible = vec![false; fiblets.len()];
        let mut unused = vec![true; fiblets.len()];
        let mut occluded_total = 0;
        let path: Vec<f32> = (0..12)
            .map(|i| i as f32 * 1.14)
            .chain((0..6).map(|i| 20.0 + i as f32 * 60.0))
            .collect();
        for az in path {
            let vp = camera(az, 3.0, w, h);
            let (full, _) = render_frame(&fiblets, radius, &vp, w, h, Culling::None, &mut unused);
            let (culled, n) =
                render_frame(&fiblets, radius, &vp, w, h, Culling::TwoPass, &mut visible);
            assert_eq!(full.words, culled.words, "azimuth {az}");
            occluded_total += n.occlusion_culled;
            assert_eq!(n.tested as usize, fiblets.len());
        }
        assert!(
            occluded_total > 0,
            "the scene should be dense enough to occlude something"
        );
    }

    #[test]
    fn model_draws_the_pixels_of_the_cpu_reference() {
        // Random short and long segments, some crossing the screen edges and the near plane:
        // the model (hence the shader) lights the pixels cpu_raster lights.
        let mut rng = Rng(5);
        let (w, h) = (64u32, 48u32);
        let vp = camera(20.0, 2.5, w, h);
        let mut points = Vec::new();
        let mut offsets = vec![0u64];
        let mut fiblets = Vec::new();
        for fiber in 0..400u32 {
            let a = rng.unit() * 1.5;
            let len = if fiber % 3 == 0 {
                0.01
            } else {
                0.3 * rng.next()
            };
            let b = a + rng.unit() * len;
            points.extend_from_slice(&[a.to_array(), b.to_array()]);
            offsets.push(points.len() as u64);
            fiblets.push(ModelFiblet {
                fiber,
                points: vec![a, b],
            });
        }
        let reference = crate::cpu_raster::rasterize_polylines(&points, &offsets, vp, w, h);
        let mut vis = Visibility::new(w, h);
        for (i, f) in fiblets.iter().enumerate() {
            raster_fiblet(&mut vis, &vp, P, i as u32, f);
        }
        let mine = vis.fiber_ids(P, |f| f);
        let a = crate::cpu_raster::compare_ids(&mine, &reference);
        assert!(a.covered > 300, "{a:?}");
        assert_eq!(a.same, a.covered, "{a:?}");
    }

    #[test]
    fn pyramid_is_a_conservative_max() {
        let mut vis = Visibility::new(5, 3);
        vis.words.fill(P.pack(0.2, 0, 0));
        vis.words[14] = P.pack(0.9, 0, 0);
        vis.words[0] = EMPTY;
        let p = Pyramid::build(&vis);
        assert_eq!(p.levels.len(), 4); // 5×3, 3×2, 2×1, 1×1
        assert_eq!(p.max_over(0, 0, 4, 2), 1.0);
        assert_eq!(p.max_over(1, 1, 2, 2), 0.2);
        assert_eq!(p.max_over(4, 2, 4, 2), 0.9);
    }
}
