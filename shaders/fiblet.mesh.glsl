#version 460
#extension GL_GOOGLE_include_directive : require
// Decodes one fiblet per workgroup into a line strip (METHOD §3) and writes the per-primitive
// fiber id and tangent for the G-buffer.
//
// Default: the parallel prefix product in exactly the order of fiblet_codec's
// `decode_parallel_prefix(width)` (docs/bitstream.md), with width = the subgroup size clamped to
// the workgroup, run through shared memory so that it needs no subgroup operations and works for
// any subgroup size (8 on lavapipe, 32 on NVIDIA). With SERIAL defined: one thread decodes the
// whole fiblet sequentially (`decode_sequential`'s order), the paper's "mesh, 1 thread" row.
#extension GL_EXT_mesh_shader : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_KHR_shader_subgroup_basic : require
#include "common.glsl"

layout(local_size_x = MESH_WORKGROUP) in;
layout(lines, max_vertices = MESH_MAX_VERTICES, max_primitives = MESH_MAX_PRIMITIVES) out;

layout(std430, binding = 0) readonly buffer Frame { FrameParams frame; };
// One f32 step (box units) per fiber: word 2 of each 4-word fiber entry.
layout(std430, binding = 2) readonly buffer Fibers { uint fibers[]; };
// Rotation tables: 256 row-major 3×3 f32 matrices per cap.
layout(std430, binding = 4) readonly buffer Rotations { float rotations[]; };
// Decoded points in mm, MAX_POINTS_PER_FIBLET per fiblet, written when FLAG_CAPTURE is set.
layout(std430, binding = 5) writeonly buffer Capture { float capture[]; };

#include "fiblet.glsl"

struct Payload { uint fiblet[TASK_WORKGROUP]; };
taskPayloadSharedEXT Payload payload;

// Only the built-ins we write (the full blocks would declare shading-rate capabilities).
out gl_MeshPerVertexEXT {
    vec4 gl_Position;
} gl_MeshVerticesEXT[];
perprimitiveEXT out gl_MeshPerPrimitiveEXT {
    bool gl_CullPrimitiveEXT;
} gl_MeshPrimitivesEXT[];

layout(location = 0) perprimitiveEXT flat out uint o_fiber[];
layout(location = 1) perprimitiveEXT flat out uint o_tangent[];

// Row-major 3×3 matrices as 9 floats; products in the CPU decoder's order, never fused.
#define MAT float[9]

MAT mat_load(uint cap, uint code) {
    uint b = (cap * 256u + code) * 9u;
    MAT m;
    for (uint k = 0u; k < 9u; k++) {
        m[k] = rotations[b + k];
    }
    return m;
}

