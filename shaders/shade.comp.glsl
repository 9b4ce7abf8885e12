#version 460
#extension GL_GOOGLE_include_directive : require
// Deferred shading of the G-buffer into an RGBA8 image (METHOD §5).
#include "common.glsl"

layout(local_size_x = SCREEN_WORKGROUP, local_size_y = SCREEN_WORKGROUP) in;

layout(binding = 0, r32ui) uniform readonly uimage2D fiber_ids;
layout(binding = 1, r32ui) uniform readonly uimage2D tangents;
layout(binding = 2, rgba8) uniform writeonly image2D colour;

#define SHADE_SOLID 0u
#define SHADE_ORIENTATION 1u
#define SHADE_FIBER 2u

layout(push_constant) uniform Push {
    vec4 solid;
    vec4 background;
    uint mode;
    uint width;
    uint height;
    uint pad;
} pc;

// A well-spread colour per fiber id (integer hash → hue).
vec3 fiber_colour(uint id) {
    uint h = id * 0x9E3779B9u;
    h ^= h >> 16;
    h *= 0x85EBCA6Bu;
    h ^= h >> 13;
    float hue = float(h & 0xFFFFu) / 65535.0;
    vec3 k = clamp(abs(fract(hue + vec3(0.0, 2.0 / 3.0, 1.0 / 3.0)) * 6.0 - 3.0) - 1.0, 0.0, 1.0);
    return mix(vec3(0.35), k, 0.8);
}

void main() {
    uvec2 p = gl_GlobalInvocationID.xy;
    if (p.x >= pc.width || p.y >= pc.height) {
        return;
    }
    uint id = imageLoad(fiber_ids, ivec2(p)).x;
    vec4 c = pc.background;
    if (id != 0u) {
        if (pc.mode == SHADE_ORIENTATION) {
            c = vec4(abs(unpack_direction(imageLoad(tangents, ivec2(p)).x)), 1.0);
        } else if (pc.mode == SHADE_FIBER) {
            c = vec4(fiber_colour(id - 1u), 1.0);
        } else {
            c = pc.solid;
        }
    }
    imageStore(colour, ivec2(p), c);
}
