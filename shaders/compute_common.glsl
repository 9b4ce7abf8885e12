// Shared by the compute rasterizer's shaders (compute_raster.comp, compute_resolve.frag): the frame
// parameters, the block layout of docs/bitstream.md, the decode arithmetic in the exact float32
// operation order of fiblet-codec (`decode.rs`: matmul, anchor_frame, the parallel-prefix order),
// the visibility word (crates/fiblet-gpu/src/compute/pack.rs) and the DDA of compute/model.rs.
//
// Include after `#version 460`, GL_EXT_shader_explicit_arithmetic_types_int64 and
// GL_EXT_buffer_reference; it includes
// common.glsl (counter indices, the G-buffer's tangent packing) and limits.glsl.
#ifndef FIBLET_COMPUTE_COMMON_GLSL
#define FIBLET_COMPUTE_COMMON_GLSL

#include "common.glsl"

// Counter word set when a shader was specialised for another subgroup width than it runs with.
#define COUNTER_COMPUTE_ERROR 7
// Fiblets decoded by one lane each (the sequential order), of COUNTER_DECODED.
#define COUNTER_COMPUTE_LANE_DECODED 6

// Frame parameters (one storage buffer, std430, 288 bytes), written by
// ComputeRasterizer::record_frame; Rust mirror: compute/params.rs.
struct ComputeParams {
    mat4 box_to_clip;        // box units -> Vulkan clip space (view * projection * box_to_mm)
    vec4 planes[6];          // frustum planes in box units, |n| = 1, inside: dot(n, p) + d >= 0
    vec4 viewport;           // width, height, 0, 0
    uint fiblet_count;
    uint points_per_fiblet;  // N
    uint block_words;        // 4 + N / 4
    uint segment_bits;       // s of the visibility word
    float radius;            // bounding-sphere radius in box units ((N + 1) * max step + margin)
    uint mode;               // 0 = paper (one cap, frame vector C), 1 = best (minimal rotations)
    uint pyramid_levels;
    float max_step;          // largest fiber step, box units
    uvec4 level_offset[4];   // start (in floats) of pyramid level l: level_offset[l / 4][l % 4]
    uvec2 blocks_address;    // device address of the block array (any size: 8 G segments are 10 GB)
    uvec2 pad_;
};

