//! The paper's coverage-buffer occlusion culling (`Culling::Paper`, METHOD §4) against no
//! culling on the same rotating camera paths, on lavapipe (validation on): how many pixels get
//! a different fiber id once the coverage of the previous frame is used.
#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

#[allow(dead_code)] // not every test file uses every helper
mod common;

use common::{mesh_context, tractogram};
use fiblet_gpu::camera::Camera;
use fiblet_gpu::raster::{Culling, FrameStats, MeshOptions, PipelineKind, Renderer};
use fiblet_gpu::scene::FibletScene;
use fiblet_gpu::testing;

/// Draws `cameras` in order with `culling`, from a renderer with no previous frame; the fiber
/// ids and stats of every frame.
fn draw_path(
    r: &mut Renderer,
    scene: &FibletScene,
    cameras: &[Camera],
    kind: PipelineKind,
    culling: Culling,
) -> Vec<(Vec<u32>, FrameStats)> {
    r.forget_previous_frame();
    cameras
        .iter()
        .map(|cam| {
            let options = MeshOptions {
                culling,
                prefix_width: 0,
            };
            let stats = r.draw_fiblets(scene, cam, kind, options, None).unwrap();
            (r.gbuffer.read_fiber_ids().unwrap(), stats)
        })
        .collect()
}

struct PathResult {
    /// Pixels whose fiber id differs from no culling, per frame.
    wrong: Vec<usize>,
    /// Fiblets culled by the coverage test, per frame.
    occluded: Vec<u64>,
    /// Fraction of the fiblets decoded, per frame.
    decoded: Vec<f64>,
    covered: usize,
}

/// Paper culling and no culling along an orbit turning `step` degrees per frame.
fn compare_path(
    r: &mut Renderer,
    scene: &FibletScene,
    t: &common::Tracts,
    step: f32,
    frames: usize,
    kind: PipelineKind,
) -> PathResult {
    let (w, h) = (r.gbuffer.width, r.gbuffer.height);
    let cameras: Vec<Camera> = (0..frames)
        .map(|i| Camera::orbit(t.lo, t.hi, w, h, 20.0 + step * i as f32, 15.0, 2.0))
        .collect();
    let reference = draw_path(r, scene, &cameras, kind, Culling::None);
    let paper = draw_path(r, scene, &cameras, kind, Culling::Paper);
    let mut out = PathResult {
        wrong: Vec::new(),
        occluded: Vec::new(),
        decoded: Vec::new(),
        covered: reference[0].0.iter().filter(|&&v| v != 0).count(),
    };
    for (i, ((ids, _), (culled, stats))) in reference.iter().zip(&paper).enumerate() {
        let wrong = ids.iter().zip(culled).filter(|(a, b)| a != b).count();
        assert_eq!(stats.fiblets_tested, scene.fiblet_count);
        eprintln!(
            "{} step {step}° frame {i}: {} of {} fiblets decoded ({:.1} %), {} culled by frustum, \
             {} by coverage, {wrong} wrong pixels",
            kind.name(),
            stats.fiblets_decoded,
            stats.fiblets_tested,
            100.0 * stats.fiblets_decoded as f64 / stats.fiblets_tested as f64,
            stats.culled_frustum,
            stats.culled_occlusion,
        );
        out.wrong.push(wrong);
        out.occluded.push(stats.culled_occlusion);
        out.decoded
            .push(stats.fiblets_decoded as f64 / stats.fiblets_tested as f64);
    }
    out
}

