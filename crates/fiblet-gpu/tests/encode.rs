//! The GPU paper-mode encoder on the test device (lavapipe in CI) against the codec: the
//! shader's codes, statuses and squared errors equal `run_offload_on_cpu` bit for bit, and the
//! chunks it makes equal the CPU encoder's (blocks, fiber table, report), over several chunks
//! of a synthetic tractogram with clamped codes and points outside the box.
#![allow(clippy::unwrap_used)]
#[allow(dead_code)]
mod common;

use fiblet_codec::{
    fiber_flags, measure, plan_stream, BoxTransform, EncodeParams, Encoder, Irregular,
};
use fiblet_gpu::encode::{encode_chunk, GpuEncoder, ENCODE_BEST_COMP, ENCODE_PAPER_COMP};
use fiblet_gpu::testing;

/// Arithmetic whose result the SPIR-V does not decorate NoContraction (a driver may fuse it).
fn contractible_results(spv: &[u8]) -> Vec<u32> {
    let words: Vec<u32> = spv
        .chunks_exact(4)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    const OP_DECORATE: u32 = 71;
    const NO_CONTRACTION: u32 = 42;
    // OpFAdd, OpFSub, OpFMul, OpFDiv, OpVectorTimesScalar, OpMatrixTimesVector… OpDot
    const ARITHMETIC: [u32; 9] = [129, 131, 133, 136, 142, 143, 144, 145, 148];
    let mut decorated = std::collections::HashSet::new();
    let mut results = Vec::new();
    let mut i = 5;
    while i < words.len() {
        let count = (words[i] >> 16) as usize;
        let op = words[i] & 0xffff;
        if op == OP_DECORATE && words[i + 2] == NO_CONTRACTION {
            decorated.insert(words[i + 1]);
        }
        if ARITHMETIC.contains(&op) {
            results.push(words[i + 2]);
        }
        i += count.max(1);
    }
    results.retain(|r| !decorated.contains(r));
    results
}

#[test]
fn encoder_shaders_fuse_no_multiply_add() {
    for (name, spv) in [("paper", ENCODE_PAPER_COMP), ("best", ENCODE_BEST_COMP)] {
        let free = contractible_results(spv);
        assert!(
            free.is_empty(),
            "{name}: results without NoContraction (mark them precise): {free:?}"
        );
    }
}

/// The device, when it has 64-bit floats (which CI's lavapipe must have).
fn f64_context() -> Option<std::sync::Arc<fiblet_gpu::Context>> {
    let ctx = testing::context()?;
    if !ctx.info.shader_float64 {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI device lacks shaderFloat64"
        );
        return None;
    }
    Some(ctx)
}

/// Encodes `chunks` of the tractogram on the GPU and on the CPU: the shader's results equal
/// `run_offload_on_cpu` bit for bit, and each finished chunk the CPU encoder's. Returns the
/// clamped codes and the fibers with points outside the box.
fn check_stream(
    ctx: &std::sync::Arc<fiblet_gpu::Context>,
    pts: &[[f32; 3]],
    offs: &[u64],
    sp: fiblet_codec::StreamParams,
    chunks: &[std::ops::Range<usize>],
) -> (u64, usize) {
    let mut cpu = Encoder::new(sp.clone()).unwrap();
    let mut gpu_stream = Encoder::new(sp).unwrap();
    let tables = gpu_stream.offload_tables().unwrap();
    let gpu = GpuEncoder::new(ctx, tables.clone()).unwrap();
    let (mut clamped, mut outside) = (0, 0);
    for r in chunks {
        let base = offs[r.start];
        let o: Vec<u64> = offs[r.start..=r.end].iter().map(|v| v - base).collect();
        let p = &pts[base as usize..offs[r.end] as usize];
        let job = gpu_stream.prepare_offload(p, &o, r.start as u64).unwrap();
        let (got, _) = gpu.run(&job.jobs, p).unwrap();
        let want = gpu_stream.run_offload_on_cpu(&job.jobs, p);
        let w = tables.block_words as usize;
        if let Some(b) = (0..job.jobs.len()).find(|&b| {
            got.blocks[b * w..(b + 1) * w] != want.blocks[b * w..(b + 1) * w]
                || got.status[b] != want.status[b]
        }) {
            panic!(
                "{:?} block {b} of chunk {r:?}: GPU {:x?} / {:#x}, CPU {:x?} / {:#x}",
                tables.mode,
                &got.blocks[b * w..(b + 1) * w],
                got.status[b],
                &want.blocks[b * w..(b + 1) * w],
                want.status[b]
            );
        }
        let bits = |v: &[f64]| v.iter().map(|e| e.to_bits()).collect::<Vec<_>>();
        assert!(bits(&got.squared_error_mm2) == bits(&want.squared_error_mm2));
        let chunk = gpu_stream.finish_offload(job, &got).unwrap();
        let reference = cpu.encode_fibers(p, &o, r.start as u64).unwrap();
        assert_eq!(chunk, reference, "chunk {r:?}");
        clamped += chunk.report.clamped_codes;
        outside += chunk
            .fibers
            .iter()
            .filter(|f| f.flags & fiber_flags::OUTSIDE_BOX != 0)
            .count();
    }
    testing::assert_no_validation_messages(ctx);
    (clamped, outside)
}

