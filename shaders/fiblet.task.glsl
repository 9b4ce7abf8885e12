#version 460
#extension GL_GOOGLE_include_directive : require
// Culls fiblets (one per thread) and launches one mesh workgroup per survivor. Survivors are
// compacted through shared memory with an atomic, which needs no assumption on how many
// subgroups a workgroup has.
#extension GL_EXT_mesh_shader : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#include "common.glsl"
#include "coverage.glsl"

layout(local_size_x = TASK_WORKGROUP) in;

layout(std430, binding = 0) readonly buffer Frame { FrameParams frame; };
layout(std430, binding = 3) buffer Counters { uint counters[]; };

#include "fiblet.glsl"

// One bit per fiblet: drawn and not occluded last frame (two-pass culling).
layout(std430, binding = 6) buffer Visibility { uint visible[]; };
// Max depth pyramid of this frame's first pass; level l is `levels[l]` = (width, height, offset).
layout(std430, binding = 7) readonly buffer Pyramid { float pyramid[]; };
layout(std430, binding = 8) readonly buffer PyramidInfo {
    uint level_count;
    uint pad1;
    uint pad2;
    uint pad3;
    uvec4 levels[PYRAMID_MAX_LEVELS];
} pyr;

// The paper's coverage buffer (METHOD §4), re-projected from the previous frame.
layout(std430, binding = 9) readonly buffer CoverageInfo { CoverageParams cov; };
layout(std430, binding = 10) readonly buffer CoverageDepth { uint coverage[]; };

// pass 0: one pass (frustum or no culling); 1: two-pass, early (fiblets visible last frame);
// 2: two-pass, late (everything else, tested against the pyramid of pass 1); 3: one pass,
// frustum then the paper's coverage test.
layout(push_constant) uniform Push { uint first_fiblet; uint pass; } pc;

struct Payload { uint fiblet[TASK_WORKGROUP]; };
taskPayloadSharedEXT Payload payload;

shared uint s_kept;
shared uint s_segments;
shared uint s_occluded;
shared uint s_frustum;
shared uint s_lod;
shared uint s_removed;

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


// Whether the box (centre c, half extents e, mm) lies wholly behind the pass-1 depth: its bounding
// cube's corners bound its screen rectangle and its nearest depth (METHOD §4 uses the same
// sphere; the test is conservative, so no visible fiblet is culled).
bool box_occluded(vec3 c, vec3 r) {
    vec2 lo = vec2(1e30);
    vec2 hi = vec2(-1e30);
    float near_z = 1.0;
    for (uint k = 0u; k < 8u; k++) {
        vec3 corner = c + r * vec3((k & 1u) != 0u ? 1.0 : -1.0, (k & 2u) != 0u ? 1.0 : -1.0, (k & 4u) != 0u ? 1.0 : -1.0);
        vec4 h = frame.view_proj * vec4(corner, 1.0);
        if (h.w <= frame.cull.z * 0.5) {
            return false; // reaches behind the near plane: keep
        }
        vec3 ndc = h.xyz / h.w;
        lo = min(lo, ndc.xy);
        hi = max(hi, ndc.xy);
        near_z = min(near_z, ndc.z);
    }
    vec2 size = frame.viewport.xy;
    // pixels whose diamond a line inside the rectangle can cross, plus a pixel of margin
    ivec2 p0 = ivec2(floor((lo * 0.5 + 0.5) * size)) - 1;
    ivec2 p1 = ivec2(floor((hi * 0.5 + 0.5) * size)) + 1;
    p0 = clamp(p0, ivec2(0), ivec2(size) - 1);
    p1 = clamp(p1, ivec2(0), ivec2(size) - 1);
    if (p1.x < p0.x || p1.y < p0.y) {
        return false;
    }
    uint level = 0u;
    // The finest level where the rectangle spans at most 4x4 texels: sixteen cached reads cost
    // little next to decoding a fiblet that a coarser read fails to cull.
    while (level + 1u < pyr.level_count && ((uint(p1.x) >> level) - (uint(p0.x) >> level) > 3u || (uint(p1.y) >> level) - (uint(p0.y) >> level) > 3u)) {
        level++;
    }
    uvec4 L = pyr.levels[level];
    uvec2 t0 = uvec2(p0) >> level;
    uvec2 t1 = min(uvec2(p1) >> level, L.xy - 1u);
    float far_depth = 0.0;
    for (uint y = t0.y; y <= t1.y; y++) {
        for (uint x = t0.x; x <= t1.x; x++) {
            far_depth = max(far_depth, pyramid[L.z + y * L.x + x]);
        }
    }
    return near_z > far_depth;
}

#include "coverage_lookup.glsl"

// Cuts and per-fiber criteria (interact.glsl, in box units).
#define INTERACT_BINDING 11
#include "interact.glsl"

// The compute backend's box of fiblet f (common.glsl spheroid_box), in mm; p0: its first point.
void fiblet_box_mm(uint f, vec3 p0, out vec3 bc, out vec3 be) {
    Block base = block_at(f);
    uint meta = block_byte(base, 16u);
    uint count = (meta & 63u) | ((block_byte(base, 17u) >> 7) << 6);
    bool last = (meta & 0x40u) != 0u || f + 1u >= frame.fiblet_count;
    vec3 pn = last ? p0 : box_to_mm(anchor0(block_at(f + 1u)));
    spheroid_box(p0, pn, last, clamp(count, 1u, frame.points_per_fiblet),
                 frame.max_step_mm, frame.box.w / 65535.0, 2e-4, bc, be);
}

