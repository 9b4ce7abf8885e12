//! The pipelines draw what the CPU reference draws, on lavapipe in CI (validation on).

use std::sync::Arc;

use fiblet_gpu::camera::Camera;
use fiblet_gpu::cpu_raster::{compare_ids, rasterize_polylines};
use fiblet_gpu::raster::{MeshOptions, PipelineKind, Renderer, Culling};
use fiblet_gpu::scene::{FibletScene, LinesScene};
use fiblet_gpu::{testing, Context};

const W: u32 = 256;
const H: u32 = 256;

struct Tracts {
    points: Vec<[f32; 3]>,
    offsets: Vec<u64>,
    lo: [f32; 3],
    hi: [f32; 3],
}

fn tractogram(fibers: u64) -> Tracts {
    let params = fiblet_synth::SynthParams::new(fibers, 0.5);
    let chunk = fiblet_synth::generate_range(&params, 0..fibers).expect("synth");
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in &chunk.points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    Tracts {
        points: chunk.points,
        offsets: chunk.offsets,
        lo,
        hi,
    }
}

/// An on-screen view and two that clip: close up (lines leave the sides) and inside the
/// tractogram (lines cross the near plane).
fn views(t: &Tracts) -> Vec<(&'static str, Camera)> {
    vec![
        ("on-screen", Camera::orbit(t.lo, t.hi, W, H, 30.0, 20.0, 1.0)),
        ("clipped sides", Camera::orbit(t.lo, t.hi, W, H, 200.0, -10.0, 2.5)),
        ("clipped near", Camera::orbit(t.lo, t.hi, W, H, 110.0, 35.0, 6.0)),
    ]
}

fn check(ctx: &Arc<Context>, what: &str, gpu: &[u32], cpu: &[u32]) {
    let a = compare_ids(gpu, cpu);
    eprintln!(
        "{what}: {} covered, {:.3} % agree",
        a.covered,
        100.0 * a.ratio()
    );
    assert!(a.covered > 2000, "{what}: only {} pixels covered", a.covered);
    assert!(a.ratio() >= 0.98, "{what}: {:.4} of covered pixels agree", a.ratio());
    testing::assert_no_validation_messages(ctx);
}

#[test]
fn lines_pipeline_matches_cpu_reference() {
    let Some(ctx) = testing::context() else { return };
    let t = tractogram(200);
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