fn plan(pts: &[[f32; 3]], offs: &[u64], mut params: EncodeParams) -> fiblet_codec::StreamParams {
    params.irregular = Irregular::Encode;
    let m = measure(pts, offs).unwrap();
    plan_stream(&params, &m, BoxTransform::around(pts)).unwrap()
}

#[test]
fn gpu_encoder_equals_the_cpu_encoder() {
    let Some(ctx) = f64_context() else {
        return;
    };
    let t = common::tractogram(3000, 0.5);
    let (pts, offs) = (&t.points, &t.offsets);
    let mut sp = plan(pts, offs, EncodeParams::paper());
    // a box too small and a cap too narrow: outside points and clamped codes are compared too
    sp.box_transform.scale_mm *= 0.98;
    sp.caps_deg = vec![sp.caps_deg[0].min(6.0)];
    let nf = offs.len() - 1;
    let (clamped, outside) = check_stream(&ctx, pts, offs, sp, &[0..1100, 1100..nf]);
    assert!(
        clamped > 0 && outside > 0,
        "{clamped} clamped, {outside} outside"
    );
}

/// Best mode on the GPU: per-fiblet caps with the cap search, greedy and beams of 2, 4 and 8,
/// with and without the compander, and one cap for all.
#[test]
fn gpu_best_mode_equals_the_cpu_encoder() {
    let Some(ctx) = f64_context() else {
        return;
    };
    let t = common::tractogram(120, 0.5);
    let (pts, offs) = (&t.points, &t.offsets);
    let nf = offs.len() - 1;
    let settings = [
        EncodeParams::best(),
        EncodeParams::best_fast(),
        EncodeParams {
            beam_width: 1,
            cap_search: 2,
            ..EncodeParams::best()
        },
        EncodeParams {
            beam_width: 8,
            compander_gamma: 1.0,
            ..EncodeParams::best()
        },
        EncodeParams {
            per_fiblet_caps: false,
            beam_width: 3,
            ..EncodeParams::best()
        },
    ];
    let mut clamped = 0;
    for params in settings {
        let mut sp = plan(pts, offs, params);
        sp.box_transform.scale_mm *= 0.98;
        clamped += check_stream(&ctx, pts, offs, sp, &[0..50, 50..nf]).0;
    }
    assert!(clamped > 0, "the test must clamp codes");
}

#[test]
fn gpu_encoder_chunks_in_one_call() {
    let Some(ctx) = f64_context() else {
        return;
    };
    let t = common::tractogram(200, 0.5);
    let params = EncodeParams::paper();
    let m = measure(&t.points, &t.offsets).unwrap();
    let sp = plan_stream(&params, &m, BoxTransform::around(&t.points)).unwrap();
    let mut cpu = Encoder::new(sp.clone()).unwrap();
    let mut enc = Encoder::new(sp).unwrap();
    let gpu = GpuEncoder::new(&ctx, enc.offload_tables().unwrap()).unwrap();
    let (chunk, timing) = encode_chunk(&mut enc, &gpu, &t.points, &t.offsets, 0).unwrap();
    assert_eq!(chunk, cpu.encode_fibers(&t.points, &t.offsets, 0).unwrap());
    assert!(timing.kernel_s > 0.0);
    // a chunk out of order is the codec's error, not the GPU's
    let e = encode_chunk(&mut enc, &gpu, &t.points, &t.offsets, 0).unwrap_err();
    assert!(e.to_string().contains("fiber"), "{e}");
    testing::assert_no_validation_messages(&ctx);
}
