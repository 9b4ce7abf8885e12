//! Cuts, criteria, picking and shading on both fiblet backends, against the CPU reference
//! rasterizer with independent predicates (analytic boxes, ray-parity mesh inside tests, host
//! criteria), on lavapipe in CI with validation on.

#![allow(clippy::unwrap_used)] // tests may unwrap (docs/TEAM.md)

#[allow(dead_code)]
mod common;

use common::{tractogram, Tracts, H, W};
use fiblet_gpu::camera::Camera;
use fiblet_gpu::compute::{ComputeRasterizer, Culling};
use fiblet_gpu::cpu_raster::{
    compare_ids, rasterize_polylines_depth_where, rasterize_polylines_where,
};
use fiblet_gpu::criteria::{self, Criteria};
use fiblet_gpu::gbuffer::GBuffer;
use fiblet_gpu::interact::{Cut, CutShape, Interaction, Remove};
use fiblet_gpu::raster::{MeshOptions, PipelineKind, Renderer};
use fiblet_gpu::scene::FibletScene;
use fiblet_gpu::shade::{ColourBy, ShadeOptions, Shader};
use fiblet_gpu::surface::{SurfaceSdf, TriMesh};
use fiblet_gpu::{testing, Context};
use std::sync::Arc;

struct Setup {
    ctx: Arc<Context>,
    t: Tracts,
    enc: fiblet_codec::Encoded,
    /// The points as the compute backend's default decode orders them (whole subgroup).
    decoded: (Vec<[f32; 3]>, Vec<u64>),
    scene: FibletScene,
    gbuffer: GBuffer,
    camera: Camera,
}

fn setup() -> Option<Setup> {
    let ctx = testing::context()?;
    let t = tractogram(150, 0.5);
    let enc =
        fiblet_codec::encode(&t.points, &t.offsets, &fiblet_codec::EncodeParams::paper()).unwrap();
    let decoded = fiblet_codec::decode_parallel_prefix(
        &enc.header,
        &enc.blocks,
        &enc.fibers,
        ctx.info.subgroup_size,
    )
    .unwrap();
    let gbuffer = GBuffer::new(&ctx, W, H).unwrap();
    let scene =
        FibletScene::new(&ctx, &enc.header, &enc.blocks, &enc.fibers, gbuffer.bytes()).unwrap();
    let camera = Camera::orbit(t.lo, t.hi, W, H, 30.0, 20.0, 1.0);
    Some(Setup {
        ctx,
        t,
        enc,
        decoded,
        scene,
        gbuffer,
        camera,
    })
}

fn centre(t: &Tracts) -> [f32; 3] {
    [0, 1, 2].map(|k| (t.lo[k] + t.hi[k]) * 0.5)
}

/// Draws with the compute backend and the given cuts and states; returns ids and depth.
fn compute_frame(
    s: &Setup,
    cuts: &[Cut],
    states: Option<&[u32]>,
    culling: Culling,
) -> (Vec<u32>, Vec<f32>, u32) {
    let mut r = ComputeRasterizer::new(&s.ctx, &s.scene, &s.gbuffer).unwrap();
    r.interaction_mut().set_cuts(cuts).unwrap();
    if let Some(st) = states {
        r.interaction_mut().set_states(st).unwrap();
    }
    let mut removed = 0;
    // Two frames, so that two-pass culling runs with last frame's visibility too.
    for _ in 0..2 {
        removed = r
            .render_camera(&s.scene, &s.gbuffer, &s.camera, culling)
            .unwrap()
            .counters
            .removed;
    }
    (
        s.gbuffer.read_fiber_ids().unwrap(),
        s.gbuffer.read_depth().unwrap(),
        removed,
    )
}

fn mesh_frame(s: &Setup, cuts: &[Cut], states: Option<&[u32]>) -> Option<Vec<u32>> {
    mesh_frame_depth(s, cuts, states).map(|(ids, _)| ids)
}

