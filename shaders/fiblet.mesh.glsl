#version 460
#extension GL_GOOGLE_include_directive : require
// Decodes one fiblet per workgroup into a line strip (METHOD §3) and writes the per-primitive
// fiber id and tangent for the G-buffer.
//
// Default: the parallel prefix product in exactly the order of fiblet_codec's
// `decode_parallel_prefix(width)` (docs/bitstream.md), with width = the subgroup size clamped to
// [LANES_MIN, MESH_WORKGROUP]. Lane l keeps its k = ⌈(N − 2)/width⌉ points in registers and
// exchanges lane totals with subgroup shuffles (5 rounds for 32 lanes), so that on NVIDIA — one
// 32-wide subgroup per workgroup — the decode uses no shared memory and no barrier, and every
// lane writes its own vertices and segments. Only where the workgroup spans several subgroups
// (lavapipe: 8 lanes) and a wider order is asked for (prefix_width 32, to check NVIDIA's order)
// do the exchanges go through shared memory, sized by a specialization constant so that devices
// that never need it reserve none. The lane sums are scanned in the same Hillis–Steele order as
// the CPU (not with subgroupInclusiveAdd, whose order is the driver's), and products are written
// out without fused multiply-adds (`precise`): the captured vertices are bit-equal to the CPU.
//
// With SERIAL defined: one thread decodes the whole fiblet sequentially (`decode_sequential`'s
// order), the paper's "mesh, 1 thread" row; the workgroup then writes the outputs from shared
// memory.
#extension GL_EXT_mesh_shader : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_shuffle_relative : require
#include "common.glsl"

layout(local_size_x = MESH_WORKGROUP) in;
layout(lines, max_vertices = MESH_MAX_VERTICES, max_primitives = MESH_MAX_PRIMITIVES) out;

// Set by raster.rs from the device. LANES_MIN: min(subgroup size, MESH_WORKGROUP), the narrowest
// prefix the shader runs (narrower requests are widened to it), which bounds the points a lane
// keeps in registers. CLIP_LINES: lavapipe's line clipping workaround (see clip_prepass).
layout(constant_id = 0) const uint LANES_MIN = MESH_WORKGROUP;
layout(constant_id = 1) const bool CLIP_LINES = false;

const uint LANE_SLOTS = (MAX_POINTS_PER_FIBLET - 2 + LANES_MIN - 1u) / LANES_MIN;
const bool SHARED_SCAN = LANES_MIN < MESH_WORKGROUP;
const uint SHARED_LANES = SHARED_SCAN ? MESH_WORKGROUP : 1u;
const uint CLIP_VERTICES = CLIP_LINES ? MESH_MAX_VERTICES : 1u;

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

// Only the built-in we write (the full block would declare shading-rate capabilities).
out gl_MeshPerVertexEXT {
    vec4 gl_Position;
} gl_MeshVerticesEXT[];

layout(location = 0) perprimitiveEXT flat out uint o_fiber[];
layout(location = 1) perprimitiveEXT flat out uint o_tangent[];
// Index within its fiber of the segment's first point (per-point colour maps).
layout(location = 2) perprimitiveEXT flat out uint o_point[];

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

