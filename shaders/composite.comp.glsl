#version 460
#extension GL_GOOGLE_include_directive : require
// Several tractograms in one view: each is drawn and shaded on its own with the same camera,
// then laid over the accumulated picture where it is nearer (window depth from its G-buffer,
// 1 where nothing was drawn). Host: crates/fiblet-gpu/src/composite.rs.
#include "limits.glsl"

layout(local_size_x = SCREEN_WORKGROUP, local_size_y = SCREEN_WORKGROUP) in;

layout(binding = 0, rgba8) uniform image2D acc;
layout(binding = 1, std430) buffer AccDepth { float acc_depth[]; };
layout(binding = 2, rgba8) uniform readonly image2D src;
layout(binding = 3, std430) readonly buffer SrcDepth { float src_depth[]; };

layout(push_constant) uniform Push {
    uint width;
    uint height;
} pc;

void main() {
    uvec2 p = gl_GlobalInvocationID.xy;
    if (p.x >= pc.width || p.y >= pc.height) {
        return;
    }
    uint i = p.y * pc.width + p.x;
    float d = src_depth[i];
    if (d < acc_depth[i]) {
        acc_depth[i] = d;
        imageStore(acc, ivec2(p), imageLoad(src, ivec2(p)));
    }
}