fn mesh_frame_depth(
    s: &Setup,
    cuts: &[Cut],
    states: Option<&[u32]>,
) -> Option<(Vec<u32>, Vec<f32>)> {
    if !s.ctx.info.mesh_shader {
        return None;
    }
    let mut r = Renderer::new(&s.ctx, W, H).unwrap();
    let mut i = Interaction::new(&s.ctx, s.scene.fiber_count, s.scene.box_).unwrap();
    i.set_cuts(cuts).unwrap();
    if let Some(st) = states {
        i.set_states(st).unwrap();
    }
    r.set_interaction(Some(i));
    let opts = MeshOptions {
        culling: fiblet_gpu::raster::Culling::Frustum,
        prefix_width: 0,
    };
    r.draw_fiblets(&s.scene, &s.camera, PipelineKind::Mesh, opts, None)
        .unwrap();
    Some((
        r.gbuffer.read_fiber_ids().unwrap(),
        r.gbuffer.read_depth().unwrap(),
    ))
}

/// The GPU image and the CPU reference (`cpu`: ids and depths) differ only at the cut's
/// boundary: a pixel that differs shows, in one of the two, a point within `tol` mm of it
/// (the backend clips segments at planes, the reference tests pixel centres); a few interior
/// pixels may differ by float32 ties.
fn assert_differs_only_at_the_boundary(
    s: &Setup,
    ids: &[u32],
    depth: &[f32],
    cpu: &(Vec<u32>, Vec<f32>),
    dist: &dyn Fn([f32; 3]) -> f32,
    tol: f32,
    what: &str,
) {
    // Lavapipe's line rasterizer (mesh pipeline) agrees with the reference less closely than
    // the compute rasterizer, which follows it operation for operation.
    let permille = if what.starts_with("mesh") { 10 } else { 3 };
    let near = |x: u32, y: u32, z: f32| {
        z.is_finite()
            && z < 1.0
            && dist(fiblet_gpu::shade::unproject(&s.camera, x, y, z).to_array()) <= tol
    };
    let (mut covered, mut interior) = (0usize, 0usize);
    for k in 0..ids.len() {
        let (x, y) = (k as u32 % W, k as u32 / W);
        if ids[k] != 0 || cpu.0[k] != 0 {
            covered += 1;
        }
        if ids[k] != cpu.0[k] && !near(x, y, depth[k]) && !near(x, y, cpu.1[k]) {
            interior += 1;
        }
    }
    assert!(covered > 500, "{what}: {covered} pixels");
    assert!(
        interior * 1000 <= covered * permille,
        "{what}: {interior} of {covered} pixels differ from the CPU away from the cut"
    );
}

/// Every fiber pixel's 3-D point survives the cuts by the exact predicate, but within `tol`
/// mm of the cut surface (`dist`).
fn assert_points_survive(
    s: &Setup,
    ids: &[u32],
    depth: &[f32],
    removed: &dyn Fn([f32; 3]) -> bool,
    dist: &dyn Fn([f32; 3]) -> f32,
    tol: f32,
    what: &str,
) {
    let mut bad = 0;
    let mut drawn = 0;
    for y in 0..H {
        for x in 0..W {
            let i = (y * W + x) as usize;
            if ids[i] == 0 {
                continue;
            }
            drawn += 1;
            let p = fiblet_gpu::shade::unproject(&s.camera, x, y, depth[i]).to_array();
            if removed(p) && dist(p) > tol {
                bad += 1;
            }
        }
    }
    assert!(drawn > 500, "{what}: {drawn} pixels drawn");
    assert_eq!(
        bad, 0,
        "{what}: {bad} of {drawn} pixels show a removed point"
    );
}

