#version 450
#extension GL_GOOGLE_include_directive : require
// The paper-mode closed-loop encoder, one block a thread (fiblet-codec's offload module prepares
// the jobs and checks the results). Every step runs the sequential decoder's f32 arithmetic and
// the CPU encoder's f64 code choice (`paper_uv`), operation for operation: every variable on the
// way is `precise`, so no multiply and add are fused (the SPIR-V test checks it), and the codes,
// the decoded points and their errors are those of `fiblet_codec::run_offload_on_cpu` wherever
// f64 division and square root round correctly.

layout(local_size_x = 64) in;

layout(std430, binding = 2) readonly buffer Lut { float lut[]; };

layout(push_constant) uniform Params {
    double ratio;       // 1 − cos(cap)
    uint block_count;
    uint block_words;
    float origin_x;
    float origin_y;
    float origin_z;
    float scale;        // mm per box unit
} pc;

#include "encode_common.glsl"

shared float table[256 * 9];

// ⌊x⌋ clamped to 0..15, and 0 for NaN, as the CPU's truncating cast.
uint cell(double x) {
    return x >= 0.0lf ? uint(min(x, 15.0lf)) : 0u;
}

// fiblet_codec::map::paper_uv with γ = 1: (u, v, clamped) of the local direction l.
uvec3 paper_uv(dvec3 l) {
    precise double p2 = l.y * l.y + l.z * l.z;
    precise double n2 = l.x * l.x + p2;
    if (isnan(n2) || n2 <= 0.0lf || (p2 == 0.0lf && l.x > 0.0lf)) {
        return uvec3(8u, 8u, 0u);
    }
    precise double n = sqrt(n2);
    precise double t;
    if (l.x > 0.0lf) {
        t = p2 / (n * (n + l.x) * pc.ratio);
    } else {
        t = (1.0lf - l.x / n) / pc.ratio;
    }
    bool clamped = t > 1.0lf;
    if (clamped) {
        t = 1.0lf;
    }
    precise double xh = abs(1.0lf - t);
    precise double s = sqrt(max(t * (2.0lf - t), 0.0lf));
    if (p2 == 0.0lf) {
        precise double qy = s / (xh + s);
        precise double c = 0.5lf + 7.5lf * (1.0lf + qy);
        uint u = cell(c);
        return uvec3(u, u, clamped ? 1u : 0u);
    }
    precise double k = s / (xh * sqrt(p2) + s * (abs(l.y) + abs(l.z)));
    precise double qy = k * l.y;
    precise double qz = k * l.z;
    precise double cu = 0.5lf + 7.5lf * (1.0lf + qy + qz);
    precise double cv = 0.5lf + 7.5lf * (1.0lf + qy - qz);
    return uvec3(cell(cu), cell(cv), clamped ? 1u : 0u);
}

void main() {
    for (uint i = gl_LocalInvocationIndex; i < 256u * 9u; i += gl_WorkGroupSize.x) {
        table[i] = lut[i];
    }
    barrier();
    uint b = block_index();
    if (b >= pc.block_count) {
        return;
    }
    Job job = load_job(b);
    vec3 p1 = job.p1;
    precise float g[9] = job.frame;
    begin_block_words(b, jobs[b * JOB_WORDS + 4u]);
    bool outside = false;
    uint clamped = 0u;
    precise vec3 o = vec3(0.0);
    for (uint j = 0u; j < job.count; j++) {
        vec3 p = point_at(job.first_point + j);
        dvec3 target = target_of(p);
        outside = outside || outside_box(target);
        precise vec3 decoded;
        if (j == 0u) {
            decoded = job.p0;
        } else if (j == 1u) {
            decoded = p1;
        } else {
            precise vec3 cur = p1 + o;
            dvec3 l = local_target_of(g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], g[8], cur,
                                      target);
            uvec3 uv = paper_uv(l);
            uint code = uv.x + 16u * uv.y;
            clamped += uv.z;
            put_code(j, code);
            // G ← G·R[code], R from the table in shared memory
            MATMUL_INTO(g, table, code * 9u);
            o = o + job.step * vec3(g[0], g[3], g[6]);
            decoded = p1 + o;
        }
        squared_error[job.first_point + j] = squared_error_mm2(decoded, p);
    }
    end_block_words();
    status[b] = clamped | (outside ? STATUS_OUTSIDE : 0u);
}
