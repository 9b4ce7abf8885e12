//! The pipelines draw what the CPU reference draws, on lavapipe in CI (validation on).
#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

mod common;

use std::sync::Arc;

use ash::vk;
use common::{check, mesh_context, tractogram, views, Tracts, H, W};
use fiblet_gpu::buffer::{Buffer, BufferDesc, MemoryLocation};
use fiblet_gpu::camera::Camera;
use fiblet_gpu::cpu_raster::{compare_ids, rasterize_polylines};
use fiblet_gpu::limits::{MAX_POINTS_PER_FIBLET, MESH_WORKGROUP};
use fiblet_gpu::raster::{Culling, MeshOptions, PipelineKind, Renderer};
use fiblet_gpu::scene::{FibletScene, LinesScene};
use fiblet_gpu::{testing, Context};

/// A test device with mesh shaders; `None` (test skipped) without one, except under `CI=true`,
/// where a device without them fails the test.
#[test]
fn lines_pipeline_matches_cpu_reference() {
    let Some(ctx) = testing::context() else {
        return;
    };
    let t = tractogram(200, 0.5);
    let mut r = Renderer::new(&ctx, W, H).unwrap();
    let scene = LinesScene::new(&ctx, &t.points, &t.offsets, r.bytes()).unwrap();
    for (name, cam) in views(&t) {
        let stats = r.draw_lines(&scene, &cam).unwrap();
        assert_eq!(stats.segments, scene.segment_count);
        let gpu = r.gbuffer.read_fiber_ids().unwrap();
        let cpu = rasterize_polylines(&t.points, &t.offsets, cam.view_proj(), W, H);
        check(&ctx, &format!("lines, {name}"), &gpu, &cpu);
    }
}

fn encode(t: &Tracts, params: &fiblet_codec::EncodeParams) -> fiblet_codec::Encoded {
    fiblet_codec::encode(&t.points, &t.offsets, params).expect("encode")
}

/// The points of each block, in block order, from a decoder's per-fiber output.
fn per_block(enc: &fiblet_codec::Encoded, points: &[[f32; 3]]) -> Vec<Vec<[f32; 3]>> {
    let words = enc.header.block_words as usize;
    let mut out = Vec::new();
    let mut pos = 0usize;
    for b in enc.blocks.chunks_exact(words) {
        let meta = b[4] & 0xFF;
        let spare = (b[4] >> 8) & 0xFF;
        let count = ((meta & 63) | ((spare >> 7) << 6)) as usize;
        out.push(points[pos..pos + count].to_vec());
        pos += count;
    }
    assert_eq!(pos, points.len());
    out
}

fn captured_points(
    ctx: &Arc<Context>,
    r: &mut Renderer,
    scene: &FibletScene,
    cam: &Camera,
    kind: PipelineKind,
    prefix_width: u32,
) -> Vec<f32> {
    let capture = Buffer::new(
        ctx,
        &BufferDesc {
            name: "capture",
            size: scene.fiblet_count * u64::from(MAX_POINTS_PER_FIBLET) * 12,
            usage: vk::BufferUsageFlags::STORAGE_BUFFER,
            location: MemoryLocation::GpuToCpu,
        },
    )
    .unwrap();
    let options = MeshOptions {
        culling: Culling::None,
        prefix_width,
    };
    let stats = r
        .draw_fiblets(scene, cam, kind, options, Some(&capture))
        .unwrap();
    assert_eq!(stats.fiblets_decoded, scene.fiblet_count);
    assert_eq!(stats.segments, scene.segment_count);
    capture
        .read()
        .unwrap()
        .chunks_exact(4)
        .map(bytemuck::pod_read_unaligned)
        .collect()
}

/// Largest difference between captured and CPU-decoded points, in mm.
fn max_difference(captured: &[f32], blocks: &[Vec<[f32; 3]>]) -> f32 {
    let mut worst = 0.0f32;
    for (f, pts) in blocks.iter().enumerate() {
        for (v, p) in pts.iter().enumerate() {
            let c = (f * MAX_POINTS_PER_FIBLET as usize + v) * 3;
            for k in 0..3 {
                worst = worst.max((captured[c + k] - p[k]).abs());
            }
        }
    }
    worst
}

