#version 460
// Compute rasterizer, one frame pass (crates/fiblet-gpu/src/compute/; docs/compute-raster.md).
//
// Each subgroup takes a batch of LANES fiblets: every lane tests one (frustum; occlusion in
// pass 2), a ballot collects the survivors, then each group of GROUP lanes decodes one survivor
// at a time in the parallel-prefix order of fiblet-codec `decode_parallel_prefix(.., GROUP)` (K
// codes per lane, Hillis-Steele scan over the group with shuffles; GROUP = 1 is the sequential
// decode, one fiblet a lane) and every lane draws its K segments with a DDA,
// writing 64-bit (depth, fiblet, segment) words: plain read, then atomicMin when nearer.
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_atomic_int64 : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_shader_subgroup_shuffle : require
#extension GL_KHR_shader_subgroup_shuffle_relative : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_GOOGLE_include_directive : require

// Subgroup width the decode order is written for; must equal gl_SubgroupSize (checked below).
layout(constant_id = 0) const uint LANES = 32;
// N, points per fiblet.
layout(constant_id = 1) const uint POINTS = 60;
// Profiling only (FIBLET_COMPUTE_PROFILE, docs/compute-raster.md): 0 draws; 1 decodes every
// surviving fiblet but rasterizes only one pixel per fiblet (decode cost); 2 only culls.
layout(constant_id = 2) const uint PROFILE = 0;
// Lanes that decode one fiblet together, a power of two up to LANES: the decode order is
// fiblet-codec `decode_parallel_prefix(.., GROUP)`; 1 is the sequential order.
layout(constant_id = 3) const uint GROUP = 32;
// 1: per batch, decode in one lane a fiblet instead when that is cheaper (sequential_is_cheaper).
layout(constant_id = 4) const uint ADAPTIVE = 0;
// Codes per lane: ceil((N - 2) / GROUP), as decode.rs.
const uint K = (POINTS - 2u + GROUP - 1u) / GROUP;
// Fiblets a subgroup decodes at once.
const uint ROUND = LANES / GROUP;
const uint NO_LANE = 0xFFFFFFFFu;

// The lowest lane set in a ballot of up to 64 lanes (the workgroup size), NO_LANE if none.
uint lowest_lane(uvec4 ballot) {
    if (ballot.x != 0u) return uint(findLSB(ballot.x));
    if (ballot.y != 0u) return 32u + uint(findLSB(ballot.y));
    return NO_LANE;
}

layout(local_size_x = 64) in;

#include "compute_common.glsl"
#include "coverage.glsl"

layout(std430, binding = 4) buffer Vis { uint64_t vis[]; };
layout(std430, binding = 5) buffer VisBits { uint visbits[]; };
layout(std430, binding = 6) readonly buffer Pyramid { float pyramid[]; };
// Indices of common.glsl (COUNTER_*), plus COUNTER_COMPUTE_ERROR.
layout(std430, binding = 7) buffer Counters {
    uint counters[COUNTER_WORDS];
    uint64_t segments64;   // segments drawn: 8 G segments overflow a 32-bit word
};

// The paper's coverage buffer (crates/fiblet-gpu/src/coverage.rs), for pass 3.
layout(std430, binding = 8) readonly buffer CoverageInfo { CoverageParams cov; };
layout(std430, binding = 9) readonly buffer CoverageDepth { uint coverage[]; };

#include "coverage_lookup.glsl"

// Cuts and per-fiber criteria (interact.glsl): fiblets removed before decode, then fragments
// whose 3-D point a cut removes.
#define INTERACT_BINDING 10
#include "interact.glsl"

layout(push_constant) uniform Push {
    uint pass_;        // 0: one pass, everything that passes the frustum; 1, 2: two-pass culling;
                       // 3: one pass, frustum then the paper's coverage test
    uint frustum_on;   // 0: no frustum test (culling none)
    uint group_count;  // workgroups dispatched (the loop strides by it)
    uint lod;          // 1: far level of detail (a fiblet under LOD_PIXELS becomes one segment)
} pc;

// ---- culling ----

// The box c +- e against the frustum planes: outside when entirely behind one plane.
bool box_in_frustum(vec3 c, vec3 e) {
    for (int i = 0; i < 6; i++) {
        vec3 n = P.planes[i].xyz;
        if (dot(n, c) + P.planes[i].w < -dot(abs(n), e)) return false;
    }
    return true;
}

