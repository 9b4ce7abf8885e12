//! The compute rasterizer draws what the CPU reference draws, and two-pass culling never drops
//! a visible pixel (lavapipe in CI, validation on; fails without a device under CI=true).

#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

mod common;

use common::{check, tractogram, views, Tracts, H, W};
use fiblet_gpu::camera::Camera;
use fiblet_gpu::compute::{ComputeRasterizer, Culling, Decode};
use fiblet_gpu::cpu_raster::rasterize_polylines;
use fiblet_gpu::gbuffer::GBuffer;
use fiblet_gpu::scene::FibletScene;
use fiblet_gpu::testing;
use fiblet_gpu::Context;
use std::sync::Arc;

#[test]
fn compute_pipeline_matches_cpu_reference() {
    let Some(ctx) = testing::context() else {
        return;
    };
    let t = tractogram(200, 0.5);
    let gbuffer = GBuffer::new(&ctx, W, H).unwrap();
    let subgroup = ctx.info.subgroup_size;
    // Every decode draws the same: one fiblet per lane (the sequential order), two or more
    // fiblets per subgroup, the whole subgroup on one fiblet, the per-batch choice between
    // one lane a fiblet (many survivors) and the whole subgroup (a few), and the default, one
    // lane a fiblet without occlusion culling and the whole subgroup with it.
    let decodes: Vec<Decode> = [1, 2, subgroup / 2, subgroup]
        .into_iter()
        .filter(|&g| g >= 1)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .map(Decode::Lanes)
        .chain([Decode::PerBatch, Decode::PerScheme])
        .collect();
    for (params, decode) in [
        fiblet_codec::EncodeParams::paper(),
        fiblet_codec::EncodeParams::best(),
    ]
    .into_iter()
    .flat_map(|p| decodes.iter().map(move |&d| (p.clone(), d)))
    {
        let enc = fiblet_codec::encode(&t.points, &t.offsets, &params).expect("encode");
        let scene =
            FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, gbuffer.bytes()).unwrap();
        let r = ComputeRasterizer::with_decode(&ctx, &scene, &gbuffer, decode).unwrap();
        assert_eq!(r.decode(), decode);
        let (mut by_lane, mut by_group) = (0u64, 0u64);
        for (name, cam) in views(&t) {
            for culling in [Culling::None, Culling::Frustum, Culling::TwoPass] {
                // The shader decodes in the parallel-prefix order of its lanes per fiblet; the
                // per-batch choice mixes that with the sequential order, equal to float32
                // rounding.
                let order = match decode {
                    Decode::PerBatch => 1,
                    _ => r.lanes_for(culling),
                };
                let (pts, offs) = fiblet_codec::decode_parallel_prefix(
                    &enc.header,
                    &enc.blocks,
                    &enc.fibers,
                    order,
                )
                .unwrap();
                let cpu = rasterize_polylines(&pts, &offs, cam.view_proj(), W, H);
                let n = r
                    .render(&scene, &gbuffer, &cam.view_proj(), culling)
                    .unwrap()
                    .counters;
                assert_eq!(n.tested as u64, scene.fiblet_count);
                if culling == Culling::None {
                    assert_eq!(n.decoded as u64, scene.fiblet_count);
                    assert_eq!(n.segments, scene.segment_count);
                }
                match (decode, culling) {
                    (Decode::Lanes(1), _) => assert_eq!(n.lane_decoded, n.decoded),
                    (Decode::Lanes(_), _) => assert_eq!(n.lane_decoded, 0),
                    (Decode::PerScheme, Culling::None | Culling::Frustum) => {
                        assert_eq!(n.lane_decoded, n.decoded, "{n:?}")
                    }
                    (Decode::PerScheme, _) => assert_eq!(n.lane_decoded, 0, "{n:?}"),
                    (Decode::PerBatch, _) => {
                        // full batches go one fiblet a lane; frustum-culled views leave
                        // sparse batches to the groups
                        if culling == Culling::None {
                            assert!(n.lane_decoded * 10 >= n.decoded * 9, "{n:?}");
                        }
                        by_lane += u64::from(n.lane_decoded);
                        by_group += u64::from(n.decoded - n.lane_decoded);
                    }
                }
                let gpu = gbuffer.read_fiber_ids().unwrap();
                let what = format!("{:?} {decode:?} {name} {culling:?}", params.mode);
                check(&ctx, &what, &gpu, &cpu);
                // Same decode order and raster rule as the reference: only exact ties (a line
                // through a diamond's corner) and one-ulp frames may differ.
                let a = fiblet_gpu::cpu_raster::compare_ids(&gpu, &cpu);
                assert!(a.ratio() >= 0.999, "{what}: {:.5} agree", a.ratio());
                // Depth and tangent are written exactly where a fiber is.
                let depth = gbuffer.read_depth().unwrap();
                let tangent = gbuffer
                    .tangent
                    .download(fiblet_gpu::gbuffer::LAYOUT)
                    .unwrap();
                for (i, &id) in gpu.iter().enumerate() {
                    let tw = u32::from_le_bytes(tangent[4 * i..4 * i + 4].try_into().unwrap());
                    if id == 0 {
                        assert_eq!((depth[i], tw), (1.0, 0), "pixel {i}");
                    } else {
                        assert!((0.0..=1.0).contains(&depth[i]) && tw != 0, "pixel {i}");
                    }
                }
            }
        }
        if decode == Decode::PerBatch {
            assert!(
                by_lane > 0 && by_group > 0,
                "{by_lane} by lane, {by_group} by group"
            );
        }
    }
}

