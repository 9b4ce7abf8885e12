#version 460
// One level of the compute rasterizer's max depth pyramid (compute/model.rs Pyramid::build).
// Level 0 is the visibility buffer's depth (1.0 where empty); texel (x, y) of level l + 1 holds
// the farthest of the up to 2x2 texels of level l it covers, so a fiblet nearer than a texel may
// be visible and one behind it is not.
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_GOOGLE_include_directive : require

layout(local_size_x = 8, local_size_y = 8) in;

layout(std430, binding = 0) readonly buffer Vis { uint64_t vis[]; };
layout(std430, binding = 1) buffer Pyramid { float pyramid[]; };

#include "pyramid.glsl"

const uint64_t VIS_EMPTY = 0xFFFFFFFFFFFFFFFFul;

void main() {
    uvec2 p = gl_GlobalInvocationID.xy;
    if (p.x >= pc.dst_width || p.y >= pc.dst_height) return;
    float m;
    if (pc.from_base != 0u) {
        uint64_t w = vis[p.y * pc.dst_width + p.x];
        m = w == VIS_EMPTY ? 1.0 : uintBitsToFloat(uint(w >> 34));
    } else {
        m = max_of_children(p);
    }
    pyramid[pc.dst_offset + p.y * pc.dst_width + p.x] = m;
}