// The box c +- e lies inside every plane: none of its segments needs clipping.
bool box_inside_frustum(vec3 c, vec3 e) {
    for (int i = 0; i < 6; i++) {
        vec3 n = P.planes[i].xyz;
        if (!(dot(n, c) + P.planes[i].w > dot(abs(n), e) + 1e-6)) return false;
    }
    return true;
}

// The fiblet's culling box in box units (common.glsl spheroid_box).
void fiblet_box(Block b, vec3 pn, out vec3 c, out vec3 e) {
    spheroid_box(b.p0, pn, b.end_, b.count, P.max_step, 1.0 / 65535.0, 1e-6, c, e);
}

uint level_offset(uint l) {
    return P.level_offset[l >> 2][l & 3u];
}

// Farthest pyramid depth over the inclusive pixel rectangle, from the finest level where it
// spans at most 4x4 texels (compute/model.rs Pyramid::max_over reads 2x2 of a level coarser:
// the same conservative bound, looser). Sixteen cached reads per tested fiblet cost little
// next to decoding one that a coarser read fails to cull.
float pyramid_max(uvec2 lo, uvec2 hi) {
    uint level = 0u;
    while (level + 1u < P.pyramid_levels &&
           (((hi.x >> level) - (lo.x >> level)) > 3u || ((hi.y >> level) - (lo.y >> level)) > 3u)) {
        level++;
    }
    uint w = (uint(P.viewport.x) + (1u << level) - 1u) >> level;
    uint base = level_offset(level);
    float m = 0.0;
    for (uint ty = lo.y >> level; ty <= (hi.y >> level); ty++) {
        for (uint tx = lo.x >> level; tx <= (hi.x >> level); tx++) {
            m = max(m, pyramid[base + ty * w + tx]);
        }
    }
    return m;
}

// The window-space bounds (pixels, depth) of the box c +- r from its corners (x/w, y/w, z/w
// are linear-fractional: extremes at corners); false when a corner is behind the eye or in
// front of the near plane.
bool box_window_bounds(vec3 c, vec3 r, out vec3 lo, out vec3 hi) {
    vec2 size = P.viewport.xy;
    lo = vec3(1e30);
    hi = vec3(-1e30);
    for (uint k = 0u; k < 8u; k++) {
        vec3 s = vec3((k & 1u) != 0u ? 1.0 : -1.0, (k & 2u) != 0u ? 1.0 : -1.0,
                      (k & 4u) != 0u ? 1.0 : -1.0);
        vec4 h = P.box_to_clip * vec4(c + s * r, 1.0);
        if (h.w <= 0.0 || h.z < 0.0) return false;
        vec3 n = h.xyz / h.w;
        vec3 p = vec3((n.x * 0.5 + 0.5) * size.x, (n.y * 0.5 + 0.5) * size.y, n.z);
        lo = min(lo, p);
        hi = max(hi, p);
    }
    return true;
}

// compute/model.rs sphere_occluded, for a box: its screen rectangle and nearest depth.
bool box_occluded(vec3 c, vec3 r) {
    vec2 size = P.viewport.xy;
    vec3 lo;
    vec3 hi;
    if (!box_window_bounds(c, r, lo, hi)) return false;
    float x0 = max(floor(lo.x) - 1.0, 0.0);
    float y0 = max(floor(lo.y) - 1.0, 0.0);
    float x1 = min(floor(hi.x) + 1.0, size.x - 1.0);
    float y1 = min(floor(hi.y) + 1.0, size.y - 1.0);
    if (x0 > x1 || y0 > y1) return true;
    return lo.z > pyramid_max(uvec2(x0, y0), uvec2(x1, y1));
}

// METHOD §4 far level of detail: the box's screen rectangle spans under LOD_PIXELS in both
// directions. The mesh pipeline tests the bounding sphere of radius (N + 1) · max step; the box
// is tighter, so fewer fiblets lose their detail.
bool box_small_on_screen(vec3 c, vec3 r) {
    vec3 lo;
    vec3 hi;
    return box_window_bounds(c, r, lo, hi) && all(lessThan(hi.xy - lo.xy, vec2(LOD_PIXELS)));
}

// ---- rasterization ----

// Whether the fiblet being drawn may have fragments a cut removes (set per fiblet: false when
// its box lies wholly in what every cut keeps, so its fragments skip the pixel test).
bool g_pixel_test = false;
// Some cut is a mesh (its fragments are tested per pixel; the other cuts clip segments).
bool g_mesh_cuts = false;
// A segment split into more pieces than raster_cut_segment holds: its fragments test every cut.
bool g_test_all = false;