/// The CPU twin of `unpack_direction` in shaders/common.glsl.
fn unpack_direction(p: u32) -> glam::Vec3 {
    let e = glam::Vec2::new(
        ((p & 0xFFFF) as i16 as f32 / 32767.0).max(-1.0),
        ((p >> 16) as i16 as f32 / 32767.0).max(-1.0),
    );
    let mut d = glam::Vec3::new(e.x, e.y, 1.0 - e.x.abs() - e.y.abs());
    if d.z < 0.0 {
        let sx = if d.x >= 0.0 { 1.0 } else { -1.0 };
        let sy = if d.y >= 0.0 { 1.0 } else { -1.0 };
        (d.x, d.y) = ((1.0 - e.y.abs()) * sx, (1.0 - e.x.abs()) * sy);
    }
    d.normalize()
}

#[test]
fn compute_tangents_follow_the_fibers() {
    let Some(ctx) = testing::context() else {
        return;
    };
    let t = tractogram(60, 0.5);
    let gbuffer = GBuffer::new(&ctx, W, H).unwrap();
    let enc = fiblet_codec::encode(&t.points, &t.offsets, &fiblet_codec::EncodeParams::best())
        .expect("encode");
    let scene =
        FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, gbuffer.bytes()).unwrap();
    let r = ComputeRasterizer::new(&ctx, &scene, &gbuffer).unwrap();
    let cam = Camera::orbit(t.lo, t.hi, W, H, 30.0, 20.0, 1.0);
    r.render(&scene, &gbuffer, &cam.view_proj(), Culling::None)
        .unwrap();
    let ids = gbuffer.read_fiber_ids().unwrap();
    let tangent = gbuffer
        .tangent
        .download(fiblet_gpu::gbuffer::LAYOUT)
        .unwrap();
    // Every covered pixel's tangent is close to the direction of some segment of its fiber.
    let mut checked = 0;
    for (i, &id) in ids.iter().enumerate() {
        if id == 0 {
            continue;
        }
        let tw = u32::from_le_bytes(tangent[4 * i..4 * i + 4].try_into().unwrap());
        let fiber = &t.points[t.offsets[id as usize - 1] as usize..t.offsets[id as usize] as usize];
        let mine = unpack_direction(tw);
        let best = fiber
            .windows(2)
            .map(|s| {
                (glam::Vec3::from(s[1]) - glam::Vec3::from(s[0]))
                    .normalize_or_zero()
                    .dot(mine)
            })
            .fold(f32::NEG_INFINITY, f32::max);
        // Within ~8° of a segment of the fiber (decoded vs original points, snorm16 packing).
        assert!(
            best > 0.99,
            "pixel {i}: tangent {mine} far from fiber {} ({best})",
            id - 1
        );
        checked += 1;
    }
    assert!(checked > 500, "{checked} pixels");
    testing::assert_no_validation_messages(&ctx);
}