#[test]
fn mesh_decode_equals_cpu_decoders() {
    let Some(ctx) = mesh_context() else {
        return;
    };
    let t = tractogram(120, 0.5);
    let mut r = Renderer::new(&ctx, W, H).unwrap();
    let cam = Camera::orbit(t.lo, t.hi, W, H, 30.0, 20.0, 1.0);
    for params in [
        fiblet_codec::EncodeParams::paper(),
        fiblet_codec::EncodeParams::best(),
    ] {
        let enc = encode(&t, &params);
        let scene =
            FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, r.bytes()).unwrap();
        // the device's own subgroup width (8 on lavapipe), and a forced 32 as on NVIDIA
        let native = ctx.info.subgroup_size.min(MESH_WORKGROUP);
        for width in [0, 32] {
            let effective = if width == 0 { native } else { width };
            let (pts, _) = fiblet_codec::decode_parallel_prefix(
                &enc.header,
                &enc.blocks,
                &enc.fibers,
                effective,
            )
            .unwrap();
            let captured = captured_points(&ctx, &mut r, &scene, &cam, PipelineKind::Mesh, width);
            let d = max_difference(&captured, &per_block(&enc, &pts));
            eprintln!(
                "{:?} prefix width {effective}: max difference {d:e} mm",
                params.mode
            );
            // float32 rounding of coordinates of ~100 mm (one ulp = 7.6e-6 mm)
            assert!(
                d <= 3e-5,
                "{:?} width {effective}: GPU and CPU differ by {d} mm",
                params.mode
            );
        }
        let (pts, _) =
            fiblet_codec::decode_sequential(&enc.header, &enc.blocks, &enc.fibers).unwrap();
        let captured = captured_points(&ctx, &mut r, &scene, &cam, PipelineKind::MeshSerial, 0);
        let d = max_difference(&captured, &per_block(&enc, &pts));
        eprintln!("{:?} serial: max difference {d:e} mm", params.mode);
        assert!(
            d <= 3e-5,
            "{:?} serial: GPU and CPU differ by {d} mm",
            params.mode
        );
    }
    testing::assert_no_validation_messages(&ctx);
}

#[test]
fn mesh_pipeline_matches_cpu_reference() {
    let Some(ctx) = mesh_context() else {
        return;
    };
    let t = tractogram(200, 0.5);
    let enc = encode(&t, &fiblet_codec::EncodeParams::default());
    let width = ctx.info.subgroup_size.min(MESH_WORKGROUP);
    let (pts, offs) =
        fiblet_codec::decode_parallel_prefix(&enc.header, &enc.blocks, &enc.fibers, width).unwrap();
    let mut r = Renderer::new(&ctx, W, H).unwrap();
    let scene = FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, r.bytes()).unwrap();
    for (name, cam) in views(&t) {
        let cpu = rasterize_polylines(&pts, &offs, cam.view_proj(), W, H);
        for kind in [PipelineKind::Mesh, PipelineKind::MeshSerial] {
            let mut unculled = Vec::new();
            for culling in [Culling::None, Culling::Frustum] {
                let options = MeshOptions {
                    culling,
                    prefix_width: 0,
                };
                let stats = r.draw_fiblets(&scene, &cam, kind, options, None).unwrap();
                assert_eq!(stats.fiblets_tested, scene.fiblet_count);
                if culling == Culling::None {
                    assert_eq!(stats.segments, scene.segment_count);
                }
                let gpu = r.gbuffer.read_fiber_ids().unwrap();
                // frustum culling skips only fiblets that draw nothing
                if culling == Culling::None {
                    unculled = gpu.clone();
                } else {
                    assert_eq!(
                        gpu,
                        unculled,
                        "{} {name}: culling changed pixels",
                        kind.name()
                    );
                }
                check(
                    &ctx,
                    &format!(
                        "{}, {culling:?}, {name} ({} of {} fiblets decoded)",
                        kind.name(),
                        stats.fiblets_decoded,
                        stats.fiblets_tested
                    ),
                    &gpu,
                    &cpu,
                );
            }
        }
    }
}

/// A scene dense enough (small fiblets, a 128 × 128 image) that whole spheres hide behind
/// nearer fibers, and its renderer.
fn occluding_scene(ctx: &Arc<Context>) -> (Tracts, Renderer, FibletScene) {
    let t = tractogram(1500, 0.5);
    let mut params = fiblet_codec::EncodeParams::paper();
    params.points_per_fiblet = 12;
    let enc = encode(&t, &params);
    let r = Renderer::new(ctx, 128, 128).unwrap();
    let scene = FibletScene::new(ctx, &enc.header, &enc.blocks, &enc.fibers, r.bytes()).unwrap();
    (t, r, scene)
}