#[test]
fn box_and_plane_cuts_leave_exactly_the_points_outside() {
    let Some(s) = setup() else { return };
    let c = centre(&s.t);
    let half = [0, 1, 2].map(|k| (s.t.hi[k] - s.t.lo[k]) * 0.25);
    let lo = [0, 1, 2].map(|k| c[k] - half[k]);
    let hi = [0, 1, 2].map(|k| c[k] + half[k]);
    let in_box = move |p: [f32; 3]| (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]);
    let box_dist = move |p: [f32; 3]| {
        (0..3)
            .map(|k| (p[k] - lo[k]).abs().min((p[k] - hi[k]).abs()))
            .fold(f32::INFINITY, f32::min)
    };
    // A pixel at this view spans about span / W mm: the boundary tolerance is two of them.
    let px_mm = (s.t.hi[0] - s.t.lo[0]).max(s.t.hi[2] - s.t.lo[2]) / W as f32 * 2.5;
    let (pts, offs) = (&s.decoded.0, &s.decoded.1);
    let vp = s.camera.view_proj();
    for remove in [Remove::Inside, Remove::Outside] {
        let cut = Cut::new(CutShape::aabb(lo, hi), remove);
        let removed = move |p: [f32; 3]| in_box(p) == (remove == Remove::Inside);
        let cpu = rasterize_polylines_depth_where(pts, offs, vp, W, H, &|_| true, &|p| !removed(p));
        for culling in [Culling::None, Culling::Frustum, Culling::TwoPass] {
            let (ids, depth, n_removed) =
                compute_frame(&s, std::slice::from_ref(&cut), None, culling);
            let what = format!("compute {culling:?} box {remove:?}");
            assert_points_survive(&s, &ids, &depth, &removed, &box_dist, px_mm, &what);
            assert_differs_only_at_the_boundary(&s, &ids, &depth, &cpu, &box_dist, px_mm, &what);
            if remove == Remove::Outside {
                assert!(
                    n_removed > 0,
                    "{what}: culling removed no fiblet before decode"
                );
            }
        }
        if let Some((ids, depth)) = mesh_frame_depth(&s, std::slice::from_ref(&cut), None) {
            let what = format!("mesh box {remove:?}");
            assert_points_survive(&s, &ids, &depth, &removed, &box_dist, px_mm, &what);
            assert_differs_only_at_the_boundary(&s, &ids, &depth, &cpu, &box_dist, px_mm, &what);
        }
    }
    // A clip plane x > centre and a slab in z: both keep their region.
    let cuts = vec![
        Cut::new(
            CutShape::HalfSpace {
                normal: [1.0, 0.0, 0.0],
                offset: -c[0],
            },
            Remove::Outside,
        ),
        Cut::new(
            CutShape::Slab {
                normal: [0.0, 0.0, 1.0],
                offset: -c[2],
                half_width: half[2],
            },
            Remove::Outside,
        ),
    ];
    let removed = |p: [f32; 3]| p[0] < c[0] || (p[2] - c[2]).abs() > half[2];
    let dist = |p: [f32; 3]| {
        (p[0] - c[0])
            .abs()
            .min(((p[2] - c[2]).abs() - half[2]).abs())
    };
    let (ids, depth, _) = compute_frame(&s, &cuts, None, Culling::TwoPass);
    assert_points_survive(&s, &ids, &depth, &removed, &dist, px_mm, "plane + slab");
    let cpu = rasterize_polylines_depth_where(pts, offs, vp, W, H, &|_| true, &|p| !removed(p));
    assert_differs_only_at_the_boundary(&s, &ids, &depth, &cpu, &dist, px_mm, "plane + slab");
    testing::assert_no_validation_messages(&s.ctx);
}

/// A mesh written by trimesh (tests/data/meshes), scaled by `scale` and moved to `centre`.
fn trimesh_fixture(file: &str, centre: [f32; 3], scale: f32) -> TriMesh {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/meshes")
        .join(file);
    let s = fiblet_format::surface::read_surface(&path).unwrap();
    TriMesh {
        vertices: s
            .vertices
            .iter()
            .map(|v| [0, 1, 2].map(|k| centre[k] + scale * v[k]))
            .collect(),
        triangles: s.triangles,
    }
}

