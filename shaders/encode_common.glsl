// What the two encoders (encode_paper.comp.glsl, encode_best.comp.glsl) share: the job and
// result buffers, reading a job, the targets, the local target and the frame product, the
// error of a decoded point and writing a block's words. The including shader declares `pc` first, with block_count, block_words,
// origin_x/y/z and scale.

// BlockJob::to_words: head[5], first point, count, step, p0[3], p1[3], frame[9], cap
layout(std430, binding = 0) readonly buffer Jobs { uint jobs[]; };
layout(std430, binding = 1) readonly buffer Points { float points[]; };
layout(std430, binding = 3) writeonly buffer Blocks { uint blocks[]; };
layout(std430, binding = 4) writeonly buffer Status { uint status[]; };
layout(std430, binding = 5) writeonly buffer Errors { double squared_error[]; };

const uint JOB_WORDS = 24u;
const uint STATUS_OUTSIDE = 0x80000000u;

struct Job {
    uint first_point;
    uint count;
    float step;
    vec3 p0;
    vec3 p1;
    float frame[9];
    uint cap;
};

// This invocation's block (the dispatch folds into rows of at most 65535 workgroups).
uint block_index() {
    return (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * gl_WorkGroupSize.x
        + gl_LocalInvocationIndex;
}

Job load_job(uint b) {
    uint jb = b * JOB_WORDS;
    Job j;
    j.first_point = jobs[jb + 5u];
    j.count = jobs[jb + 6u];
    j.step = uintBitsToFloat(jobs[jb + 7u]);
    j.p0 = vec3(uintBitsToFloat(jobs[jb + 8u]), uintBitsToFloat(jobs[jb + 9u]),
                uintBitsToFloat(jobs[jb + 10u]));
    j.p1 = vec3(uintBitsToFloat(jobs[jb + 11u]), uintBitsToFloat(jobs[jb + 12u]),
                uintBitsToFloat(jobs[jb + 13u]));
    for (uint k = 0u; k < 9u; k++) {
        j.frame[k] = uintBitsToFloat(jobs[jb + 14u + k]);
    }
    j.cap = jobs[jb + 23u];
    return j;
}

vec3 point_at(uint i) {
    return vec3(points[3u * i], points[3u * i + 1u], points[3u * i + 2u]);
}

// (p − origin) / scale in f64, as the CPU encoder's targets
dvec3 target_of(vec3 p) {
    precise dvec3 t = (dvec3(p) - dvec3(pc.origin_x, pc.origin_y, pc.origin_z)) / double(pc.scale);
    return t;
}

// Gᵀ·(target − cur) in f64, G row-major as g0..g8 (the CPU encoder's `local_target`)
dvec3 local_target_of(float g0, float g1, float g2, float g3, float g4, float g5, float g6,
                      float g7, float g8, vec3 cur, dvec3 t) {
    precise dvec3 d = t - dvec3(cur);
    precise double lx = double(g0) * d.x + double(g3) * d.y + double(g6) * d.z;
    precise double ly = double(g1) * d.x + double(g4) * d.y + double(g7) * d.z;
    precise double lz = double(g2) * d.x + double(g5) * d.y + double(g8) * d.z;
    return dvec3(lx, ly, lz);
}

// A ← A·R, R the row-major 3×3 at src[base .. base + 9]:
// (A·R)[r][c] = (A[r][0]·R[0][c] + A[r][1]·R[1][c]) + A[r][2]·R[2][c], the decoder's order.
// A macro because R lies in a storage buffer in one shader and in shared memory in the other.
#define MATMUL_INTO(A, SRC, BASE)                                                             \
    {                                                                                         \
        precise float m_[9];                                                                  \
        for (uint r_ = 0u; r_ < 3u; r_++) {                                                   \
            for (uint k_ = 0u; k_ < 3u; k_++) {                                               \
                m_[3u * r_ + k_] = A[3u * r_] * SRC[(BASE) + k_]                              \
                    + A[3u * r_ + 1u] * SRC[(BASE) + 3u + k_]                                 \
                    + A[3u * r_ + 2u] * SRC[(BASE) + 6u + k_];                                \
            }                                                                                 \
        }                                                                                     \
        A = m_;                                                                               \
    }

bool outside_box(dvec3 t) {
    return !(all(greaterThanEqual(t, dvec3(0.0lf))) && all(lessThanEqual(t, dvec3(1.0lf))));
}

// The decoded point (box units) in mm in f32, then its squared distance to p in f64.
double squared_error_mm2(vec3 decoded, vec3 p) {
    precise vec3 mm = vec3(pc.origin_x, pc.origin_y, pc.origin_z) + pc.scale * decoded;
    precise dvec3 e = dvec3(mm) - dvec3(p);
    precise double e2 = e.x * e.x + e.y * e.y + e.z * e.z;
    return e2;
}

// The block's words: the head, then one code byte a point from byte 18, then zeros.
uint out_base;
uint out_word;
uint out_word_index;

void begin_block_words(uint b, uint word4) {
    out_base = b * pc.block_words;
    uint jb = b * JOB_WORDS;
    for (uint k = 0u; k < 4u; k++) {
        blocks[out_base + k] = jobs[jb + k];
    }
    out_word = word4;
    out_word_index = 4u;
}

void put_code(uint j, uint code) {
    uint byte_index = 16u + j;
    if (byte_index / 4u != out_word_index) {
        blocks[out_base + out_word_index] = out_word;
        out_word_index = byte_index / 4u;
        out_word = 0u;
    }
    out_word |= code << (8u * (byte_index % 4u));
}

void end_block_words() {
    blocks[out_base + out_word_index] = out_word;
    for (uint k = out_word_index + 1u; k < pc.block_words; k++) {
        blocks[out_base + k] = 0u;
    }
}