/// Two-pass occlusion culling never changes a pixel: the same camera path drawn with it and
/// without culling gives identical fiber ids, at 1.14° per frame and at 60° jumps.
#[test]
fn two_pass_culling_loses_no_pixel() {
    let Some(ctx) = mesh_context() else {
        return;
    };
    let (t, mut r, scene) = occluding_scene(&ctx);
    let (w, h) = (r.gbuffer.width, r.gbuffer.height);
    let mut occluded = 0;
    for (step, frames) in [(1.14f32, 6), (60.0, 6)] {
        for i in 0..frames {
            let cam = Camera::orbit(t.lo, t.hi, w, h, 20.0 + step * i as f32, 15.0, 1.3);
            let none = MeshOptions {
                culling: Culling::None,
                prefix_width: 0,
            };
            let two = MeshOptions {
                culling: Culling::TwoPass,
                prefix_width: 0,
            };
            r.draw_fiblets(&scene, &cam, PipelineKind::Mesh, none, None)
                .unwrap();
            let reference = r.gbuffer.read_fiber_ids().unwrap();
            let stats = r
                .draw_fiblets(&scene, &cam, PipelineKind::Mesh, two, None)
                .unwrap();
            let culled = r.gbuffer.read_fiber_ids().unwrap();
            let wrong = reference
                .iter()
                .zip(&culled)
                .filter(|(a, b)| a != b)
                .count();
            eprintln!(
                "step {step}° frame {i}: {} of {} fiblets decoded, {} occluded, {wrong} wrong pixels",
                stats.fiblets_decoded, stats.fiblets_tested, stats.culled_occlusion
            );
            assert_eq!(stats.fiblets_tested, scene.fiblet_count);
            assert_eq!(wrong, 0, "step {step}° frame {i}: {wrong} pixels differ");
            occluded += stats.culled_occlusion;
        }
    }
    assert!(occluded > 0, "occlusion culling never culled anything");
    testing::assert_no_validation_messages(&ctx);
}

/// Two-pass culling starts from "everything visible": its first frame tests every fiblet
/// against the depth of all of them, so the second frame already culls (starting from
/// "nothing visible" made the second frame decode everything again), and so does the second
/// frame after `forget_previous_frame`.
#[test]
fn two_pass_culling_culls_from_the_second_frame() {
    let Some(ctx) = mesh_context() else {
        return;
    };
    let (t, mut r, scene) = occluding_scene(&ctx);
    let (w, h) = (r.gbuffer.width, r.gbuffer.height);
    let two = MeshOptions {
        culling: Culling::TwoPass,
        prefix_width: 0,
    };
    for round in 0..2 {
        let decoded: Vec<u64> = (0..2)
            .map(|i| {
                let cam = Camera::orbit(t.lo, t.hi, w, h, 20.0 + 1.14 * i as f32, 15.0, 1.3);
                let stats = r
                    .draw_fiblets(&scene, &cam, PipelineKind::Mesh, two, None)
                    .unwrap();
                assert_eq!(stats.fiblets_tested, scene.fiblet_count);
                stats.fiblets_decoded
            })
            .collect();
        eprintln!(
            "round {round}: decoded {decoded:?} of {}",
            scene.fiblet_count
        );
        assert_eq!(
            decoded[0], scene.fiblet_count,
            "round {round}: the first frame draws all"
        );
        assert!(
            decoded[1] * 10 < scene.fiblet_count * 9,
            "round {round}: the second frame decoded {} of {}",
            decoded[1],
            scene.fiblet_count
        );
        r.forget_previous_frame();
    }
    testing::assert_no_validation_messages(&ctx);
}