void vis_write(uint x, uint y, uint64_t word) {
    uint i = y * uint(P.viewport.x) + x;
    // The plain read skips the atomic (and the cut test) for most pixels once the near surface
    // is drawn.
    if (word < vis[i]) {
        if (g_pixel_test && (g_mesh_cuts || g_test_all)) {
            float z = uintBitsToFloat(uint(word >> ID_BITS));
            vec3 q = pixel_point(vec2(x, y) + 0.5, z);
            if (g_test_all ? point_removed(q) : point_removed_by_mesh(q)) return;
        }
        atomicMin(vis[i], word);
    }
}

// The rule of cpu_raster.rs (Vulkan's Bresenham "diamond-exit" rule), operation for operation:
// Liang-Barsky clipping against the view volume, then along the major axis every pixel whose
// diamond |x - xc| + |y - yc| < 1/2 the segment leaves within (0, 1] of its length, depth linear
// in window space. compute/model.rs raster_segment is the same on the CPU.
bool clip_segment(inout vec4 a, inout vec4 b) {
    float da[6] = float[6](a.w + a.x, a.w - a.x, a.w + a.y, a.w - a.y, a.z, a.w - a.z);
    float db[6] = float[6](b.w + b.x, b.w - b.x, b.w + b.y, b.w - b.y, b.z, b.w - b.z);
    float t0 = 0.0;
    float t1 = 1.0;
    for (int k = 0; k < 6; k++) {
        if (da[k] < 0.0 && db[k] < 0.0) return false;
        if (da[k] < 0.0) {
            t0 = max(t0, da[k] / (da[k] - db[k]));
        } else if (db[k] < 0.0) {
            t1 = min(t1, da[k] / (da[k] - db[k]));
        }
    }
    if (t0 > t1) return false;
    vec4 na = a + (b - a) * t0;
    vec4 nb = a + (b - a) * t1;
    a = na;
    b = nb;
    return true;
}

vec3 to_window(vec4 c) {
    vec2 size = P.viewport.xy;
    return vec3((c.x / c.w + 1.0) * 0.5 * size.x, (c.y / c.w + 1.0) * 0.5 * size.y, c.z / c.w);
}

// A segment in window coordinates, both ends inside the view volume. Along the major axis, the
// pixel of each column whose diamond |x - xc| + |y - yc| < 1/2 the segment leaves within (0, 1]
// of its length. The diamond is the intersection of the slabs |u1| < 1/2 and |u2| < 1/2
// (u1 = x + y, u2 = x - y about the centre), so the line is inside it for s in
// [max(entries), min(exits)]: two reciprocals per segment and a few multiply-adds per pixel,
// where the CPU reference (cpu_raster.rs diamond_exit) walks the four edges with a division
// each. The two agree but at exact ties (a line through a diamond's corner).
void raster_window(vec3 pa, vec3 pb, uint fiblet, uint segment) {
    vec3 d = pb - pa;
    if (abs(d.x) < 1e-9 && abs(d.y) < 1e-9) return;
    bool x_major = abs(d.x) >= abs(d.y);
    float a0 = x_major ? pa.x : pa.y;
    float b0 = x_major ? pa.y : pa.x;
    float da = x_major ? d.x : d.y;
    float db = x_major ? d.y : d.x;
    int n_major = int(x_major ? P.viewport.x : P.viewport.y);
    int n_minor = int(x_major ? P.viewport.y : P.viewport.x);
    // The columns whose diamond the segment may leave (compute/model.rs major_range): with
    // |slope| <= 1 it leaves through the diamond's forward edges, at a major coordinate in
    // [c, c + 1/2] (backwards [c - 1/2, c]) that lies on the segment; 1e-3 pixel of cushion.
    const float EPS = 1e-3;
    int lo = da > 0.0 ? int(floor(a0 - EPS)) : int(ceil(a0 + da - 0.5 - EPS));
    int hi = da > 0.0 ? int(floor(a0 + da - 0.5 + EPS)) : int(ceil(a0 + EPS)) - 1;
    lo = max(lo, 0);
    hi = min(hi, n_major - 1);
    float inv_da = 1.0 / da;
    // A zero denominator gives infinite slab bounds: an unbounded slab when the line runs inside
    // it, an empty one when it runs outside.
    float inv1 = 1.0 / (da + db);
    float inv2 = 1.0 / (da - db);
    for (int i = lo; i <= hi; i++) {
        float centre = float(i) + 0.5;
        float t = (centre - a0) * inv_da;
        int j = int(floor(b0 + t * db));
        if (j < 0 || j >= n_minor) continue;
        float ax = a0 - centre;
        float ay = b0 - (float(j) + 0.5);
        float u1 = ax + ay;
        float u2 = ax - ay;
        float s1a = (0.5 - u1) * inv1;
        float s1b = (-0.5 - u1) * inv1;
        float s2a = (0.5 - u2) * inv2;
        float s2b = (-0.5 - u2) * inv2;
        float s_in = max(min(s1a, s1b), min(s2a, s2b));
        float s_out = min(max(s1a, s1b), max(s2a, s2b));
        if (!(s_in < s_out && s_out > 0.0 && s_out <= 1.0)) continue;
        float z = pa.z + clamp(t, 0.0, 1.0) * d.z;
        uvec2 xy = x_major ? uvec2(i, j) : uvec2(j, i);
        vis_write(xy.x, xy.y, vis_pack(z, fiblet, segment, P.segment_bits));
    }
}

