#version 460
// Writes the G-buffer's fiber id and tangent; depth comes from the rasterizer.
// Compiled twice: plain (flat inputs from a vertex shader) and with PER_PRIMITIVE (mesh shader
// per-primitive outputs).
#ifdef PER_PRIMITIVE
#extension GL_EXT_mesh_shader : require
#define INPUT_QUALIFIER perprimitiveEXT flat in
#else
#define INPUT_QUALIFIER flat in
#endif

layout(location = 0) INPUT_QUALIFIER uint i_fiber;
layout(location = 1) INPUT_QUALIFIER uint i_tangent;

layout(location = 0) out uint o_fiber;
layout(location = 1) out uint o_tangent;

void main() {
    o_fiber = i_fiber;
    o_tangent = i_tangent;
}