/// A scene dense enough at 128 × 128 that fiblets hide behind others (short steps: small
/// spheres), and its G-buffer.
fn occluding_scene(ctx: &Arc<Context>) -> (Tracts, GBuffer, FibletScene) {
    let t = tractogram(2000, 0.25);
    let gbuffer = GBuffer::new(ctx, 128, 128).unwrap();
    let enc = fiblet_codec::encode(&t.points, &t.offsets, &fiblet_codec::EncodeParams::paper())
        .expect("encode");
    let scene =
        FibletScene::new(ctx, &enc.header, &enc.blocks, &enc.fibers, gbuffer.bytes()).unwrap();
    (t, gbuffer, scene)
}

#[test]
fn two_pass_culling_loses_no_pixel() {
    let Some(ctx) = testing::context() else {
        return;
    };
    let (t, gbuffer, scene) = occluding_scene(&ctx);
    let (w, h) = (gbuffer.width, gbuffer.height);
    let r = ComputeRasterizer::new(&ctx, &scene, &gbuffer).unwrap();
    // 1.14° steps (the paper's protocol), then 60° jumps (the paper's failure case), from a
    // zoomed view where occlusion and the frustum both matter.
    let mut azimuths: Vec<f32> = (0..12).map(|i| i as f32 * 1.14).collect();
    azimuths.extend((1..=6).map(|i| 12.0 * 1.14 + i as f32 * 60.0));
    let mut occluded = 0u64;
    let mut decoded = 0u64;
    for (frame, &az) in azimuths.iter().enumerate() {
        let cam = Camera::orbit(t.lo, t.hi, w, h, az, 15.0, 1.3);
        // unculled, in the rounding order of the culled frame
        r.render_unculled_as(&scene, &gbuffer, &cam.view_proj(), Culling::TwoPass)
            .unwrap();
        let full = gbuffer.read_fiber_ids().unwrap();
        let n = r
            .render(&scene, &gbuffer, &cam.view_proj(), Culling::TwoPass)
            .unwrap()
            .counters;
        let culled = gbuffer.read_fiber_ids().unwrap();
        let wrong = full.iter().zip(&culled).filter(|(a, b)| a != b).count();
        eprintln!("frame {frame} azimuth {az:.2}: {n:?}, {wrong} wrong pixels");
        assert_eq!(
            wrong, 0,
            "frame {frame} (azimuth {az}): {wrong} pixels differ"
        );
        assert_eq!(n.tested as u64, scene.fiblet_count);
        if frame > 0 {
            occluded += u64::from(n.occlusion_culled);
            decoded += u64::from(n.decoded);
        }
    }
    assert!(occluded > 0, "occlusion culling never culled anything");
    assert!(decoded < (azimuths.len() as u64 - 1) * scene.fiblet_count);
    testing::assert_no_validation_messages(&ctx);
}