// A segment in clip coordinates: Liang-Barsky clipping first (cpu_raster.rs).
void raster_clipped(vec4 a, vec4 b, uint fiblet, uint segment) {
    if (!clip_segment(a, b)) return;
    if (!(a.w > 0.0 && b.w > 0.0)) return;
    raster_window(to_window(a), to_window(b), fiblet, segment);
}

// The parts of a segment the half-space, slab and box cuts keep, clipped in clip space (the
// planes are linear there): the part [t0, t1] inside every region kept, minus the part inside
// each region removed, as at most two pieces (a third split tests every cut per pixel instead).
// Mesh cuts are left to the pixel test.
void raster_cut_segment(vec4 a, vec4 b, uint fiblet, uint segment) {
    float t0 = 0.0;
    float t1 = 1.0;
    for (uint i = 0u; i < IP.cut_count; i++) {
        if (IP.cuts[i].kind == CUT_MESH || IP.cuts[i].remove_inside != 0u) continue;
        float lo;
        float hi;
        convex_interval(i, a, b, lo, hi);
        t0 = max(t0, lo);
        t1 = min(t1, hi);
    }
    if (!(t0 < t1)) return;
    // Pieces [t0, t1] and [u0, u1] (empty while u0 >= u1).
    float u0 = 1.0;
    float u1 = 0.0;
    g_test_all = false;
    for (uint i = 0u; i < IP.cut_count; i++) {
        if (IP.cuts[i].kind == CUT_MESH || IP.cuts[i].remove_inside == 0u) continue;
        float lo;
        float hi;
        convex_interval(i, a, b, lo, hi);
        if (!(lo < hi)) continue;
        // First piece minus [lo, hi].
        if (hi > t0 && lo < t1) {
            if (lo > t0 && hi < t1) {
                if (u0 < u1) {
                    g_test_all = true;
                } else {
                    u0 = hi;
                    u1 = t1;
                    t1 = lo;
                }
            } else if (lo > t0) {
                t1 = lo;
            } else if (hi < t1) {
                t0 = hi;
            } else {
                t0 = 1.0;
                t1 = 0.0;
            }
        }
        // Second piece minus [lo, hi].
        if (u0 < u1 && hi > u0 && lo < u1) {
            if (lo > u0 && hi < u1) {
                g_test_all = true;
            } else if (lo > u0) {
                u1 = lo;
            } else if (hi < u1) {
                u0 = hi;
            } else {
                u0 = 1.0;
                u1 = 0.0;
            }
        }
    }
    if (t0 < t1) raster_clipped(a + (b - a) * t0, a + (b - a) * t1, fiblet, segment);
    if (u0 < u1) raster_clipped(a + (b - a) * u0, a + (b - a) * u1, fiblet, segment);
    g_test_all = false;
}

void raster_segment(vec4 a, vec4 b, uint fiblet, uint segment) {
    if (g_pixel_test) {
        raster_cut_segment(a, b, fiblet, segment);
    } else {
        raster_clipped(a, b, fiblet, segment);
    }
}

vec4 clip_of(vec3 p) {
    return P.box_to_clip * vec4(p, 1.0);
}

// ---- one fiblet, decoded and drawn by a group of GROUP lanes (uniform control flow) ----

// Draws segment `e + 1` (from point e + 1 to e + 2) of fiblet f, ending at clip point c.
void draw_code_segment(bool inside, vec4 prev, vec3 prev_w, vec4 c, vec3 cw, uint f, uint e) {
    if (PROFILE != 0u) return;
    if (inside) {
        raster_window(prev_w, cw, f, e + 1u);
    } else {
        raster_segment(prev, c, f, e + 1u);
    }
}