MAT mat_identity() {
    return MAT(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
}

MAT mat_mul(MAT a, MAT b) {
    MAT c;
    for (uint r = 0u; r < 3u; r++) {
        for (uint k = 0u; k < 3u; k++) {
            precise float v = (a[3u * r] * b[k] + a[3u * r + 1u] * b[3u + k]) + a[3u * r + 2u] * b[6u + k];
            c[3u * r + k] = v;
        }
    }
    return c;
}

vec3 mat_mul_col0(MAT a, MAT b) {
    vec3 c;
    for (uint r = 0u; r < 3u; r++) {
        precise float v = (a[3u * r] * b[0] + a[3u * r + 1u] * b[3]) + a[3u * r + 2u] * b[6];
        c[r] = v;
    }
    return c;
}

vec3 cross3(vec3 a, vec3 b) {
    precise vec3 c = vec3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
    return c;
}

float dot3(vec3 a, vec3 b) {
    precise float d = (a.x * b.x + a.y * b.y) + a.z * b.z;
    return d;
}

#define MODE_PAPER 0u
#define MODE_BEST 1u
const vec3 PAPER_FRAME_VECTOR = vec3(-0.70302316, 0.039959277, 0.71004345);

// The block's first frame from its anchors (fiblet_codec `anchor_frame`).
MAT anchor_frame(uint mode, vec3 p0, vec3 p1) {
    precise vec3 d = p1 - p0;
    float l2 = dot3(d, d);
    precise vec3 a = l2 > 0.0 ? d * (1.0 / sqrt(l2)) : vec3(1.0, 0.0, 0.0);
    if (mode == MODE_PAPER) {
        vec3 b = cross3(a, PAPER_FRAME_VECTOR);
        float bl2 = dot3(b, b);
        if (!(bl2 > 1e-12)) {
            b = cross3(a, vec3(0.0, 0.0, 1.0));
            bl2 = dot3(b, b);
        }
        precise vec3 bn = b * (1.0 / sqrt(bl2));
        vec3 e = cross3(a, bn);
        precise vec3 en = e * (1.0 / sqrt(dot3(e, e)));
        return MAT(a.x, bn.x, en.x, a.y, bn.y, en.y, a.z, bn.z, en.z);
    }
    // The minimal rotation X → a is ill-conditioned near −X: there, take the one X → −a and
    // turn it by π about its own x axis (negate its first two columns).
    bool neg = a.x < 0.0;
    vec3 b = neg ? -a : a;
    precise float h = 1.0 / (1.0 + b.x);
    precise float yz = b.y * b.z * h;
    precise float m4 = 1.0 - b.y * b.y * h;
    precise float m8 = 1.0 - b.z * b.z * h;
    MAT m = MAT(b.x, -b.y, -b.z, b.y, m4, -yz, b.z, -yz, m8);
    if (neg) {
        m = MAT(-m[0], -m[1], m[2], -m[3], -m[4], m[5], -m[6], -m[7], m[8]);
    }
    return m;
}

shared vec3 s_points[MESH_MAX_VERTICES];
shared vec4 s_clip[MESH_MAX_VERTICES];
shared vec4 s_pos[MESH_MAX_VERTICES];
shared vec4 s_spare[MESH_MAX_VERTICES - MAX_POINTS_PER_FIBLET - 1];
shared uint s_second[MESH_MAX_VERTICES];
shared vec2 s_range[MESH_MAX_PRIMITIVES];
shared uint s_extra;

bool inside(vec4 c) {
    return abs(c.x) <= c.w && abs(c.y) <= c.w && c.z >= 0.0 && c.z <= c.w;
}

// Liang–Barsky against −w ≤ x, y ≤ w, 0 ≤ z ≤ w: the visible parameter range [t0, t1] of the
// segment a → b (t0 > t1 when none is visible).
vec2 clip_range(vec4 a, vec4 b) {
    float da[6] = float[6](a.w + a.x, a.w - a.x, a.w + a.y, a.w - a.y, a.z, a.w - a.z);
    float db[6] = float[6](b.w + b.x, b.w - b.x, b.w + b.y, b.w - b.y, b.z, b.w - b.z);
    float t0 = 0.0;
    float t1 = 1.0;
    for (int k = 0; k < 6; k++) {
        if (da[k] < 0.0 && db[k] < 0.0) {
            return vec2(1.0, 0.0);
        }
        if (da[k] < 0.0) {
            t0 = max(t0, da[k] / (da[k] - db[k]));
        } else if (db[k] < 0.0) {
            t1 = min(t1, da[k] / (da[k] - db[k]));
        }
    }
    return vec2(t0, t1);
}
#ifndef SERIAL
shared float s_rot[PREFIX_MAX_SLOTS * 9];
shared float s_lane_rot[MESH_WORKGROUP * 9];
shared vec3 s_sum[PREFIX_MAX_SLOTS];
shared vec3 s_lane_sum[MESH_WORKGROUP];
#endif

void store_rot(uint e, MAT m) {
#ifndef SERIAL
    for (uint k = 0u; k < 9u; k++) {
        s_rot[e * 9u + k] = m[k];
    }
#endif
}

void main() {
    uint entry = payload.fiblet[gl_WorkGroupID.x];
    uint f = entry & ~PAYLOAD_LOD;
    bool lod = (entry & PAYLOAD_LOD) != 0u;
    uint t = gl_LocalInvocationIndex;
    Block base = block_at(f);
    uint meta = block_byte(base, 16u);
    uint spare = block_byte(base, 17u);
    uint count = (meta & 63u) | ((spare >> 7) << 6);
    bool is_end = (meta & 0x40u) != 0u;
    uint fiber = base.w[3];
    uint mode = frame.flags >> 16;
    uint cap = mode == MODE_BEST ? (spare & 127u) : 0u;
    float step = uintBitsToFloat(fibers[4u * fiber + 2u]);
    uint n = frame.points_per_fiblet;
    count = min(count, n);
    vec3 p0 = anchor0(base);
    vec3 p1 = anchor1(base);
    uint m = count > 2u ? count - 2u : 0u;

    if (lod) {
        // one segment to the next fiblet's first point (or, at the fiber's end, to P1)
        if (t == 0u) {
            s_points[0] = p0;
            s_points[1] = !is_end ? anchor0(block_at(f + 1u)) : (count >= 2u ? p1 : p0);
        }
        count = 2u;
        is_end = true;
    } else {
#ifdef SERIAL
    if (t == 0u) {
        s_points[0] = p0;
        s_points[1] = p1;
        MAT g = anchor_frame(mode, p0, p1);
        precise vec3 o = vec3(0.0);
        for (uint j = 0u; j < m; j++) {
            g = mat_mul(g, mat_load(cap, block_byte(base, 18u + j)));
            o = vec3(o.x + step * g[0], o.y + step * g[3], o.z + step * g[6]);
            precise vec3 p = p1 + o;
            s_points[j + 2u] = p;
        }
    }
#else
    uint width = frame.prefix_width != 0u ? frame.prefix_width : gl_SubgroupSize;
    width = min(width, uint(MESH_WORKGROUP));
    uint k = (n - 2u + width - 1u) / width;
    bool lane = t < width;
    MAT r = mat_identity();
    if (lane) {
        MAT g1 = anchor_frame(mode, p0, p1);
        for (uint i = 0u; i < k; i++) {
            uint e = t * k + i;
            MAT le = e < m ? mat_load(cap, block_byte(base, 18u + e)) : mat_identity();
            if (i > 0u) {
                r = mat_mul(r, le);
            } else if (t == 0u) {
                r = mat_mul(g1, le);
            } else {
                r = le;
            }
            store_rot(e, r);
        }
        for (uint q = 0u; q < 9u; q++) {
            s_lane_rot[t * 9u + q] = r[q];
        }
    }
    barrier();
    // Inclusive Hillis–Steele scan of the lanes' last rotations: T[l] = T[l − off] · T[l].
    for (uint off = 1u; off < width; off *= 2u) {
        MAT a;
        MAT b;
        bool live = lane && t >= off;
        if (live) {
            for (uint q = 0u; q < 9u; q++) {
                a[q] = s_lane_rot[(t - off) * 9u + q];
                b[q] = s_lane_rot[t * 9u + q];
            }
        }
        barrier();
        if (live) {
            MAT c = mat_mul(a, b);
            for (uint q = 0u; q < 9u; q++) {
                s_lane_rot[t * 9u + q] = c[q];
            }
        }
        barrier();
    }
    // Steps δ·(frame's forward axis), summed within each lane.
    if (lane) {
        MAT prefix;
        if (t > 0u) {
            for (uint q = 0u; q < 9u; q++) {
                prefix[q] = s_lane_rot[(t - 1u) * 9u + q];
            }
        }
        precise vec3 s = vec3(0.0);
        for (uint i = 0u; i < k; i++) {
            uint e = t * k + i;
            MAT re;
            for (uint q = 0u; q < 9u; q++) {
                re[q] = s_rot[e * 9u + q];
            }
            vec3 g = t == 0u ? vec3(re[0], re[3], re[6]) : mat_mul_col0(prefix, re);
            precise vec3 u = vec3(step * g.x, step * g.y, step * g.z);
            s = i == 0u ? u : s + u;
            s_sum[e] = s;
        }
        s_lane_sum[t] = s;
    }
    barrier();
    for (uint off = 1u; off < width; off *= 2u) {
        vec3 a;
        vec3 b;
        bool live = lane && t >= off;
        if (live) {
            a = s_lane_sum[t - off];
            b = s_lane_sum[t];
        }
        barrier();
        if (live) {
            precise vec3 c = a + b;
            s_lane_sum[t] = c;
        }
        barrier();
    }
    for (uint e = t; e < m; e += MESH_WORKGROUP) {
        uint l = e / k;
        precise vec3 o = l == 0u ? s_sum[e] : s_lane_sum[l - 1u] + s_sum[e];
        precise vec3 p = p1 + o;
        s_points[e + 2u] = p;
    }
    if (t == 0u) {
        s_points[0] = p0;
        s_points[1] = p1;
    }
#endif
    }
    barrier();

    // The strip joins the next fiblet of the same fiber with one more segment.
    uint verts = count + (is_end ? 0u : 1u);
    uint prims = verts > 0u ? verts - 1u : 0u;
    if (t == 0u) {
        s_extra = 0u;
    }
    for (uint v = t; v < verts; v += MESH_WORKGROUP) {
        vec3 p = v < count ? s_points[v] : anchor0(block_at(f + 1u));
        vec3 mm = box_to_mm(p);
        s_points[v] = mm;
        s_clip[v] = frame.view_proj * vec4(mm, 1.0);
        if ((frame.flags & FLAG_CAPTURE) != 0u && v < count) {
            uint c = (f * MAX_POINTS_PER_FIBLET + v) * 3u;
            capture[c] = mm.x;
            capture[c + 1u] = mm.y;
            capture[c + 2u] = mm.z;
        }
    }
    barrier();
    // Clip every segment against the view volume here, as the vertex pipeline's clipper does:
    // lavapipe's mesh path draws wrong pixels for lines that leave the view, so a segment
    // crossing its boundary gets its outside end moved onto the boundary along the segment
    // (the projected line, its pixels and depths inside the view stay the same), and a segment
    // wholly outside is culled. An outside vertex shared by two visible segments needs two
    // positions: the second goes to a spare vertex slot.
    for (uint j = t; j < prims; j += MESH_WORKGROUP) {
        vec4 a = s_clip[j];
        vec4 b = s_clip[j + 1u];
        // the common case, both ends in view, needs no clipping
        s_range[j] = inside(a) && inside(b) ? vec2(0.0, 1.0) : clip_range(a, b);
    }
    barrier();
    for (uint v = t; v < verts; v += MESH_WORKGROUP) {
        vec4 c = s_clip[v];
        vec4 pos = c;
        uint second = v;
        if (!inside(c)) {
            bool left = v > 0u && s_range[v - 1u].x <= s_range[v - 1u].y;
            bool right = v < prims && s_range[v].x <= s_range[v].y;
            vec4 at_left = left ? mix(s_clip[v - 1u], c, s_range[v - 1u].y) : c;
            vec4 at_right = right ? mix(c, s_clip[v + 1u], s_range[v].x) : c;
            pos = left ? at_left : at_right;
            if (left && right) {
                uint slot = verts + atomicAdd(s_extra, 1u);
                if (slot < MESH_MAX_VERTICES) {
                    s_spare[slot - verts] = at_right;
                    second = slot;
                } else {
                    pos = c; // out of slots: leave this rare vertex as it is
                }
            }
        }
        s_pos[v] = pos;
        s_second[v] = second;
    }
    barrier();
    uint total = min(verts + s_extra, uint(MESH_MAX_VERTICES));
    SetMeshOutputsEXT(total, prims);
    for (uint v = t; v < total; v += MESH_WORKGROUP) {
        gl_MeshVerticesEXT[v].gl_Position = v < verts ? s_pos[v] : s_spare[v - verts];
    }
    for (uint j = t; j < prims; j += MESH_WORKGROUP) {
        gl_PrimitiveLineIndicesEXT[j] = uvec2(s_second[j], j + 1u);
        gl_MeshPrimitivesEXT[j].gl_CullPrimitiveEXT = s_range[j].x > s_range[j].y;
        vec3 d = s_points[j + 1u] - s_points[j];
        o_fiber[j] = fiber + 1u;
        o_tangent[j] = pack_direction(dot(d, d) > 0.0 ? d : vec3(1.0, 0.0, 0.0));
    }
}
