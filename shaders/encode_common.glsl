// What the two encoders (encode_paper.comp.glsl, encode_best.comp.glsl) share: the job and
// result buffers, reading a job, the targets, the error of a decoded point and writing a
// block's words. The including shader declares `pc` first, with block_count, block_words,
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