// The fiblet's first segment (P0-P1, by `seg0`) and the join to the next fiblet (by `join`),
// or in the decode profile one pixel of its last point.
void draw_fiblet_ends(uint f, Block b, uint count, vec3 last_point, vec3 next_p0, bool seg0,
                      bool join) {
    if (PROFILE != 0u) {
        // One pixel per fiblet keeps the decode observable (not optimised away).
        vec4 c = clip_of(last_point);
        if (join && c.w > 0.0 && abs(c.x) < c.w && abs(c.y) < c.w) {
            vec2 px = (c.xy / c.w * 0.5 + 0.5) * P.viewport.xy;
            vis_write(uint(px.x), uint(px.y), vis_pack(c.z / c.w, f, 0u, P.segment_bits));
        }
        return;
    }
    if (seg0 && count >= 2u) {
        raster_segment(clip_of(b.p0), clip_of(b.p1), f, 0u);
    }
    if (join && !b.end_) {
        raster_segment(clip_of(last_point), clip_of(next_p0), f, count - 1u);
    }
}

// One lane decodes and draws one fiblet in the sequential order (= decode_parallel_prefix(..,
// 1)): the frame, the offset from P1 and the previous point stream through registers, no
// arrays and no shuffles, so lanes may diverge.
void draw_fiblet_lane(uint f, Block b, float step, vec3 next_p0, bool inside) {
    uint count = b.count;
    uint m = count >= 3u ? count - 2u : 0u;
    vec3 last_point = count >= 2u ? b.p1 : b.p0;
    BlockWords base = block_words_of(f);
    Rot r = anchor_frame(P.mode, b.p0, b.p1);
    vec4 prev = clip_of(b.p1);
    // Most fiblets lie wholly in view: their segments skip clipping, and each point is
    // projected to the window once instead of once per segment end.
    vec3 prev_w = inside ? to_window(prev) : vec3(0.0);
    precise vec3 acc = vec3(0.0);
    for (uint e = 0u; e < m; e++) {
        r = rot_mul(r, lut_rot(b.cap, c_block_byte(base, 18u + e)));
        precise vec3 u = step * col0(r);
        acc = e == 0u ? u : acc + u;
        precise vec3 p = b.p1 + acc;
        vec4 c = clip_of(p);
        vec3 cw = inside ? to_window(c) : vec3(0.0);
        draw_code_segment(inside, prev, prev_w, c, cw, f, e);
        prev = c;
        prev_w = cw;
        last_point = p;
    }
    draw_fiblet_ends(f, b, count, last_point, next_p0, true, true);
}