#[test]
fn trimesh_files_read_the_same_in_every_format() {
    for (name, triangles) in [("sphere", 1280), ("cube", 12)] {
        let mut soups: Vec<Vec<[[i64; 3]; 3]>> = Vec::new();
        for ext in [".obj", ".ply", "_ascii.ply", ".stl", "_ascii.stl"] {
            let m = trimesh_fixture(&format!("{name}{ext}"), [0.0; 3], 1.0);
            assert_eq!(m.triangles.len(), triangles, "{name}{ext}");
            // Triangles as corner coordinates (STL shares no vertices), rounded to 1e-5.
            let mut soup: Vec<[[i64; 3]; 3]> = m
                .triangles
                .iter()
                .map(|t| t.map(|v| m.vertices[v as usize].map(|c| (c * 1e5).round() as i64)))
                .collect();
            soup.sort();
            soups.push(soup);
        }
        for s in &soups[1..] {
            assert_eq!(s, &soups[0], "{name}");
        }
    }
}

#[test]
fn mesh_cut_matches_the_exact_inside_test() {
    let Some(s) = setup() else { return };
    let c = centre(&s.t);
    let r = (s.t.hi[0] - s.t.lo[0]) * 0.25;
    let px_mm = (s.t.hi[0] - s.t.lo[0]).max(s.t.hi[2] - s.t.lo[2]) / W as f32 * 2.5;
    let (pts, offs) = (&s.decoded.0, &s.decoded.1);
    let cv = glam::Vec3::from(c);
    for file in [
        "sphere.obj",
        "sphere.ply",
        "sphere_ascii.stl",
        "cube.stl",
        "cube_ascii.ply",
        "cube.obj",
    ] {
        let mesh = trimesh_fixture(file, c, r);
        let sdf = Arc::new(SurfaceSdf::build(&mesh, 96).unwrap());
        let cube = file.starts_with("cube");
        // Distance to the analytic surface the mesh approximates (within its tessellation).
        let dist = move |p: [f32; 3]| {
            let d = glam::Vec3::from(p) - cv;
            if cube {
                (d.abs().max_element() - r).abs()
            } else {
                (d.length() - r).abs()
            }
        };
        for remove in [Remove::Inside, Remove::Outside] {
            let cut = Cut::new(CutShape::Mesh(sdf.clone()), remove);
            let removed = |p: [f32; 3]| mesh.contains(p) == (remove == Remove::Inside);
            let (ids, depth, _) =
                compute_frame(&s, std::slice::from_ref(&cut), None, Culling::TwoPass);
            let what = format!("compute {file} {remove:?}");
            assert_points_survive(&s, &ids, &depth, &removed, &dist, px_mm, &what);
            let cpu =
                rasterize_polylines_where(pts, offs, s.camera.view_proj(), W, H, &|_| true, &|p| {
                    !removed(p)
                });
            let a = compare_ids(&ids, &cpu);
            assert!(a.ratio() >= 0.99, "{what}: {:.4} agree", a.ratio());
            if let Some((ids, depth)) = mesh_frame_depth(&s, std::slice::from_ref(&cut), None) {
                let what = format!("mesh {file} {remove:?}");
                assert_points_survive(&s, &ids, &depth, &removed, &dist, px_mm, &what);
                let m = compare_ids(&ids, &cpu);
                assert!(m.ratio() >= 0.98, "{what}: {m:?}");
            }
        }
    }
    testing::assert_no_validation_messages(&s.ctx);
}