/// What we claim for the paper's scheme, on a dense synthetic tractogram at 256 × 256 (coverage
/// of 16 × 16 texels):
/// - the first frame has no previous depth: nothing is culled by occlusion, no pixel differs;
/// - with a still camera the coverage is conservative: it culls a fair share of the fiblets and
///   changes no pixel;
/// - at the paper's 1.14° per frame it still culls and misses few pixels (bound below);
/// - at 60° jumps it misses visible fiblets (the paper's known failure).
#[test]
fn paper_culling_misses_pixels_only_when_the_camera_moves() {
    let Some(ctx) = mesh_context() else {
        return;
    };
    // dense (3000 fibers, seen close up) so that whole 16 × 16-pixel cells are covered
    let t = tractogram(3000, 0.5);
    let mut params = fiblet_codec::EncodeParams::paper();
    params.points_per_fiblet = 12;
    let enc = fiblet_codec::encode(&t.points, &t.offsets, &params).expect("encode");
    let mut r = Renderer::new(&ctx, 256, 256).unwrap();
    assert_eq!(
        (
            r.coverage().width,
            r.coverage().height,
            r.coverage().texel_pixels
        ),
        (16, 16, 16)
    );
    let scene = FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, r.bytes()).unwrap();
    let kind = PipelineKind::Mesh;

    let still = compare_path(&mut r, &scene, &t, 0.0, 2, kind);
    let slow = compare_path(&mut r, &scene, &t, 1.14, 6, kind);
    let jumps = compare_path(&mut r, &scene, &t, 60.0, 5, kind);
    for p in [&still, &slow, &jumps] {
        assert!(p.covered > 5000, "only {} pixels covered", p.covered);
        assert_eq!(p.occluded[0], 0, "the first frame has no coverage");
        assert_eq!(p.wrong[0], 0);
    }
    let after_first = |v: &[u64]| v[1..].iter().copied().min().unwrap();
    // a still camera: conservative, and the culling is real
    assert!(
        still.wrong.iter().all(|&w| w == 0),
        "still camera: {:?} wrong pixels",
        still.wrong
    );
    assert!(
        after_first(&still.occluded) * 20 >= scene.fiblet_count,
        "still camera: coverage culled only {:?} of {} fiblets",
        still.occluded,
        scene.fiblet_count
    );
    assert!(still.decoded[1] < 0.95);
    // 1.14° per frame: culls every frame, misses few pixels
    assert!(after_first(&slow.occluded) * 20 >= scene.fiblet_count);
    let worst_slow = *slow.wrong.iter().max().unwrap();
    assert!(
        worst_slow <= SLOW_WRONG_PIXELS_MAX,
        "1.14°/frame: {:?} wrong pixels per frame",
        slow.wrong
    );
    // 60° jumps: visible fiblets are culled
    let jump_wrong: usize = jumps.wrong.iter().sum();
    assert!(
        jump_wrong > 0,
        "60° jumps: no wrong pixel ({:?})",
        jumps.wrong
    );
    eprintln!(
        "wrong pixels per frame: still {:?}, 1.14° {:?}, 60° {:?} (of {} covered)",
        still.wrong, slow.wrong, jumps.wrong, slow.covered
    );
    testing::assert_no_validation_messages(&ctx);
}

/// Worst wrong pixels per frame at 1.14°/frame in the test above: measured 2 (of about 49 000
/// covered) on lavapipe, bound with headroom.
const SLOW_WRONG_PIXELS_MAX: usize = 20;

/// The one-thread pipeline shares the task shader: the same scheme culls there too.
#[test]
fn paper_culling_culls_in_mesh_serial() {
    let Some(ctx) = mesh_context() else {
        return;
    };
    let t = tractogram(600, 0.5);
    let mut params = fiblet_codec::EncodeParams::paper();
    params.points_per_fiblet = 12;
    let enc = fiblet_codec::encode(&t.points, &t.offsets, &params).expect("encode");
    let mut r = Renderer::new(&ctx, 128, 128).unwrap();
    let scene = FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, r.bytes()).unwrap();
    let p = compare_path(&mut r, &scene, &t, 0.0, 2, PipelineKind::MeshSerial);
    assert!(p.occluded[1] > 0);
    assert_eq!(p.wrong, vec![0, 0]);
    testing::assert_no_validation_messages(&ctx);
}