// Every lane of the subgroup calls this; each group of GROUP lanes decodes its own fiblet
// (`has_fiblet`: the group has one this round), so the shuffles stay inside a group and the
// control flow around them stays uniform. `next_p0`: the next fiblet's first point (b.p0 at a
// fiber's end); `inside`: the fiblet's box lies wholly in view (no segment needs clipping).
// Both come from the culling test.
void draw_fiblet_group(bool has_fiblet, uint f, Block b, float step, vec3 next_p0, bool inside) {
    // One lane a fiblet never comes here (main decodes those in their own lanes); the early
    // return keeps the K = N - 2 register arrays of that width out of the compiled shader.
    if (GROUP == 1u) return;
    uint lane = gl_SubgroupInvocationID;
    uint gl = lane & (GROUP - 1u);
    uint group_base = lane - gl;
    uint count = has_fiblet ? b.count : 0u;
    // Codes this fiblet holds (count - 2); 0 makes every lane an identity, drawing nothing.
    uint m = count >= 3u ? count - 2u : 0u;
    // Last point of the fiblet (for the join), known to the lane that decodes it.
    vec3 last_point = count >= 2u ? b.p1 : b.p0;
    // Lanes that draw the first segment (P0-P1) and the join: idle slots past the last code
    // when there are (N = 60: 64 slots for 58 codes), so that no lane draws more than K.
    uint m_slots = count >= 2u ? count - 2u : 0u;
    uint seg0_lane = m_slots + 1u < GROUP * K ? (m_slots + 1u) / K : 0u;
    uint join_lane = m_slots < GROUP * K ? m_slots / K : GROUP - 1u;
    Rot g1 = anchor_frame(P.mode, b.p0, b.p1);
    BlockWords base = block_words_of(f);
    // K codes per lane of the group: the first columns of the lane-local products (the only
    // part of them the points need), a scan of the lane products over the group, the
    // lane-local offset sums and a second scan (docs/compute-raster.md).
    vec3 s[K];
    Rot t = gl == 0u ? g1 : ROT_IDENTITY;
    for (uint i = 0u; i < K; i++) {
        uint e = gl * K + i;
        if (e < m) {
            Rot le = lut_rot(b.cap, c_block_byte(base, 18u + e));
            t = i == 0u && gl != 0u ? le : rot_mul(t, le);
        }
        s[i] = col0(t);
    }
    // Inclusive scan of the lane products: t[l] = t[l - off] * t[l].
    for (uint off = 1u; off < GROUP; off *= 2u) {
        Rot o = Rot(subgroupShuffleUp(t.r0, off), subgroupShuffleUp(t.r1, off),
                    subgroupShuffleUp(t.r2, off));
        if (gl >= off) t = rot_mul(o, t);
    }
    Rot tx = Rot(subgroupShuffleUp(t.r0, 1u), subgroupShuffleUp(t.r1, 1u),
                 subgroupShuffleUp(t.r2, 1u));
    for (uint i = 0u; i < K; i++) {
        // s[i] holds col0 of the lane-local product; T[l-1] * R col0 = T[l-1] * (R col0).
        vec3 g = gl == 0u ? s[i] : rot_times_vec(tx, s[i]);
        precise vec3 u = step * g;
        precise vec3 acc = i == 0u ? u : s[i - 1u] + u;
        s[i] = acc;
    }
    precise vec3 ts = s[K - 1u];
    for (uint off = 1u; off < GROUP; off *= 2u) {
        vec3 o = subgroupShuffleUp(ts, off);
        precise vec3 sum = o + ts;
        if (gl >= off) ts = sum;
    }
    vec3 tsx = subgroupShuffleUp(ts, 1u);
    // Points 2 + gl*K + i; the segment ending at point j is segment j - 1.
    vec3 prev_last = subgroupShuffleUp(b.p1 + (gl == 0u ? s[K - 1u] : tsx + s[K - 1u]), 1u);
    vec4 prev = clip_of(gl == 0u ? b.p1 : prev_last);
    vec3 prev_w = inside ? to_window(prev) : vec3(0.0);
    for (uint i = 0u; i < K; i++) {
        uint e = gl * K + i;
        precise vec3 o = gl == 0u ? s[i] : tsx + s[i];
        precise vec3 p = b.p1 + o;
        vec4 c = clip_of(p);
        vec3 cw = inside ? to_window(c) : vec3(0.0);
        if (e < m) {
            draw_code_segment(inside, prev, prev_w, c, cw, f, e);
            if (e == m - 1u) last_point = p;
        }
        prev = c;
        prev_w = cw;
    }
    uint last_lane = m > 0u ? (m - 1u) / K : 0u;
    last_point = subgroupShuffle(last_point, group_base + last_lane);
    if (has_fiblet) {
        draw_fiblet_ends(f, b, count, last_point, next_p0, gl == seg0_lane, gl == join_lane);
    }
}

// Per batch: decode every survivor in its own lane (sequential order) when that is cheaper
// than the rounds of groups, by the count of 3x3 products on the longest lane: N - 2 in one
// lane against ceil(survivors / ROUND) rounds of K + log2(GROUP) (the lane-local codes and the
// scan). Many survivors (no culling): one fiblet a lane; a few (occlusion culling): groups.
bool sequential_is_cheaper(uint survivors) {
    if (ADAPTIVE == 0u || GROUP == 1u) return false;
    uint rounds = (survivors + ROUND - 1u) / ROUND;
    return POINTS - 2u <= rounds * (K + uint(findMSB(GROUP)));
}

