#version 460
// Resolve pass of the compute rasterizer: the visibility buffer becomes the shared G-buffer
// (gbuffer.rs). Per pixel: fiber id = the block's fiber + 1 and tangent = the direction of the
// named segment, recomputed by a sequential decode of its fiblet, both into the storage images;
// depth = the word's exact float32 depth into a float buffer that the host copies into the D32
// image (depth formats are not storage images on most GPUs). Empty pixels get 0, 0 and 1.0, so
// no clear is needed.
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_GOOGLE_include_directive : require

#include "compute_common.glsl"

layout(local_size_x = SCREEN_WORKGROUP, local_size_y = SCREEN_WORKGROUP) in;

layout(std430, binding = 4) readonly buffer Vis { uint64_t vis[]; };
layout(std430, binding = 5) writeonly buffer Depth { float depth_out[]; };
layout(binding = 6, r32ui) uniform writeonly uimage2D fiber_image;
layout(binding = 7, r32ui) uniform writeonly uimage2D tangent_image; // common.glsl pack_direction
// Index within its fiber of the segment's first point (every block but the last holds N).
layout(binding = 8, r32ui) uniform writeonly uimage2D point_image;

// Direction of segment k of fiblet f (box units = world directions: the box is a uniform scale).
vec3 segment_tangent(uint f, uint k) {
    Block b = read_block(f, P.mode);
    if (k == 0u && b.count >= 2u) return b.p1 - b.p0;
    float step = uintBitsToFloat(fibers[b.fiber * 4u + 2u]);
    Rot g = anchor_frame(P.mode, b.p0, b.p1);
    BlockWords base = block_words_of(f);
    if (k + 1u < b.count) {
        // Segment k ends at point k + 1, reached along the forward axis of frame k + 1.
        for (uint j = 2u; j <= k + 1u; j++) g = rot_mul(g, lut_rot(b.cap, c_block_byte(base, 16u + j)));
        return col0(g);
    }
    // The join: from the last point to the next fiblet's first.
    vec3 last = b.count >= 2u ? b.p1 : b.p0;
    precise vec3 o = vec3(0.0);
    for (uint j = 2u; j < b.count; j++) {
        g = rot_mul(g, lut_rot(b.cap, c_block_byte(base, 16u + j)));
        precise vec3 u = step * col0(g);
        o = o + u;
    }
    if (b.count >= 3u) last = b.p1 + o;
    return next_anchor(f) - last;
}

void main() {
    uvec2 xy = gl_GlobalInvocationID.xy;
    uvec2 size = uvec2(P.viewport.xy);
    if (xy.x >= size.x || xy.y >= size.y) return;
    uint i = xy.y * size.x + xy.x;
    uint64_t w = vis[i];
    if (w == VIS_EMPTY) {
        depth_out[i] = 1.0;
        imageStore(fiber_image, ivec2(xy), uvec4(0u));
        imageStore(tangent_image, ivec2(xy), uvec4(0u));
        imageStore(point_image, ivec2(xy), uvec4(0u));
        return;
    }
    uint id = uint(w & ((1ul << ID_BITS) - 1ul));
    uint fiblet = id >> P.segment_bits;
    uint segment = id & ((1u << P.segment_bits) - 1u);
    uint fiber = block_words_of(fiblet).w[3];
    vec3 t = segment_tangent(fiblet, segment);
    if (!(dot(t, t) > 0.0)) t = vec3(1.0, 0.0, 0.0);
    depth_out[i] = uintBitsToFloat(uint(w >> ID_BITS));
    imageStore(fiber_image, ivec2(xy), uvec4(fiber + 1u));
    imageStore(tangent_image, ivec2(xy), uvec4(pack_direction(t)));
    uint first_block = fibers[fiber * 4u];
    imageStore(point_image, ivec2(xy), uvec4((fiblet - first_block) * P.points_per_fiblet + segment));
}