// First column of a · b from b's first column (bit-identical to mat_mul's column 0).
vec3 mat_mul_col0(MAT a, vec3 b) {
    vec3 c;
    for (uint r = 0u; r < 3u; r++) {
        precise float v = (a[3u * r] * b.x + a[3u * r + 1u] * b.y) + a[3u * r + 2u] * b.z;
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

// What every invocation knows about the fiblet (Private variables, set once in main).
uint g_f;
// Index within the fiber of the block's first point (every block but a fiber's last holds N).
uint g_first_point;
uint g_fiber;
uint g_count;       // points of the block (2 for a far-LOD segment)
bool g_end;         // last block of its fiber: no joining segment
uint g_verts;       // count, plus the next fiblet's first point unless g_end
uint g_prims;       // g_verts − 1 segments
vec3 g_p0;          // anchors in mm
vec3 g_p1;
vec3 g_join;        // the next fiblet's first point in mm (read early: its latency overlaps)

// ---------------------------------------------------------------------------------------------
// lavapipe's clipping workaround (CLIP_LINES, set for CPU devices).
//
// Mesa's draw module (lavapipe's vertex processing, 25.0) clips mesh-shader lines inconsistently:
// its mesh middle end computes clip masks with x/y against the viewport (it treats only points,
// not lines, as guard-band primitives, unlike the vertex middle ends), while the clip stage,
// which llvmpipe runs with a points-and-lines guard band, passes every line whose mask has only
// x/y bits through unclipped — and such a line's outside vertices were never given the viewport
// transform, so they are rasterized at their clip-space coordinates. That is lavapipe's bug, not
// ours: the vertex path on the same device agrees with the CPU reference (99.9 %); without this
// workaround a line leaving the view is drawn as a stub from its inside end toward the outside
// end's raw clip x, y (cut short once its interpolated depth, heading for the raw clip z, passes
// 1) and its true end is missing: 97.8 % agreement in the clipped-near view, more pixels covered
// than the reference. Hardware clips correctly, so raster.rs turns this on only for CPU devices;
// elsewhere it is compiled out with its shared memory.
//
// The workaround moves a segment's outside end onto the view volume's boundary along the segment
// (the projected line, its pixels and depths inside the view stay the same), so no vertex is
// outside x/y. A segment wholly outside points both ends at one vertex behind the near plane,
// which every clipper discards. An outside vertex shared by two visible segments needs two
// positions: the second goes to a spare slot.
shared vec4 s_clip[CLIP_VERTICES];
shared vec4 s_pos[CLIP_VERTICES];
shared uint s_second[CLIP_VERTICES];
shared vec2 s_range[CLIP_VERTICES];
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

// A clipped end, rounded back into the view volume: one ulp outside x/y would bring the bug
// back for that line.
vec4 on_boundary(vec4 c) {
    return vec4(clamp(c.x, -c.w, c.w), clamp(c.y, -c.w, c.w), clamp(c.z, 0.0, c.w), c.w);
}

// Spares beyond g_verts, then one vertex behind the near plane for culled segments.
uint spare_limit() {
    return uint(MESH_MAX_VERTICES) - 1u;
}

uint spares() {
    return min(s_extra, spare_limit() - g_verts);
}

// With s_clip filled for every vertex: each segment's visible range and each vertex's position.
void clip_prepass() {
    uint t = gl_LocalInvocationIndex;
    uint prims = g_prims;
    if (t == 0u) {
        s_extra = 0u;
    }
    for (uint j = t; j < prims; j += MESH_WORKGROUP) {
        vec4 a = s_clip[j];
        vec4 b = s_clip[j + 1u];
        // the common case, both ends in view, needs no clipping
        s_range[j] = inside(a) && inside(b) ? vec2(0.0, 1.0) : clip_range(a, b);
    }
    barrier();
    for (uint v = t; v < g_verts; v += MESH_WORKGROUP) {
        vec4 c = s_clip[v];
        vec4 pos = c;
        uint second = v;
        if (!inside(c)) {
            bool left = v > 0u && s_range[v - 1u].x <= s_range[v - 1u].y;
            bool right = v < prims && s_range[v].x <= s_range[v].y;
            vec4 at_left = left ? on_boundary(mix(s_clip[v - 1u], c, s_range[v - 1u].y)) : c;
            vec4 at_right = right ? on_boundary(mix(c, s_clip[v + 1u], s_range[v].x)) : c;
            pos = left ? at_left : at_right;
            if (left && right) {
                uint slot = g_verts + atomicAdd(s_extra, 1u);
                if (slot < spare_limit()) {
                    s_pos[slot] = at_right;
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
}

// The spare and culling vertices (after SetMeshOutputsEXT).
void clip_write_extra() {
    uint first = g_verts;
    uint cull = g_verts + spares();
    for (uint v = first + gl_LocalInvocationIndex; v <= cull; v += MESH_WORKGROUP) {
        gl_MeshVerticesEXT[v].gl_Position = v < cull ? s_pos[v] : vec4(0.0, 0.0, -1.0, 1.0);
    }
}

// ---------------------------------------------------------------------------------------------
// Outputs. pass 0 (CLIP_LINES only) records clip coordinates; pass 1 writes vertex v (point q,
// mm) and, when it has a successor `next`, segment v.
void vertex(uint pass, uint v, vec3 q, bool has_next, vec3 next) {
    vec4 c = frame.view_proj * vec4(q, 1.0);
    if (pass == 0u) {
        s_clip[v] = c;
        return;
    }
    if (CLIP_LINES) {
        c = s_pos[v];
    }
    gl_MeshVerticesEXT[v].gl_Position = c;
    if ((frame.flags & FLAG_CAPTURE) != 0u && v < g_count) {
        uint o = (g_f * MAX_POINTS_PER_FIBLET + v) * 3u;
        capture[o] = q.x;
        capture[o + 1u] = q.y;
        capture[o + 2u] = q.z;
    }
    if (has_next) {
        uvec2 ends = uvec2(v, v + 1u);
        if (CLIP_LINES) {
            bool visible = s_range[v].x <= s_range[v].y;
            uint cull = g_verts + spares();
            ends = visible ? uvec2(s_second[v], v + 1u) : uvec2(cull);
        }
        gl_PrimitiveLineIndicesEXT[v] = ends;
        vec3 d = next - q;
        o_fiber[v] = g_fiber + 1u;
        o_point[v] = g_first_point + v;
        o_tangent[v] = pack_direction(dot(d, d) > 0.0 ? d : vec3(1.0, 0.0, 0.0));
    }
}

// Vertex v whose following point of the block, if any, is `ahead`; the block's last point also
// writes the joining vertex.
void vertex_then(uint pass, uint v, vec3 q, vec3 ahead) {
    if (v + 1u < g_count) {
        vertex(pass, v, q, true, ahead);
    } else if (!g_end) {
        vertex(pass, v, q, true, g_join);
        vertex(pass, v + 1u, g_join, false, g_join);
    } else {
        vertex(pass, v, q, false, q);
    }
}

#ifdef SERIAL
shared float s_points[MESH_MAX_VERTICES * 3];

vec3 point_at(uint v) {
    return vec3(s_points[3u * v], s_points[3u * v + 1u], s_points[3u * v + 2u]);
}

void store_point(uint v, vec3 p) {
    vec3 mm = box_to_mm(p);
    s_points[3u * v] = mm.x;
    s_points[3u * v + 1u] = mm.y;
    s_points[3u * v + 2u] = mm.z;
}

// The workgroup writes the outputs from s_points, one vertex per invocation.
void visit(uint pass, uint width) {
    for (uint v = gl_LocalInvocationIndex; v < g_verts; v += MESH_WORKGROUP) {
        bool has_next = v + 1u < g_verts;
        vertex(pass, v, point_at(v), has_next, has_next ? point_at(v + 1u) : vec3(0.0));
    }
}
#else
// Lanes exchange through subgroup shuffles, or through shared memory when a lane's partner may
// sit in another subgroup (all invocations call these, in uniform control flow).
shared float s_lane[SHARED_LANES * 9u];
bool g_shuffled;
uint g_lane;

// Lane (g_lane − off)'s matrix (undefined for g_lane < off).
MAT mat_up(MAT x, uint off) {
    MAT y;
    if (g_shuffled) {
        for (uint q = 0u; q < 9u; q++) {
            y[q] = subgroupShuffleUp(x[q], off);
        }
    } else {
        barrier();
        for (uint q = 0u; q < 9u; q++) {
            s_lane[g_lane * 9u + q] = x[q];
        }
        barrier();
        uint src = g_lane >= off ? g_lane - off : g_lane;
        for (uint q = 0u; q < 9u; q++) {
            y[q] = s_lane[src * 9u + q];
        }
    }
    return y;
}

// Lane (g_lane − off)'s vector (off > 0: from a lower lane; off = 0 is not used) or, with
// `down`, lane (g_lane + 1)'s.
vec3 vec_from(vec3 x, uint off, bool down) {
    if (g_shuffled) {
        return down ? subgroupShuffleDown(x, 1u) : subgroupShuffleUp(x, off);
    }
    barrier();
    s_lane[g_lane * 3u] = x.x;
    s_lane[g_lane * 3u + 1u] = x.y;
    s_lane[g_lane * 3u + 2u] = x.z;
    barrier();
    uint src = down ? min(g_lane + 1u, uint(SHARED_LANES) - 1u) : (g_lane >= off ? g_lane - off : g_lane);
    return vec3(s_lane[src * 3u], s_lane[src * 3u + 1u], s_lane[src * 3u + 2u]);
}

bool g_is_lane;
uint g_k;
vec3 g_pts[LANE_SLOTS]; // this lane's points 2 + g_lane·k + i, mm
vec3 g_next;            // the next lane's first point

// Each lane writes its own points; lane 0 also P1 (its successor is lane 0's first point) and
// the last lane, which has the fewest points, P0.
void visit(uint pass, uint width) {
    if (!g_is_lane) {
        return;
    }
    if (g_lane == width - 1u) {
        vertex_then(pass, 0u, g_p0, g_p1);
    }
    if (g_lane == 0u && g_count >= 2u) {
        vertex_then(pass, 1u, g_p1, g_pts[0]);
    }
    for (uint i = 0u; i < LANE_SLOTS; i++) {
        uint v = 2u + g_lane * g_k + i;
        if (i < g_k && v < g_count) {
            vec3 ahead = i + 1u < g_k ? g_pts[min(i + 1u, LANE_SLOTS - 1u)] : g_next;
            vertex_then(pass, v, g_pts[i], ahead);
        }
    }
}
#endif

void main() {
    uint entry = payload.fiblet[gl_WorkGroupID.x];
    uint f = entry & ~PAYLOAD_LOD;
    bool lod = (entry & PAYLOAD_LOD) != 0u;
    Block base = block_at(f);
    uint meta = block_byte(base, 16u);
    uint spare = block_byte(base, 17u);
    uint n = min(frame.points_per_fiblet, uint(MAX_POINTS_PER_FIBLET));
    uint count = min((meta & 63u) | ((spare >> 7) << 6), n);
    bool is_end = (meta & 0x40u) != 0u;
    vec3 p0 = anchor0(base);
    vec3 p1 = anchor1(base);
    if (lod) {
        // one segment to the next fiblet's first point (or, at the fiber's end, to P1)
        p1 = !is_end ? anchor0(block_at(f + 1u)) : (count >= 2u ? p1 : p0);
        count = 2u;
        is_end = true;
    }
    g_f = f;
    g_fiber = base.w[3];
    g_first_point = (f - fibers[4u * g_fiber]) * frame.points_per_fiblet;
    g_count = count;
    g_end = is_end;
    g_verts = count + (is_end ? 0u : 1u);
    g_prims = g_verts > 0u ? g_verts - 1u : 0u;
    g_p0 = box_to_mm(p0);
    g_p1 = box_to_mm(p1);
    if (!is_end) {
        g_join = box_to_mm(anchor0(block_at(f + 1u)));
    }
    // codes of the block (none for a far-LOD segment)
    uint m = !lod && count > 2u ? count - 2u : 0u;
    uint mode = frame.flags >> 16;
    uint cap = mode == MODE_BEST ? (spare & 127u) : 0u;

#ifdef SERIAL
    if (gl_LocalInvocationIndex == 0u) {
        store_point(0u, p0);
        store_point(1u, p1);
        if (m > 0u) {
            float step = uintBitsToFloat(fibers[4u * g_fiber + 2u]);
            MAT g = anchor_frame(mode, p0, p1);
            precise vec3 o = vec3(0.0);
            for (uint j = 0u; j < m; j++) {
                g = mat_mul(g, mat_load(cap, block_byte(base, 18u + j)));
                o = vec3(o.x + step * g[0], o.y + step * g[3], o.z + step * g[6]);
                precise vec3 p = p1 + o;
                store_point(j + 2u, p);
            }
        }
        if (!is_end) {
            s_points[3u * count] = g_join.x;
            s_points[3u * count + 1u] = g_join.y;
            s_points[3u * count + 2u] = g_join.z;
        }
    }
    barrier();
    uint width = 1u;
#else
    uint width = frame.prefix_width != 0u ? frame.prefix_width : gl_SubgroupSize;
    width = clamp(width, LANES_MIN, uint(MESH_WORKGROUP));
    // Shuffles need every lane in one subgroup; SHARED_SCAN false (no subgroup narrower than
    // the workgroup) makes this a constant and drops the shared-memory path.
    g_shuffled = !SHARED_SCAN || width <= gl_SubgroupSize;
    g_lane = g_shuffled ? gl_SubgroupInvocationID : gl_LocalInvocationIndex;
    g_is_lane = (!g_shuffled || gl_SubgroupID == 0u) && g_lane < width;
    g_k = (n - 2u + width - 1u) / width;
    if (m > 0u) {
        float step = uintBitsToFloat(fibers[4u * g_fiber + 2u]);
        uint lane = g_lane;
        uint k = g_k;
        // Lane-local products r_e = r_{e−1} · L_e (lane 0 starts from the anchor frame); only
        // their first columns are needed later.
        MAT g1 = anchor_frame(mode, p0, p1);
        MAT r = mat_identity();
        vec3 col[LANE_SLOTS];
        for (uint i = 0u; i < LANE_SLOTS; i++) {
            if (i < k) {
                uint e = lane * k + i;
                MAT le = g_is_lane && e < m ? mat_load(cap, block_byte(base, 18u + e)) : mat_identity();
                if (i > 0u) {
                    r = mat_mul(r, le);
                } else if (lane == 0u) {
                    r = mat_mul(g1, le);
                } else {
                    r = le;
                }
                col[i] = vec3(r[0], r[3], r[6]);
            }
        }
        // Inclusive Hillis–Steele scan of the lanes' last rotations: T[l] = T[l − off] · T[l].
        for (uint off = 1u; off < width; off *= 2u) {
            MAT a = mat_up(r, off);
            if (lane >= off) {
                r = mat_mul(a, r);
            }
        }
        MAT prefix = mat_up(r, 1u);
        // Steps δ·(frame's forward axis), summed within each lane.
        precise vec3 s = vec3(0.0);
        vec3 sum[LANE_SLOTS];
        for (uint i = 0u; i < LANE_SLOTS; i++) {
            if (i < k) {
                vec3 g = lane == 0u ? col[i] : mat_mul_col0(prefix, col[i]);
                precise vec3 u = vec3(step * g.x, step * g.y, step * g.z);
                s = i == 0u ? u : s + u;
                sum[i] = s;
            }
        }
        for (uint off = 1u; off < width; off *= 2u) {
            vec3 a = vec_from(s, off, false);
            if (lane >= off) {
                precise vec3 c = a + s;
                s = c;
            }
        }
        vec3 before = vec_from(s, 1u, false);
        for (uint i = 0u; i < LANE_SLOTS; i++) {
            if (i < k) {
                precise vec3 o = lane == 0u ? sum[i] : before + sum[i];
                precise vec3 p = p1 + o;
                g_pts[i] = box_to_mm(p);
            }
        }
        g_next = vec_from(g_pts[0], 0u, true);
    }
#endif

    if (CLIP_LINES) {
        visit(0u, width);
        barrier();
        clip_prepass();
    }
    uint extra = 0u;
    if (CLIP_LINES) {
        extra = spares() + 1u;
    }
    SetMeshOutputsEXT(g_verts + extra, g_prims);
    visit(1u, width);
    if (CLIP_LINES) {
        clip_write_extra();
    }
}