/// A CPU model of the coverage build (coverage.rs): 2×2 max levels, far hemispheres of the
/// R_S(z) spheres around the texel centres, the grid re-projected into `current` keeping the
/// farthest depth; 0 where nothing is written.
fn model_coverage(
    depth: &[f32],
    previous: &Camera,
    current: &Camera,
    radius_mm: f32,
    (w, h, texel): (u32, u32, u32),
) -> Vec<f32> {
    use glam::{Vec3, Vec4, Vec4Swizzles};
    let (mut lw, mut lh) = (previous.width as usize, previous.height as usize);
    let mut level = depth.to_vec();
    while lw > w as usize || lh > h as usize {
        let (nw, nh) = (lw.div_ceil(2), lh.div_ceil(2));
        let mut next = vec![0f32; nw * nh];
        for y in 0..nh {
            for x in 0..nw {
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (sx, sy) = (2 * x + dx, 2 * y + dy);
                    if sx < lw && sy < lh {
                        next[y * nw + x] = next[y * nw + x].max(level[sy * lw + sx]);
                    }
                }
            }
        }
        (level, lw, lh) = (next, nw, nh);
    }
    let (w, h) = (w as usize, h as usize);
    let params =
        fiblet_gpu::coverage::params(previous, current, radius_mm, (w as u32, h as u32, texel), 0);
    let viewport = glam::Vec2::new(previous.width as f32, previous.height as f32);
    let ndc_of = |t: glam::Vec2| t * texel as f32 / viewport * 2.0 - 1.0;
    let inv_proj = previous.projection.inverse();
    let eye_at = |t: glam::Vec2, d: f32| {
        let e = inv_proj * Vec4::new(ndc_of(t).x, ndc_of(t).y, d, 1.0);
        e.xyz() / e.w
    };
    let mut dilated = vec![0f32; w * h];
    for ty in 0..h {
        for tx in 0..w {
            let centre = eye_at(
                glam::Vec2::new(tx as f32 + 0.5, ty as f32 + 0.5),
                level[ty * w + tx],
            );
            let r = radius_mm + (-centre.z).max(0.0) * params.sphere[1];
            let c = centre.dot(centre) - r * r;
            for py in 0..h {
                for px in 0..w {
                    let u: Vec3 =
                        eye_at(glam::Vec2::new(px as f32 + 0.5, py as f32 + 0.5), 1.0).normalize();
                    let m = u.dot(centre);
                    let disc = m * m - c;
                    if disc < 0.0 || m + disc.sqrt() <= 0.0 {
                        continue;
                    }
                    let q = previous.projection * (u * (m + disc.sqrt())).extend(1.0);
                    let d = (q.z / q.w).clamp(0.0, 1.0);
                    dilated[py * w + px] = dilated[py * w + px].max(d);
                }
            }
        }
    }
    // re-projection: world point of every grid vertex, seen from the current camera
    let to_world = previous.view_proj().inverse();
    let push = fiblet_gpu::coverage::BORDER_TEXELS as f32;
    let vertex = |x: usize, y: usize| -> Option<Vec3> {
        let mut p = glam::Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
        p.x += if x == 0 {
            -push
        } else if x == w - 1 {
            push
        } else {
            0.0
        };
        p.y += if y == 0 {
            -push
        } else if y == h - 1 {
            push
        } else {
            0.0
        };
        let n = ndc_of(p);
        let world = to_world * Vec4::new(n.x, n.y, dilated[y * w + x], 1.0);
        let clip = current.view_proj() * world;
        if clip.w <= 1e-6 {
            return None;
        }
        let t = ((clip.xy() / clip.w) * 0.5 + 0.5) * viewport / texel as f32;
        let z = (clip.z / clip.w).min(1.0);
        (z >= 0.0).then_some(t.extend(z))
    };
    let mut out = vec![0f32; w * h];
    let edge =
        |a: Vec3, b: Vec3, p: glam::Vec2| (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
    for cy in 0..h - 1 {
        for cx in 0..w - 1 {
            let v = [
                vertex(cx, cy),
                vertex(cx + 1, cy),
                vertex(cx, cy + 1),
                vertex(cx + 1, cy + 1),
            ];
            let [Some(v00), Some(v10), Some(v01), Some(v11)] = v else {
                continue;
            };
            for (a, b, c) in [(v00, v10, v11), (v00, v11, v01)] {
                let area = edge(a, b, c.truncate());
                if area.abs() < 1e-12 {
                    continue;
                }
                for y in 0..h {
                    for x in 0..w {
                        let p = glam::Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                        let l = [
                            edge(b, c, p) / area,
                            edge(c, a, p) / area,
                            edge(a, b, p) / area,
                        ];
                        if l.iter().all(|&v| v >= -1e-5) {
                            let z = (l[0] * a.z + l[1] * b.z + l[2] * c.z).max(1e-30);
                            out[y * w + x] = out[y * w + x].max(z);
                        }
                    }
                }
            }
        }
    }
    out
}

/// The GPU coverage equals the CPU model of the paper's construction, after a small and a large
/// camera move (texels at triangle edges may differ by float rounding).
#[test]
fn coverage_buffer_matches_cpu_model() {
    let Some(ctx) = mesh_context() else {
        return;
    };
    let t = tractogram(1500, 0.5);
    let mut params = fiblet_codec::EncodeParams::paper();
    params.points_per_fiblet = 12;
    let enc = fiblet_codec::encode(&t.points, &t.offsets, &params).expect("encode");
    let mut r = Renderer::new(&ctx, 256, 192).unwrap();
    let scene = FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, r.bytes()).unwrap();
    let options = MeshOptions {
        culling: Culling::Paper,
        prefix_width: 0,
    };
    let grid = (
        r.coverage().width,
        r.coverage().height,
        r.coverage().texel_pixels,
    );
    assert_eq!(grid, (16, 12, 16));
    for step in [1.14f32, 60.0] {
        r.forget_previous_frame();
        let previous = Camera::orbit(t.lo, t.hi, 256, 192, 20.0, 15.0, 2.0);
        let current = Camera::orbit(t.lo, t.hi, 256, 192, 20.0 + step, 15.0, 2.0);
        r.draw_fiblets(&scene, &previous, PipelineKind::Mesh, options, None)
            .unwrap();
        let depth = r.gbuffer.read_depth().unwrap();
        r.draw_fiblets(&scene, &current, PipelineKind::Mesh, options, None)
            .unwrap();
        let gpu = r.coverage().read().unwrap();
        let cpu = model_coverage(&depth, &previous, &current, scene.sphere_radius_mm(), grid);
        let differ = gpu
            .iter()
            .zip(&cpu)
            .filter(|(a, b)| (*a - *b).abs() > 1e-4)
            .count();
        let written = gpu.iter().filter(|&&v| v > 0.0).count();
        let culling = gpu.iter().filter(|&&v| v > 0.0 && v < 1.0).count();
        eprintln!(
            "step {step}°: {written} of {} texels written, {culling} below the far plane, {differ} differ from the model",
            gpu.len()
        );
        assert!(culling > 0, "step {step}°: the coverage culls nowhere");
        assert!(
            differ <= gpu.len() / 50,
            "step {step}°: {differ} texels differ"
        );
    }
    testing::assert_no_validation_messages(&ctx);
}