/// Two-pass culling starts from "everything visible", so its second frame already culls, and
/// again after `forget_previous_frame` (from "nothing visible", the second frame decoded
/// everything again).
#[test]
fn two_pass_culling_culls_from_the_second_frame() {
    let Some(ctx) = testing::context() else {
        return;
    };
    let (t, gbuffer, scene) = occluding_scene(&ctx);
    let (w, h) = (gbuffer.width, gbuffer.height);
    let mut r = ComputeRasterizer::new(&ctx, &scene, &gbuffer).unwrap();
    for round in 0..2 {
        let decoded: Vec<u64> = (0..2)
            .map(|i| {
                let cam = Camera::orbit(t.lo, t.hi, w, h, 1.14 * i as f32, 15.0, 1.3);
                let n = r
                    .render_camera(&scene, &gbuffer, &cam, Culling::TwoPass)
                    .unwrap()
                    .counters;
                u64::from(n.decoded)
            })
            .collect();
        eprintln!(
            "round {round}: decoded {decoded:?} of {}",
            scene.fiblet_count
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

/// Far level of detail: far fiblets become one segment each (fewer segments, counted), near
/// ones keep every segment, and it is off unless asked for.
#[test]
fn compute_far_lod_draws_one_segment_per_small_fiblet() {
    let Some(ctx) = testing::context() else {
        return;
    };
    let t = tractogram(200, 0.5);
    let mut params = fiblet_codec::EncodeParams::paper();
    params.points_per_fiblet = 12;
    let enc = fiblet_codec::encode(&t.points, &t.offsets, &params).expect("encode");
    let gbuffer = GBuffer::new(&ctx, W, H).unwrap();
    let scene =
        FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, gbuffer.bytes()).unwrap();
    let mut r = ComputeRasterizer::new(&ctx, &scene, &gbuffer).unwrap();
    let draw = |r: &ComputeRasterizer, zoom: f32| {
        let cam = Camera::orbit(t.lo, t.hi, W, H, 30.0, 20.0, zoom);
        let n = r
            .render(&scene, &gbuffer, &cam.view_proj(), Culling::None)
            .unwrap()
            .counters;
        (n, gbuffer.read_fiber_ids().unwrap())
    };
    // far away: the tractogram spans about a fifth of the image
    let (full, full_ids) = draw(&r, 0.2);
    r.set_far_lod(true);
    let (lod, lod_ids) = draw(&r, 0.2);
    let (near, _) = draw(&r, 1.0);
    r.set_far_lod(false);
    let (off_again, _) = draw(&r, 0.2);
    let agree = fiblet_gpu::cpu_raster::compare_ids(&full_ids, &lod_ids).ratio();
    eprintln!(
        "compute LOD: {} of {} fiblets as one segment, {} segments instead of {}, near {} \
         of {}, {:.1} % pixels agree",
        lod.lod,
        lod.tested,
        lod.segments,
        full.segments,
        near.lod,
        near.tested,
        100.0 * agree
    );
    assert_eq!((full.lod, off_again.lod), (0, 0));
    assert_eq!(off_again.segments, full.segments);
    assert!(lod.lod > 0);
    assert_eq!(lod.decoded, full.decoded, "LOD fiblets are still drawn");
    // Each LOD fiblet draws one segment instead of its own count - 1 plus the join.
    assert!(lod.segments + u64::from(lod.lod) <= full.segments);
    assert!(near.lod < lod.lod, "near fiblets keep their detail");
    assert!(lod_ids.iter().any(|&v| v != 0));
    assert!(agree > 0.3, "{agree}");
    testing::assert_no_validation_messages(&ctx);
}

/// Streams of more than the mesh shader's 60 points per fiblet (up to the codec's 124) upload
/// and draw in the compute backend like the CPU reference; the mesh pipeline refuses them with
/// a clear error instead of drawing a clamped decode.
#[test]
fn compute_draws_124_points_per_fiblet_and_mesh_refuses() {
    let Some(ctx) = testing::context() else {
        return;
    };
    let t = tractogram(200, 0.5);
    let gbuffer = GBuffer::new(&ctx, W, H).unwrap();
    let mut params = fiblet_codec::EncodeParams::paper();
    params.points_per_fiblet = 124;
    let enc = fiblet_codec::encode(&t.points, &t.offsets, &params).expect("encode");
    let scene =
        FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, gbuffer.bytes()).unwrap();
    assert_eq!(scene.points_per_fiblet, 124);
    for group in [1, ctx.info.subgroup_size] {
        let r =
            ComputeRasterizer::with_decode(&ctx, &scene, &gbuffer, Decode::Lanes(group)).unwrap();
        let (pts, offs) =
            fiblet_codec::decode_parallel_prefix(&enc.header, &enc.blocks, &enc.fibers, group)
                .unwrap();
        for (name, cam) in views(&t) {
            let cpu = rasterize_polylines(&pts, &offs, cam.view_proj(), W, H);
            let n = r
                .render(&scene, &gbuffer, &cam.view_proj(), Culling::None)
                .unwrap()
                .counters;
            assert_eq!(n.segments, scene.segment_count);
            let gpu = gbuffer.read_fiber_ids().unwrap();
            let what = format!("N = 124, {group} lanes, {name}");
            check(&ctx, &what, &gpu, &cpu);
            let a = fiblet_gpu::cpu_raster::compare_ids(&gpu, &cpu);
            assert!(a.ratio() >= 0.999, "{what}: {:.5} agree", a.ratio());
        }
    }
    if ctx.info.mesh_shader {
        let mut renderer = fiblet_gpu::raster::Renderer::new(&ctx, W, H).unwrap();
        let cam = Camera::orbit(t.lo, t.hi, W, H, 30.0, 20.0, 1.0);
        let options = fiblet_gpu::raster::MeshOptions {
            culling: fiblet_gpu::raster::Culling::None,
            prefix_width: 0,
        };
        let err = renderer
            .draw_fiblets(
                &scene,
                &cam,
                fiblet_gpu::raster::PipelineKind::Mesh,
                options,
                None,
            )
            .unwrap_err()
            .to_string();
        assert!(err.contains("124 points per fiblet"), "{err}");
    }
    testing::assert_no_validation_messages(&ctx);
}
