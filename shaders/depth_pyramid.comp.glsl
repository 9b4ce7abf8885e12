#version 460
// One level of the max depth pyramid for two-pass occlusion culling of the mesh pipeline.
// Level 0 is the G-buffer depth (copied to a buffer of f32); texel (x, y) of level l + 1 holds
// the farthest of the up to 2×2 texels of level l it covers, so a fiblet nearer than a texel
// may be visible and one behind it cannot be.
#extension GL_GOOGLE_include_directive : require
#include "limits.glsl"

layout(local_size_x = SCREEN_WORKGROUP, local_size_y = SCREEN_WORKGROUP) in;

layout(std430, binding = 0) readonly buffer Depth { float depth[]; };
layout(std430, binding = 1) buffer Pyramid { float pyramid[]; };

#include "pyramid.glsl"

void main() {
    uvec2 p = gl_GlobalInvocationID.xy;
    if (p.x >= pc.dst_width || p.y >= pc.dst_height) {
        return;
    }
    float m;
    if (pc.from_base != 0u) {
        m = depth[p.y * pc.dst_width + p.x];
    } else {
        m = max_of_children(p);
    }
    pyramid[pc.dst_offset + p.y * pc.dst_width + p.x] = m;
}