// A hidden fiber, or a box (mm) wholly removed by a cut.
bool removed_by_interaction(uint f, vec3 p0) {
    if ((fiber_state(block_at(f).w[3]) & FIBER_HIDDEN) != 0u) return true;
    if (IP.cut_count == 0u) return false;
    vec3 bc;
    vec3 be;
    fiblet_box_mm(f, p0, bc, be);
    return box_removed((bc - frame.box.xyz) / frame.box.w, be / frame.box.w);
}

// A point (mm) behind the coverage (coverage_lookup.glsl).
bool behind_coverage(vec3 p_mm) {
    return behind_coverage(frame.view_proj * vec4(p_mm, 1.0), frame.viewport.xy);
}

void main() {
    if (gl_LocalInvocationIndex == 0u) {
        s_kept = 0u;
        s_segments = 0u;
        s_occluded = 0u;
        s_frustum = 0u;
        s_lod = 0u;
        s_removed = 0u;
    }
    barrier();
    uint group = gl_WorkGroupID.x + gl_WorkGroupID.y * gl_NumWorkGroups.x;
    uint f = pc.first_fiblet + group * TASK_WORKGROUP + gl_LocalInvocationIndex;
    if (f < frame.fiblet_count) {
        bool keep = true;
        vec3 p0 = box_to_mm(anchor0(block_at(f)));
        if ((frame.flags & FLAG_FRUSTUM_CULL) != 0u) {
            keep = in_dilated_frustum(p0);
            if (!keep && pc.pass != 1u) {
                atomicAdd(s_frustum, 1u);
            }
        }
        if (keep && (IP.states_on != 0u || IP.cut_count != 0u) && removed_by_interaction(f, p0)) {
            keep = false;
            if (pc.pass != 1u) {
                atomicAdd(s_removed, 1u);
            }
        }
        uint bit = 1u << (f & 31u);
        if (pc.pass == 1u) {
            keep = keep && (visible[f >> 5] & bit) != 0u;
        } else if (pc.pass == 2u) {
            bool occluded = false;
            if (keep) {
                vec3 bc;
                vec3 be;
                fiblet_box_mm(f, p0, bc, be);
                occluded = box_occluded(bc, be);
            }
            bool now = keep && !occluded;
            uint old = now ? atomicOr(visible[f >> 5], bit) : atomicAnd(visible[f >> 5], ~bit);
            if (occluded) {
                atomicAdd(s_occluded, 1u);
            }
            keep = now && (old & bit) == 0u;
        } else if (pc.pass == 3u && keep && cov.grid.w != 0u) {
            // METHOD §4: culled when the first point and the next fiblet's first point (its own
            // first point alone when the fiber ends here) both lie behind the coverage
            Block base = block_at(f);
            bool last = (block_byte(base, 16u) & 0x40u) != 0u || f + 1u >= frame.fiblet_count;
            bool occluded = behind_coverage(p0) && (last || behind_coverage(box_to_mm(anchor0(block_at(f + 1u)))));
            if (occluded) {
                atomicAdd(s_occluded, 1u);
            }
            keep = !occluded;
        }
        if (keep) {
            // METHOD §4 far level of detail: a sphere under LOD_PIXELS on screen becomes one
            // segment from the first point to the next fiblet's (or its second point).
            bool lod = false;
            if ((frame.flags & FLAG_LOD) != 0u) {
                float w = (frame.view_proj * vec4(p0, 1.0)).w;
                float cot_y = sqrt(max(frame.cull.y * frame.cull.y - 1.0, 0.0));
                lod = w > 0.0 && 2.0 * frame.sphere_radius_mm * cot_y * 0.5 * frame.viewport.y < LOD_PIXELS * w;
            }
            payload.fiblet[atomicAdd(s_kept, 1u)] = f | (lod ? PAYLOAD_LOD : 0u);
            // The mesh shader draws count − 1 segments, plus the join unless the fiber ends.
            Block base = block_at(f);
            uint meta = block_byte(base, 16u);
            uint count = (meta & 63u) | ((block_byte(base, 17u) >> 7) << 6);
            uint segments = lod ? 1u : max(count, 1u) - 1u + ((meta & 0x40u) != 0u ? 0u : 1u);
            atomicAdd(s_segments, segments);
            if (lod) {
                atomicAdd(s_lod, 1u);
            }
        }
    }
    barrier();
    uint kept = s_kept;
    if (gl_LocalInvocationIndex == 0u) {
        uint first = pc.first_fiblet + group * TASK_WORKGROUP;
        uint tested = first < frame.fiblet_count ? min(TASK_WORKGROUP, frame.fiblet_count - first) : 0u;
        uint c = (group % COUNTER_COPIES) * COUNTER_WORDS;
        // in two-pass culling each fiblet is tested (and culled) once, in the late pass
        if (pc.pass != 1u) {
            atomicAdd(counters[c + COUNTER_TESTED], tested);
        }
        atomicAdd(counters[c + COUNTER_CULLED_FRUSTUM], s_frustum);
        atomicAdd(counters[c + COUNTER_CULLED_OCCLUSION], s_occluded);
        atomicAdd(counters[c + COUNTER_CULLED_LOD], s_lod);
        atomicAdd(counters[c + COUNTER_CULLED_CUT], s_removed);
        atomicAdd(counters[c + COUNTER_DECODED], kept);
        atomicAdd(counters[c + COUNTER_SEGMENTS], s_segments);
    }
    EmitMeshTasksEXT(kept, 1, 1);
}
