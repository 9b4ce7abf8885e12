#version 460
#extension GL_GOOGLE_include_directive : require
// Plain line strips from decoded float32 points: what existing viewers do. One indirect draw
// per fiber (firstInstance = fiber index); vertices pulled from a storage buffer.
#include "common.glsl"

layout(std430, binding = 0) readonly buffer Frame { FrameParams frame; };
layout(std430, binding = 1) readonly buffer Points { float points[]; };

layout(location = 0) flat out uint o_fiber;
layout(location = 1) flat out uint o_tangent;

vec3 point(uint i) {
    return vec3(points[3 * i], points[3 * i + 1], points[3 * i + 2]);
}

void main() {
    uint i = uint(gl_VertexIndex);
    vec3 p = point(i);
    // The strip's provoking vertex is a segment's first vertex, so its tangent is to the next
    // point. A fiber's last vertex never provokes (clamped only to stay inside the buffer).
    uint last = uint(points.length()) / 3u - 1u;
    vec3 t = point(min(i + 1u, last)) - p;
    o_fiber = uint(gl_InstanceIndex) + 1u;
    o_tangent = pack_direction(dot(t, t) > 0.0 ? t : vec3(1.0, 0.0, 0.0));
    gl_Position = frame.view_proj * vec4(p, 1.0);
}
