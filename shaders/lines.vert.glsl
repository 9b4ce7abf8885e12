#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
// Plain line strips from decoded float32 points: what existing viewers do. One indirect draw
// per fiber (firstInstance = fiber index); vertices pulled from a storage buffer.
#include "common.glsl"

layout(std430, binding = 0) readonly buffer Frame { FrameParams frame; };
// The points, reached by device address (the array may exceed 4 GiB and 2³¹ floats).
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Point { float v[3]; };
layout(push_constant) uniform Push { uint point_count; } pc;

layout(location = 0) flat out uint o_fiber;
layout(location = 1) flat out uint o_tangent;

vec3 point(uint i) {
    Point p = Point(packUint2x32(frame.points_address) + uint64_t(i) * 12ul);
    return vec3(p.v[0], p.v[1], p.v[2]);
}

void main() {
    uint i = uint(gl_VertexIndex);
    vec3 p = point(i);
    // The strip's provoking vertex is a segment's first vertex, so its tangent is to the next
    // point. A fiber's last vertex never provokes (clamped only to stay inside the buffer).
    vec3 t = point(min(i + 1u, pc.point_count - 1u)) - p;
    o_fiber = uint(gl_InstanceIndex) + 1u;
    o_tangent = pack_direction(dot(t, t) > 0.0 ? t : vec3(1.0, 0.0, 0.0));
    gl_Position = frame.view_proj * vec4(p, 1.0);
}