#[test]
fn criteria_leave_exactly_the_fibers_the_host_filter_keeps() {
    let Some(s) = setup() else { return };
    let lengths = criteria::fiber_lengths(&s.t.points, &s.t.offsets);
    let mut sorted = lengths.clone();
    sorted.sort_by(f32::total_cmp);
    let crit = Criteria {
        min_length: Some(sorted[sorted.len() / 2]),
        ..Default::default()
    };
    let keep = crit.keep(&s.t.points, &s.t.offsets);
    let states = criteria::hidden_states(&keep);
    let (pts, offs) = (&s.decoded.0, &s.decoded.1);
    let cpu =
        rasterize_polylines_where(pts, offs, s.camera.view_proj(), W, H, &|f| keep[f], &|_| {
            true
        });
    for culling in [Culling::None, Culling::TwoPass] {
        let (ids, _, removed) = compute_frame(&s, &[], Some(&states), culling);
        assert!(removed > 0, "{culling:?}: hidden fibers were decoded");
        for &id in ids.iter().filter(|&&id| id != 0) {
            assert!(
                keep[id as usize - 1],
                "{culling:?}: hidden fiber {} drawn",
                id - 1
            );
        }
        assert!(compare_ids(&ids, &cpu).ratio() >= 0.999, "{culling:?}");
    }
    if let Some(ids) = mesh_frame(&s, &[], Some(&states)) {
        for &id in ids.iter().filter(|&&id| id != 0) {
            assert!(keep[id as usize - 1], "mesh: hidden fiber {} drawn", id - 1);
        }
        assert!(compare_ids(&ids, &cpu).ratio() >= 0.99);
    }
    testing::assert_no_validation_messages(&s.ctx);
}

#[test]
fn every_culling_scheme_draws_the_same_pixels() {
    let Some(s) = setup() else { return };
    let mut r = ComputeRasterizer::new(&s.ctx, &s.scene, &s.gbuffer).unwrap();
    for step in [1.14f32, 60.0] {
        let mut frames: Vec<Vec<Vec<u32>>> = Vec::new();
        for culling in [
            Culling::None,
            Culling::Frustum,
            Culling::TwoPass,
            Culling::Paper,
        ] {
            r.forget_previous_frame();
            let mut ids = Vec::new();
            for k in 0..6 {
                let cam = Camera::orbit(s.t.lo, s.t.hi, W, H, 30.0 + step * k as f32, 20.0, 1.3);
                r.render_camera(&s.scene, &s.gbuffer, &cam, culling)
                    .unwrap();
                ids.push(s.gbuffer.read_fiber_ids().unwrap());
            }
            frames.push(ids);
        }
        // None, frustum and two-pass lose nothing: bit-equal ids. The paper's scheme may
        // cull visible fiblets (its documented failure) but moves none.
        for (k, f) in frames[0].iter().enumerate() {
            assert_eq!(&frames[1][k], f, "frustum, {step}° frame {k}");
            assert_eq!(&frames[2][k], f, "two-pass, {step}° frame {k}");
            for (a, b) in frames[3][k].iter().zip(f) {
                assert!(*a == 0 || a == b, "paper moved a pixel, {step}° frame {k}");
            }
        }
        // The mesh pipeline decodes in one order whatever its culling, too.
        if !s.ctx.info.mesh_shader {
            continue;
        }
        use fiblet_gpu::raster::Culling as MeshCulling;
        let mut mesh_frames: Vec<Vec<Vec<u32>>> = Vec::new();
        for culling in [
            MeshCulling::None,
            MeshCulling::Frustum,
            MeshCulling::TwoPass,
        ] {
            let mut m = Renderer::new(&s.ctx, W, H).unwrap();
            let opts = MeshOptions {
                culling,
                prefix_width: 0,
            };
            let mut ids = Vec::new();
            for k in 0..6 {
                let cam = Camera::orbit(s.t.lo, s.t.hi, W, H, 30.0 + step * k as f32, 20.0, 1.3);
                m.draw_fiblets(&s.scene, &cam, PipelineKind::Mesh, opts, None)
                    .unwrap();
                ids.push(m.gbuffer.read_fiber_ids().unwrap());
            }
            mesh_frames.push(ids);
        }
        for (k, f) in mesh_frames[0].iter().enumerate() {
            assert_eq!(&mesh_frames[1][k], f, "mesh frustum, {step}° frame {k}");
            assert_eq!(&mesh_frames[2][k], f, "mesh two-pass, {step}° frame {k}");
        }
    }
    testing::assert_no_validation_messages(&s.ctx);
}