// Bindings 0, 2, 3 are the same in every shader that includes this file. The blocks are read
// through their device address, not a descriptor: a storage-buffer descriptor stops at
// maxStorageBufferRange (4 GiB at most), and uint word indices at 16 GiB.
layout(std430, binding = 0) readonly buffer Params { ComputeParams P; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer BlockWords { uint w[]; };
layout(std430, binding = 2) readonly buffer Fibers { uint fibers[]; }; // 4 words per fiber
layout(std430, binding = 3) readonly buffer Luts { float luts[]; };   // [cap][code] row-major 3x3

const float COMPUTE_ANCHOR_SCALE = 1.525902189e-05; // f32 1.0 / 65535.0 (bits 0x37800080)
const uint64_t VIS_EMPTY = 0xFFFFFFFFFFFFFFFFul;
const uint ID_BITS = 34u;

// ---- block layout (docs/bitstream.md) ----

BlockWords block_words_of(uint f) {
    return BlockWords(packUint2x32(P.blocks_address) + uint64_t(f) * uint64_t(P.block_words * 4u));
}

uint c_block_byte(BlockWords base, uint i) {
    return (base.w[i >> 2] >> (8u * (i & 3u))) & 0xFFu;
}

struct Block {
    vec3 p0;
    vec3 p1;
    uint fiber;
    uint count;
    bool begin_;
    bool end_;
    uint cap;
};

// A block's header from its first five words (w3 is the fiber), so that a subgroup can pass a
// block between lanes in registers instead of reading it again.
Block block_from_words(uint f, uint w0, uint w1, uint w2, uint w3, uint w4, uint mode) {
    Block b;
    b.fiber = w3;
    uint meta = w4 & 0xFFu;
    uint spare = (w4 >> 8) & 0xFFu;
    // Clamped so that a corrupt block cannot send a decode loop past its words.
    b.count = clamp((meta & 63u) | ((spare >> 7) << 6), 1u, P.points_per_fiblet);
    b.begin_ = (meta & 0x80u) != 0u;
    // The last block of the array has no next anchor to join, whatever it says.
    b.end_ = (meta & 0x40u) != 0u || f + 1u >= P.fiblet_count;
    b.cap = mode == 0u ? 0u : (spare & 127u);
    // float(q) * scale: one rounded product, as the codec's `q as f32 * ANCHOR_SCALE`.
    b.p0 = vec3(float(w0 & 0xFFFFu), float(w0 >> 16), float(w1 & 0xFFFFu)) * COMPUTE_ANCHOR_SCALE;
    b.p1 = vec3(float(w1 >> 16), float(w2 & 0xFFFFu), float(w2 >> 16)) * COMPUTE_ANCHOR_SCALE;
    return b;
}

Block read_block(uint f, uint mode) {
    BlockWords base = block_words_of(f);
    return block_from_words(f, base.w[0], base.w[1], base.w[2], base.w[3], base.w[4], mode);
}

vec3 anchor_of_words(uint w0, uint w1) {
    return vec3(float(w0 & 0xFFFFu), float(w0 >> 16), float(w1 & 0xFFFFu)) * COMPUTE_ANCHOR_SCALE;
}

vec3 next_anchor(uint f) {
    BlockWords base = block_words_of(f + 1u);
    return anchor_of_words(base.w[0], base.w[1]);
}

// ---- rotations: row-major 3x3 as three row vectors; products without contraction ----

struct Rot {
    vec3 r0;
    vec3 r1;
    vec3 r2;
};

const Rot ROT_IDENTITY = Rot(vec3(1, 0, 0), vec3(0, 1, 0), vec3(0, 0, 1));

// (A*B)[r][c] = (A[r][0]*B[0][c] + A[r][1]*B[1][c]) + A[r][2]*B[2][c], as decode.rs `matmul`.
vec3 row_times(vec3 a, Rot b) {
    precise vec3 c = (a.x * b.r0 + a.y * b.r1) + a.z * b.r2;
    return c;
}

Rot rot_mul(Rot a, Rot b) {
    return Rot(row_times(a.r0, b), row_times(a.r1, b), row_times(a.r2, b));
}

// A * v: the first column of A * B for v = B's first column, in the order of decode.rs
// `matmul_col0`.
vec3 rot_times_vec(Rot a, vec3 v) {
    precise vec3 c = vec3((a.r0.x * v.x + a.r0.y * v.y) + a.r0.z * v.z,
                          (a.r1.x * v.x + a.r1.y * v.y) + a.r1.z * v.z,
                          (a.r2.x * v.x + a.r2.y * v.y) + a.r2.z * v.z);
    return c;
}

vec3 col0(Rot a) {
    return vec3(a.r0.x, a.r1.x, a.r2.x);
}

Rot lut_rot(uint cap, uint code) {
    uint i = (cap * 256u + code) * 9u;
    return Rot(vec3(luts[i], luts[i + 1u], luts[i + 2u]),
               vec3(luts[i + 3u], luts[i + 4u], luts[i + 5u]),
               vec3(luts[i + 6u], luts[i + 7u], luts[i + 8u]));
}

float dot_seq(vec3 a, vec3 b) {
    precise float d = (a.x * b.x + a.y * b.y) + a.z * b.z;
    return d;
}

vec3 cross_seq(vec3 a, vec3 b) {
    precise vec3 c = vec3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
    return c;
}

// decode.rs `anchor_frame` (sqrt and 1/x are not correctly rounded on every GPU: this is where
// GPU and CPU may differ by an ulp).
Rot anchor_frame(uint mode, vec3 p0, vec3 p1) {
    precise vec3 d = p1 - p0;
    float l2 = dot_seq(d, d);
    precise vec3 a = l2 > 0.0 ? d * (1.0 / sqrt(l2)) : vec3(1, 0, 0);
    if (mode == 0u) {
        const vec3 C = vec3(-0.70302316, 0.039959277, 0.71004345);
        vec3 b = cross_seq(a, C);
        float bl2 = dot_seq(b, b);
        if (!(bl2 > 1e-12)) {
            b = cross_seq(a, vec3(0, 0, 1));
            bl2 = dot_seq(b, b);
        }
        precise vec3 bn = b * (1.0 / sqrt(bl2));
        vec3 e = cross_seq(a, bn);
        precise vec3 en = e * (1.0 / sqrt(dot_seq(e, e)));
        return Rot(vec3(a.x, bn.x, en.x), vec3(a.y, bn.y, en.y), vec3(a.z, bn.z, en.z));
    }
    // best: the minimal rotation X -> b with b = a or -a (b.x >= 0, well conditioned), turned by
    // pi about its x axis when b = -a (its first two columns negated), so that G1 X = a.
    bool neg = a.x < 0.0;
    precise vec3 b = neg ? -a : a;
    precise float h = 1.0 / (1.0 + b.x);
    precise float yz = (b.y * b.z) * h;
    precise float m11 = 1.0 - (b.y * b.y) * h;
    precise float m22 = 1.0 - (b.z * b.z) * h;
    Rot m = Rot(vec3(b.x, -b.y, -b.z), vec3(b.y, m11, -yz), vec3(b.z, -yz, m22));
    if (neg) {
        m.r0.xy = -m.r0.xy;
        m.r1.xy = -m.r1.xy;
        m.r2.xy = -m.r2.xy;
    }
    return m;
}

// ---- the visibility word (compute/pack.rs) ----

uint64_t vis_pack(float depth, uint fiblet, uint segment, uint segment_bits) {
    uint depth_bits = floatBitsToUint(clamp(depth, 0.0, 1.0)) & 0x3FFFFFFFu;
    uint64_t id = (uint64_t(fiblet) << segment_bits) | uint64_t(segment);
    return (uint64_t(depth_bits) << ID_BITS) | (id & ((1ul << ID_BITS) - 1ul));
}

float vis_depth(uint64_t w) {
    return w == VIS_EMPTY ? 1.0 : uintBitsToFloat(uint(w >> ID_BITS));
}

#endif