/// The compute backend with the paper's scheme (its coverage built from the shared G-buffer's
/// depth, which the resolve pass writes): the same claims as the mesh pipeline's on the same
/// scene, against the compute backend without culling.
#[test]
fn paper_culling_in_the_compute_backend() {
    use fiblet_gpu::compute::{ComputeRasterizer, Culling as ComputeCulling};
    use fiblet_gpu::gbuffer::GBuffer;
    let Some(ctx) = testing::context() else {
        return;
    };
    let t = tractogram(3000, 0.5);
    let mut params = fiblet_codec::EncodeParams::paper();
    params.points_per_fiblet = 12;
    let enc = fiblet_codec::encode(&t.points, &t.offsets, &params).expect("encode");
    let gbuffer = GBuffer::new(&ctx, 256, 256).unwrap();
    let scene =
        FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, gbuffer.bytes()).unwrap();
    let mut r = ComputeRasterizer::new(&ctx, &scene, &gbuffer).unwrap();
    // `render` cannot know the previous camera: it refuses the scheme rather than guess
    let cam0 = Camera::orbit(t.lo, t.hi, 256, 256, 20.0, 15.0, 2.0);
    assert!(r
        .render(&scene, &gbuffer, &cam0.view_proj(), ComputeCulling::Paper)
        .is_err());
    // `reference`: every fiblet, decoded in the paper scheme's rounding order
    let path = |r: &mut ComputeRasterizer, step: f32, frames: usize, reference: bool| {
        r.forget_previous_frame();
        (0..frames)
            .map(|i| {
                let cam = Camera::orbit(t.lo, t.hi, 256, 256, 20.0 + step * i as f32, 15.0, 2.0);
                let frame = if reference {
                    r.render_unculled_as(&scene, &gbuffer, &cam.view_proj(), ComputeCulling::Paper)
                } else {
                    r.render_camera(&scene, &gbuffer, &cam, ComputeCulling::Paper)
                };
                (gbuffer.read_fiber_ids().unwrap(), frame.unwrap().counters)
            })
            .collect::<Vec<_>>()
    };
    for (step, frames) in [(0.0, 2), (1.14, 6), (60.0, 5)] {
        let reference = path(&mut r, step, frames, true);
        let paper = path(&mut r, step, frames, false);
        let mut wrong = Vec::new();
        for (i, ((want, _), (got, n))) in reference.iter().zip(&paper).enumerate() {
            let w = want.iter().zip(got).filter(|(a, b)| a != b).count();
            eprintln!(
                "compute step {step}° frame {i}: {} of {} fiblets decoded, {} culled by \
                 coverage, {w} wrong pixels",
                n.decoded, n.tested, n.occlusion_culled
            );
            assert_eq!(u64::from(n.tested), scene.fiblet_count);
            if i == 0 {
                assert_eq!(
                    (n.occlusion_culled, w),
                    (0, 0),
                    "the first frame has no coverage"
                );
            } else if step < 30.0 {
                assert!(
                    u64::from(n.occlusion_culled) * 20 >= scene.fiblet_count,
                    "{step}°: coverage culled only {} of {} fiblets",
                    n.occlusion_culled,
                    scene.fiblet_count
                );
            }
            wrong.push(w);
        }
        if step == 0.0 {
            assert!(wrong.iter().all(|&w| w == 0), "still: {wrong:?}");
        } else if step < 30.0 {
            assert!(
                wrong.iter().all(|&w| w <= SLOW_WRONG_PIXELS_MAX),
                "1.14°/frame: {wrong:?} wrong pixels"
            );
        } else {
            assert!(wrong.iter().sum::<usize>() > 0, "60° jumps: {wrong:?}");
        }
    }
    testing::assert_no_validation_messages(&ctx);
}