#[test]
fn pick_returns_the_fiber_the_cpu_reference_draws() {
    let Some(s) = setup() else { return };
    let (ids, depth, _) = compute_frame(&s, &[], None, Culling::TwoPass);
    let (pts, offs) = (&s.decoded.0, &s.decoded.1);
    let cpu =
        rasterize_polylines_where(pts, offs, s.camera.view_proj(), W, H, &|_| true, &|_| true);
    let mut checked = 0;
    for y in (0..H).step_by(7) {
        for x in (0..W).step_by(7) {
            let i = (y * W + x) as usize;
            if cpu[i] == 0 || ids[i] != cpu[i] {
                continue;
            }
            let p = fiblet_gpu::pick::pick(&s.camera, &ids, &depth, x, y, pts, offs).unwrap();
            assert_eq!(p.fiber + 1, cpu[i]);
            // The nearest point lies within a segment's length of the pixel's 3-D point.
            let d = glam::Vec3::from(p.nearest_mm) - glam::Vec3::from(p.surface_mm);
            assert!(d.length() < 1.0, "pick at {x},{y}: {} mm away", d.length());
            checked += 1;
        }
    }
    assert!(checked > 50, "{checked} picks");
    let bg = ids.iter().position(|&v| v == 0).unwrap() as u32;
    assert!(fiblet_gpu::pick::pick(&s.camera, &ids, &depth, bg % W, bg / W, pts, offs).is_none());
}

#[test]
fn each_shading_option_changes_the_image_and_repeats_bit_for_bit() {
    let Some(s) = setup() else { return };
    let _ = compute_frame(&s, &[], None, Culling::TwoPass);
    let shader = Shader::new(&s.ctx, W, H).unwrap();
    let mut i = Interaction::new(&s.ctx, s.scene.fiber_count, s.scene.box_).unwrap();
    i.set_colours(&criteria::endpoint_colours(&s.t.points, &s.t.offsets))
        .unwrap();
    i.set_bit(fiblet_gpu::interact::FIBER_SELECTED, |f| f % 10 == 0)
        .unwrap();
    let base = ShadeOptions::default();
    let variants = [
        ("orientation", base),
        (
            "lighting",
            ShadeOptions {
                lighting: true,
                ..base
            },
        ),
        ("ssao", ShadeOptions { ssao: true, ..base }),
        ("fxaa", ShadeOptions { fxaa: true, ..base }),
        (
            "depth cue",
            ShadeOptions {
                depth_cue: true,
                ..base
            },
        ),
        (
            "solid",
            ShadeOptions {
                colour: ColourBy::Solid,
                ..base
            },
        ),
        (
            "fiber",
            ShadeOptions {
                colour: ColourBy::Fiber,
                ..base
            },
        ),
        (
            "endpoints",
            ShadeOptions {
                colour: ColourBy::PerFiber,
                ..base
            },
        ),
        (
            "highlight",
            ShadeOptions {
                highlight: true,
                ..base
            },
        ),
        (
            "background",
            ShadeOptions {
                background: [1.0, 1.0, 1.0],
                ..base
            },
        ),
    ];
    let mut images: Vec<(&str, Vec<u8>)> = Vec::new();
    for (name, look) in variants {
        let a = shader
            .shade(&s.gbuffer, &s.camera, &look, Some(&i))
            .unwrap();
        let b = shader
            .shade(&s.gbuffer, &s.camera, &look, Some(&i))
            .unwrap();
        assert!(a == b, "{name} is not repeatable");
        for (other, img) in &images {
            assert!(img != &a, "{name} draws the same image as {other}");
        }
        images.push((name, a));
    }
    // Orientation shading is |tangent| (the G-buffer's), background elsewhere.
    let ids = s.gbuffer.read_fiber_ids().unwrap();
    let plain = &images[0].1;
    for (k, &id) in ids.iter().enumerate() {
        if id == 0 {
            assert_eq!(&plain[4 * k..4 * k + 4], &[0, 0, 0, 255]);
        }
    }
    // SSAO only darkens.
    let ao = &images[2].1;
    assert!(plain.iter().zip(ao).all(|(p, a)| a <= p));
    testing::assert_no_validation_messages(&s.ctx);
    let _ = &s.enc;
}

