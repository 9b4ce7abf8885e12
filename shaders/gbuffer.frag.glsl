#version 460
// Writes the G-buffer's fiber id and tangent; depth comes from the rasterizer.
// Compiled twice: plain (flat inputs from a vertex shader) and with PER_PRIMITIVE (mesh shader
// per-primitive outputs).
#ifdef PER_PRIMITIVE
#extension GL_EXT_mesh_shader : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_GOOGLE_include_directive : require
#define INPUT_QUALIFIER perprimitiveEXT flat in
// The mesh pipeline's cuts: a fragment whose 3-D point a cut removes is discarded, so what lies
// behind it shows (interact.glsl; the lines pipeline, float32 baseline, has no cuts).
#define INTERACT_BINDING 11
#include "interact.glsl"
#else
#define INPUT_QUALIFIER flat in
#endif

layout(location = 0) INPUT_QUALIFIER uint i_fiber;
layout(location = 1) INPUT_QUALIFIER uint i_tangent;
#ifdef PER_PRIMITIVE
layout(location = 2) INPUT_QUALIFIER uint i_point;
#endif

layout(location = 0) out uint o_fiber;
layout(location = 1) out uint o_tangent;
layout(location = 2) out uint o_point;

void main() {
#ifdef PER_PRIMITIVE
    if (IP.cut_count > 0u && point_removed(pixel_point(gl_FragCoord.xy, gl_FragCoord.z))) {
        discard;
    }
#endif
    o_fiber = i_fiber;
    o_tangent = i_tangent;
#ifdef PER_PRIMITIVE
    o_point = i_point;
#else
    // Float32 line strips (the baseline) carry no point index.
    o_point = 0u;
#endif
}