/// Far level of detail draws far fiblets as one segment each: fewer segments, a similar image.
#[test]
fn far_lod_draws_one_segment_per_small_fiblet() {
    let Some(ctx) = mesh_context() else {
        return;
    };
    let t = tractogram(200, 0.5);
    let mut params = fiblet_codec::EncodeParams::paper();
    params.points_per_fiblet = 12;
    let enc = encode(&t, &params);
    let mut r = Renderer::new(&ctx, W, H).unwrap();
    let scene = FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, r.bytes()).unwrap();
    // far away: the tractogram spans about a fifth of the image
    let cam = Camera::orbit(t.lo, t.hi, W, H, 30.0, 20.0, 0.2);
    let options = MeshOptions {
        culling: Culling::None,
        prefix_width: 0,
    };
    let full = r
        .draw_fiblets(&scene, &cam, PipelineKind::Mesh, options, None)
        .unwrap();
    let full_ids = r.gbuffer.read_fiber_ids().unwrap();
    r.set_far_lod(true);
    let lod = r
        .draw_fiblets(&scene, &cam, PipelineKind::Mesh, options, None)
        .unwrap();
    let lod_ids = r.gbuffer.read_fiber_ids().unwrap();
    r.set_far_lod(false);
    eprintln!(
        "LOD: {} of {} fiblets as one segment, {} segments instead of {}, {:.1} % pixels agree",
        lod.culled_lod,
        lod.fiblets_tested,
        lod.segments,
        full.segments,
        100.0 * compare_ids(&full_ids, &lod_ids).ratio()
    );
    assert_eq!(full.culled_lod, 0);
    assert!(lod.culled_lod > 0);
    assert!(lod.segments < full.segments);
    assert!(lod_ids.iter().any(|&v| v != 0));
    testing::assert_no_validation_messages(&ctx);
}

/// Lines that leave the view through each side are drawn like the CPU reference by the mesh
/// pipelines. On lavapipe this needs the mesh shader's own clipping: Mesa's draw module
/// rasterizes a mesh-shader line vertex outside x/y at its raw clip coordinates (a stub toward
/// the image's top-left, cut short by the depth test, and the true end missing).
#[test]
fn mesh_lines_leaving_the_view_match_cpu_reference() {
    let Some(ctx) = mesh_context() else {
        return;
    };
    let cam = Camera::orbit([-10.0; 3], [10.0; 3], W, H, 0.0, 0.0, 1.0);
    let vp = cam.view_proj();
    let inv = vp.inverse();
    let world = |x: f32, y: f32| {
        let p = inv * glam::Vec4::new(x, y, 0.5, 1.0);
        p.truncate() / p.w
    };
    // NDC start (inside) → end (outside right, left, bottom, top), 0.5 mm steps
    let ends = [
        ((-0.5, -0.2), (3.0, 0.6)),
        ((0.4, 0.3), (-2.5, -0.4)),
        ((0.1, -0.6), (0.7, 2.8)),
        ((-0.3, 0.5), (-0.9, -3.0)),
    ];
    let mut points = Vec::new();
    let mut offsets = vec![0u64];
    for ((ax, ay), (bx, by)) in ends {
        let (a, b) = (world(ax, ay), world(bx, by));
        let n = ((b - a).length() / 0.5).ceil() as usize;
        points.extend((0..=n).map(|i| (a + (b - a) * (i as f32 / n as f32)).to_array()));
        offsets.push(points.len() as u64);
    }
    let enc =
        fiblet_codec::encode(&points, &offsets, &fiblet_codec::EncodeParams::paper()).unwrap();
    let width = ctx.info.subgroup_size.min(MESH_WORKGROUP);
    let (pts, offs) =
        fiblet_codec::decode_parallel_prefix(&enc.header, &enc.blocks, &enc.fibers, width).unwrap();
    let cpu = rasterize_polylines(&pts, &offs, vp, W, H);
    let mut r = Renderer::new(&ctx, W, H).unwrap();
    let scene = FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, r.bytes()).unwrap();
    let options = MeshOptions {
        culling: Culling::None,
        prefix_width: 0,
    };
    for kind in [PipelineKind::Mesh, PipelineKind::MeshSerial] {
        r.draw_fiblets(&scene, &cam, kind, options, None).unwrap();
        let gpu = r.gbuffer.read_fiber_ids().unwrap();
        let wrong = gpu.iter().zip(&cpu).filter(|(a, b)| a != b).count();
        let covered = cpu.iter().filter(|&&v| v != 0).count();
        eprintln!("{}: {wrong} of {covered} pixels differ", kind.name());
        assert!(covered > 400, "only {covered} pixels covered");
        // lavapipe: only a rasterization tie the vertex path shares (without the workaround,
        // 21 pixels: a stub per line and its true end missing)
        assert!(
            wrong <= ends.len(),
            "{}: {wrong} pixels differ",
            kind.name()
        );
    }
    testing::assert_no_validation_messages(&ctx);
}