#[test]
fn per_point_colour_maps_follow_the_points_under_the_pixels() {
    let Some(s) = setup() else { return };
    // The value of every point is its x (mm): a grey map of x must brighten left to right
    // whatever the G-buffer says.
    let xs: Vec<f32> = s.decoded.0.iter().map(|p| p[0]).collect();
    let (codes, range, error) = fiblet_gpu::colormap::quantise(&xs, None);
    assert!(error > 0.0 && error < (range.1 - range.0) / 400.0);
    let scale = fiblet_gpu::colormap::ColorScale::new(fiblet_gpu::colormap::ColorMap::Grey);
    type Frame = (&'static str, Vec<u32>, Vec<f32>, Vec<u32>);
    let mut backends: Vec<Frame> = Vec::new();
    let (ids, depth, _) = compute_frame(&s, &[], None, Culling::TwoPass);
    let point = |g: &GBuffer| -> Vec<u32> {
        g.point
            .download(fiblet_gpu::gbuffer::LAYOUT)
            .unwrap()
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    };
    backends.push(("compute", ids, depth, point(&s.gbuffer)));
    if s.ctx.info.mesh_shader {
        let mut r = Renderer::new(&s.ctx, W, H).unwrap();
        let opts = MeshOptions {
            culling: fiblet_gpu::raster::Culling::Frustum,
            prefix_width: 0,
        };
        r.draw_fiblets(&s.scene, &s.camera, PipelineKind::Mesh, opts, None)
            .unwrap();
        let (ids, depth) = (
            r.gbuffer.read_fiber_ids().unwrap(),
            r.gbuffer.read_depth().unwrap(),
        );
        backends.push(("mesh", ids, depth, point(&r.gbuffer)));
    }
    let (pts, offs) = (&s.decoded.0, &s.decoded.1);
    for (name, ids, depth, points) in &backends {
        // The point index names the segment the pixel lies on: the pixel centre is within a
        // pixel of the screen projection of points i to i + 1 (the raster rule draws pixels
        // whose diamond the segment crosses).
        let vp = s.camera.view_proj();
        let screen = |q: [f32; 3]| {
            let c = vp.project_point3(glam::Vec3::from(q));
            glam::Vec2::new((c.x + 1.0) * 0.5 * W as f32, (c.y + 1.0) * 0.5 * H as f32)
        };
        let mut checked = 0;
        for (k, &id) in ids.iter().enumerate() {
            if id == 0 {
                continue;
            }
            let _ = depth;
            let centre = glam::Vec2::new((k as u32 % W) as f32 + 0.5, (k as u32 / W) as f32 + 0.5);
            let f = (id - 1) as usize;
            let first = offs[f] as usize;
            let n = (offs[f + 1] - offs[f]) as usize;
            let i = points[k] as usize;
            assert!(
                i + 1 < n,
                "{name}: segment from point {i} of a {n}-point fiber"
            );
            let (a, b) = (screen(pts[first + i]), screen(pts[first + i + 1]));
            let t = ((centre - a).dot(b - a) / (b - a).length_squared().max(1e-12)).clamp(0.0, 1.0);
            let off = (a + (b - a) * t - centre).length();
            assert!(
                off <= 1.0,
                "{name}: pixel {centre} is {off} px from its segment {i}"
            );
            checked += 1;
        }
        assert!(checked > 500, "{name}: {checked}");
    }
    let mut i = Interaction::new(&s.ctx, s.scene.fiber_count, s.scene.box_).unwrap();
    i.set_point_colours(&codes, offs, &scale.code_colours(range))
        .unwrap();
    let shader = Shader::new(&s.ctx, W, H).unwrap();
    let look = ShadeOptions {
        colour: ColourBy::PerPoint,
        ..ShadeOptions::default()
    };
    let _ = compute_frame(&s, &[], None, Culling::TwoPass);
    let rgba = shader
        .shade(&s.gbuffer, &s.camera, &look, Some(&i))
        .unwrap();
    let ids = s.gbuffer.read_fiber_ids().unwrap();
    let depth = s.gbuffer.read_depth().unwrap();
    let mut worst = 0.0f32;
    for (k, &id) in ids.iter().enumerate() {
        if id == 0 {
            continue;
        }
        let (x, y) = (k as u32 % W, k as u32 / W);
        let px = fiblet_gpu::shade::unproject(&s.camera, x, y, depth[k]).x;
        let want = (px - range.0) / (range.1 - range.0) * 255.0;
        worst = worst.max((f32::from(rgba[4 * k]) - want).abs());
    }
    // A segment (0.5 mm) over the x range, plus rounding.
    let slack = 0.5 / (range.1 - range.0) * 255.0 + 2.0;
    assert!(worst <= slack, "grey level off by {worst} (slack {slack})");
    testing::assert_no_validation_messages(&s.ctx);
}

#[test]
fn x_ray_shows_the_selection_exactly_where_others_hide_it() {
    let Some(s) = setup() else { return };
    let n = s.scene.fiber_count as usize;
    let selected = |f: usize| f % 7 == 3;
    let states: Vec<u32> = (0..n)
        .map(|f| {
            if selected(f) {
                fiblet_gpu::interact::FIBER_SELECTED
            } else {
                0
            }
        })
        .collect();
    let only: Vec<u32> = (0..n)
        .map(|f| {
            if selected(f) {
                0
            } else {
                fiblet_gpu::interact::FIBER_HIDDEN
            }
        })
        .collect();
    let selection = GBuffer::new(&s.ctx, W, H).unwrap();
    let mut r = ComputeRasterizer::new(&s.ctx, &s.scene, &s.gbuffer).unwrap();
    r.interaction_mut().set_states(&only).unwrap();
    r.render(
        &s.scene,
        &selection,
        &s.camera.view_proj(),
        Culling::Frustum,
    )
    .unwrap();
    r.interaction_mut().set_states(&states).unwrap();
    r.render(
        &s.scene,
        &s.gbuffer,
        &s.camera.view_proj(),
        Culling::Frustum,
    )
    .unwrap();
    let main_ids = s.gbuffer.read_fiber_ids().unwrap();
    let sel_ids = selection.read_fiber_ids().unwrap();
    let shader = Shader::new(&s.ctx, W, H).unwrap();
    let look = ShadeOptions {
        highlight: true,
        ..ShadeOptions::default()
    };
    let plain = shader
        .shade(&s.gbuffer, &s.camera, &look, Some(r.interaction()))
        .unwrap();
    let xray = shader
        .shade_with_selection(
            &s.gbuffer,
            &s.camera,
            &ShadeOptions {
                x_ray: true,
                ..look
            },
            Some(r.interaction()),
            Some(&selection),
        )
        .unwrap();
    let mut shown = 0;
    for k in 0..main_ids.len() {
        let hidden_selected = sel_ids[k] != 0 && sel_ids[k] != main_ids[k];
        let differs = plain[4 * k..4 * k + 4] != xray[4 * k..4 * k + 4];
        // Halo pixels already draw the highlight; elsewhere x-ray changes exactly the pixels
        // where a selected fiber lies behind another.
        if differs {
            assert!(
                hidden_selected,
                "pixel {k} changed without a hidden selected fiber"
            );
            shown += 1;
        }
    }
    assert!(shown > 20, "{shown} pixels shown through");
    testing::assert_no_validation_messages(&s.ctx);
}