void main() {
    if (gl_SubgroupSize != LANES) {
        // The decode order (and K) was specialised for another width: say so, draw nothing.
        if (subgroupElect()) atomicOr(counters[COUNTER_COMPUTE_ERROR], 1u);
        return;
    }
    uint lane = gl_SubgroupInvocationID;
    for (uint i = 0u; i < IP.cut_count; i++) {
        g_mesh_cuts = g_mesh_cuts || IP.cuts[i].kind == CUT_MESH;
    }
    uint batch_size = gl_WorkGroupSize.x;
    uint batches = (P.fiblet_count + batch_size - 1u) / batch_size;
    // Counted per lane over the whole grid-stride loop, added to the global counters once:
    // one atomic per batch on the same few words serialises in L2.
    uint n_tested = 0u;
    uint n_frustum = 0u;
    uint n_removed = 0u;
    uint n_occluded = 0u;
    uint n_draw = 0u;
    uint n_lod = 0u;
    uint n_lane_decoded = 0u;
    uint n_segments = 0u;
    for (uint batch = gl_WorkGroupID.x; batch < batches; batch += pc.group_count) {
        uint f0 = batch * batch_size + gl_SubgroupID * LANES;
        uint f = f0 + lane;
        bool valid = f < P.fiblet_count;
        // The subgroup's visibility bits: LANES consecutive fiblets from f0 (f0 is a multiple of
        // LANES), in one word when LANES <= 32, in LANES / 32 whole words otherwise.
        uint word = f >> 5;
        uint bit = 1u << (f & 31u);
        bool was_visible = pc.pass_ != 0u && valid && (visbits[word] & bit) != 0u;
        // Pass 1 looks only at the fiblets visible last frame.
        bool look = valid && (pc.pass_ != 1u || was_visible);
        uint w0 = 0u, w1 = 0u, w2 = 0u, w3 = 0u, w4 = 0u;
        if (look) {
            BlockWords base = block_words_of(f);
            w0 = base.w[0];
            w1 = base.w[1];
            w2 = base.w[2];
            w3 = base.w[3];
            w4 = base.w[4];
        }
        // The next fiblet's first point is the next lane's anchor; the last lane reads it.
        uint nw0 = subgroupShuffleDown(w0, 1u);
        uint nw1 = subgroupShuffleDown(w1, 1u);
        bool next_looked = subgroupShuffleDown(look, 1u);
        bool draw = false;
        bool occluded = false;
        bool inside = false;
        // Fragments of this fiblet need the cut's pixel test.
        bool pixel_test = false;
        // Far level of detail: the lane draws its fiblet as one segment lod_a-lod_b itself.
        bool lod = false;
        vec3 lod_a = vec3(0.0);
        vec3 lod_b = vec3(0.0);
        if (look) {
            Block b = block_from_words(f, w0, w1, w2, w3, w4, P.mode);
            if (!b.end_ && (lane == LANES - 1u || !next_looked)) {
                BlockWords nb = block_words_of(f + 1u);
                nw0 = nb.w[0];
                nw1 = nb.w[1];
            }
            vec3 pn = b.end_ ? b.p0 : anchor_of_words(nw0, nw1);
            vec3 centre;
            vec3 extent;
            fiblet_box(b, pn, centre, extent);
            bool in_frustum = pc.frustum_on == 0u || box_in_frustum(centre, extent);
            // Criteria (hidden fibers) and cuts remove whole fiblets before any other test.
            bool kept = (fiber_state(b.fiber) & FIBER_HIDDEN) == 0u
                && (IP.cut_count == 0u || !box_removed(centre, extent));
            if (pc.pass_ != 1u) {
                n_removed += kept ? 0u : 1u;
                n_frustum += kept && !in_frustum ? 1u : 0u;
            }
            in_frustum = in_frustum && kept;
            pixel_test = kept && IP.cut_count > 0u && !box_kept(centre, extent);
            if (pc.pass_ == 0u) {
                n_tested++;
                draw = in_frustum;
            } else if (pc.pass_ == 3u) {
                // METHOD §4: culled when the first point and the next fiblet's first point (its
                // own alone where the fiber ends) both lie behind the coverage, one fetch each.
                n_tested++;
                bool behind = in_frustum
                    && behind_coverage(P.box_to_clip * vec4(b.p0, 1.0), P.viewport.xy)
                    && (b.end_ || behind_coverage(P.box_to_clip * vec4(pn, 1.0), P.viewport.xy));
                n_occluded += behind ? 1u : 0u;
                draw = in_frustum && !behind;
            } else if (pc.pass_ == 1u) {
                draw = in_frustum;
            } else {
                n_tested++;
                occluded = !in_frustum || box_occluded(centre, extent);
                n_occluded += in_frustum && occluded ? 1u : 0u;
                // Drawn in pass 1: visible last frame and in the frustum.
                draw = !occluded && !(was_visible && in_frustum);
            }
            lod = draw && pc.lod != 0u && box_small_on_screen(centre, extent);
            // Segments of fiblets a cut may split go through raster_segment, which clips them.
            inside = draw && !lod && !pixel_test && box_inside_frustum(centre, extent);
            if (draw) {
                n_draw++;
                n_lod += lod ? 1u : 0u;
                n_segments += lod ? 1u : (max(b.count, 1u) - 1u) + (b.end_ ? 0u : 1u);
            }
            if (lod) {
                // As the mesh pipeline: to the next fiblet's first point, or at the fiber's
                // end to the second point.
                lod_a = b.p0;
                lod_b = !b.end_ ? pn : (b.count >= 2u ? b.p1 : b.p0);
            }
            if (b.end_) {
                nw0 = w0;
                nw1 = w1;
            }
        }
        if (pc.pass_ == 2u) {
            // Rewrite the subgroup's bits: visible = not occluded. Every word (LANES >= 32) or
            // bit range (LANES < 32, shared with other subgroups) belongs to this subgroup.
            uvec4 vis_now = subgroupBallot(valid && !occluded);
            uvec4 mine = subgroupBallot(valid);
            if (subgroupElect()) {
                if (LANES >= 32u) {
                    for (uint k = 0u; k < LANES / 32u; k++) {
                        if (mine[k] != 0u) visbits[(f0 >> 5) + k] = vis_now[k];
                    }
                } else {
                    uint shift = f0 & 31u;
                    atomicAnd(visbits[f0 >> 5], ~(mine.x << shift));
                    atomicOr(visbits[f0 >> 5], vis_now.x << shift);
                }
            }
        }
        // Each lane loads its own fiblet's step; each group of GROUP lanes takes the next
        // survivor, ROUND of them at a time.
        g_pixel_test = pixel_test;
        if (lod && PROFILE == 0u) raster_segment(clip_of(lod_a), clip_of(lod_b), f, 0u);
        bool decode = draw && !lod;
        float step = decode ? uintBitsToFloat(fibers[w3 * 4u + 2u]) : 0.0;
        uvec4 todo = subgroupBallot(decode);
        if (GROUP == 1u || sequential_is_cheaper(subgroupBallotBitCount(todo))) {
            n_lane_decoded += decode ? 1u : 0u;
            if (decode && PROFILE != 2u) {
                Block b = block_from_words(f, w0, w1, w2, w3, w4, P.mode);
                draw_fiblet_lane(f, b, step, anchor_of_words(nw0, nw1), inside);
            }
            todo = uvec4(0u);
        }
        uint my_group = lane / GROUP;
        while (subgroupBallotBitCount(todo) > 0u) {
            uint owner = NO_LANE;
            for (uint k = 0u; k < ROUND; k++) {
                uint next = lowest_lane(todo);
                if (next == NO_LANE) break;
                todo[next >> 5] &= ~(1u << (next & 31u));
                if (k == my_group) owner = next;
            }
            bool has_fiblet = owner != NO_LANE;
            uint src = has_fiblet ? owner : lane;
            uint g = f0 + src;
            Block b = block_from_words(g, subgroupShuffle(w0, src), subgroupShuffle(w1, src),
                                       subgroupShuffle(w2, src), subgroupShuffle(w3, src),
                                       subgroupShuffle(w4, src), P.mode);
            float step_g = subgroupShuffle(step, src);
            vec3 next_p0 = anchor_of_words(subgroupShuffle(nw0, src), subgroupShuffle(nw1, src));
            bool inside_g = subgroupShuffle(inside, src);
            g_pixel_test = subgroupShuffle(pixel_test, src);
            if (PROFILE != 2u) draw_fiblet_group(has_fiblet, g, b, step_g, next_p0, inside_g);
        }
    }
    uint t_tested = subgroupAdd(n_tested);
    uint t_frustum = subgroupAdd(n_frustum);
    uint t_removed = subgroupAdd(n_removed);
    uint t_occluded = subgroupAdd(n_occluded);
    uint t_draw = subgroupAdd(n_draw);
    uint t_lod = subgroupAdd(n_lod);
    uint t_lane = subgroupAdd(n_lane_decoded);
    // A subgroup's share stays far below 2^32 (it handles a few hundred fiblets at most), so
    // the 32-bit sum is exact and one 64-bit atomic per subgroup carries it.
    uint t_segments = subgroupAdd(n_segments);
    if (subgroupElect()) {
        if (t_tested > 0u) atomicAdd(counters[COUNTER_TESTED], t_tested);
        if (t_frustum > 0u) atomicAdd(counters[COUNTER_CULLED_FRUSTUM], t_frustum);
        if (t_removed > 0u) atomicAdd(counters[COUNTER_CULLED_CUT], t_removed);
        if (t_occluded > 0u) atomicAdd(counters[COUNTER_CULLED_OCCLUSION], t_occluded);
        if (t_draw > 0u) atomicAdd(counters[COUNTER_DECODED], t_draw);
        if (t_lod > 0u) atomicAdd(counters[COUNTER_CULLED_LOD], t_lod);
        if (t_lane > 0u) atomicAdd(counters[COUNTER_COMPUTE_LANE_DECODED], t_lane);
        if (t_segments > 0u) atomicAdd(segments64, uint64_t(t_segments));
    }
}
