#version 460
#extension GL_GOOGLE_include_directive : require
// Culls fiblets (one per thread) and launches one mesh workgroup per survivor. Survivors are
// compacted through shared memory with an atomic, which needs no assumption on how many
// subgroups a workgroup has.
#extension GL_EXT_mesh_shader : require
#include "common.glsl"

layout(local_size_x = TASK_WORKGROUP) in;

layout(std430, binding = 0) readonly buffer Frame { FrameParams frame; };
layout(std430, binding = 1) readonly buffer Blocks { uint blocks[]; };
layout(std430, binding = 3) buffer Counters { uint counters[]; };

#include "fiblet.glsl"

layout(push_constant) uniform Push { uint first_fiblet; } pc;

struct Payload { uint fiblet[TASK_WORKGROUP]; };
taskPayloadSharedEXT Payload payload;

shared uint s_kept;
shared uint s_segments;

// METHOD §4: the fiblet lies in a sphere of radius R around its first point; keep it when the
// centre lies in the frustum dilated by R.
bool in_dilated_frustum(vec3 p_mm) {
    vec4 h = frame.view_proj * vec4(p_mm, 1.0);
    float r = frame.sphere_radius_mm;
    float w = h.w;
    return abs(h.x) < w + r * frame.cull.x
        && abs(h.y) < w + r * frame.cull.y
        && w > frame.cull.z - r
        && w < frame.cull.w + r;
}

void main() {
    if (gl_LocalInvocationIndex == 0u) {
        s_kept = 0u;
        s_segments = 0u;
    }
    barrier();
    uint group = gl_WorkGroupID.x + gl_WorkGroupID.y * gl_NumWorkGroups.x;
    uint f = pc.first_fiblet + group * TASK_WORKGROUP + gl_LocalInvocationIndex;
    if (f < frame.fiblet_count) {
        bool keep = true;
        if ((frame.flags & FLAG_FRUSTUM_CULL) != 0u) {
            keep = in_dilated_frustum(box_to_mm(anchor0(f * frame.block_words)));
        }
        if (keep) {
            payload.fiblet[atomicAdd(s_kept, 1u)] = f;
            // The mesh shader draws count − 1 segments, plus the join unless the fiber ends.
            uint base = f * frame.block_words;
            uint meta = block_byte(base, 16u);
            uint count = (meta & 63u) | ((block_byte(base, 17u) >> 7) << 6);
            uint segments = max(count, 1u) - 1u + ((meta & 0x40u) != 0u ? 0u : 1u);
            atomicAdd(s_segments, segments);
        }
    }
    barrier();
    uint kept = s_kept;
    if (gl_LocalInvocationIndex == 0u) {
        uint first = pc.first_fiblet + group * TASK_WORKGROUP;
        uint tested = first < frame.fiblet_count ? min(TASK_WORKGROUP, frame.fiblet_count - first) : 0u;
        uint c = (group % COUNTER_COPIES) * COUNTER_WORDS;
        atomicAdd(counters[c + COUNTER_TESTED], tested);
        atomicAdd(counters[c + COUNTER_CULLED_FRUSTUM], tested - kept);
        atomicAdd(counters[c + COUNTER_DECODED], kept);
        atomicAdd(counters[c + COUNTER_SEGMENTS], s_segments);
    }
    EmitMeshTasksEXT(kept, 1, 1);
}
