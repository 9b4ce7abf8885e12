// Cuts and per-fiber state, shared by the compute rasterizer, the mesh pipeline and the shading
// pass (crates/fiblet-gpu/src/interact.rs is the host mirror and the CPU twin of every test
// here). Everything is in the codec's box units, where the compute rasterizer decodes; the mesh
// pipeline converts its millimetres first.
//
// A cut is a region (half-space, slab, oriented box, or the inside of a closed surface mesh,
// held as a signed distance grid) and removes what lies inside it or what lies outside it. A
// point is drawn when no cut removes it. Culling removes a fiblet before decoding it only when
// its whole bounding box is removed by one cut (conservative: the box holds every point and the
// join); the pixel test then removes exactly the fragments whose 3-D point is removed.
//
// Include after GL_EXT_buffer_reference and GL_EXT_shader_explicit_arithmetic_types_int64,
// with INTERACT_BINDING defined: the binding of the parameter block. Functions read the block
// in place and name cuts by index (no copies of the 1.6 kB block or of a cut: the NVIDIA
// compiler fails on pipelines that pass them by value).
#ifndef FIBLET_INTERACT_GLSL
#define FIBLET_INTERACT_GLSL

#define CUT_HALFSPACE 0u
#define CUT_SLAB 1u
#define CUT_BOX 2u
#define CUT_MESH 3u
#define MAX_CUTS 8
// Bits of a fiber's state word; bits 8..31 hold its colour (R, G, B) for per-fiber colouring.
#define FIBER_HIDDEN 1u
#define FIBER_SELECTED 2u

struct Cut {
    vec4 a;      // half-space, slab: normal, offset; box: centre; mesh: grid origin, 1 / spacing
    vec4 b;      // slab: half width; box: row 0 of the box's frame over its half size; mesh: spacing
    vec4 c;      // box: row 1
    vec4 d;      // box: row 2
    uvec4 grid;  // mesh: nodes in x, y, z, first value in the distance array
    uint kind;
    uint remove_inside; // 1: removes what is inside; 0: removes what is outside
    uint plane_count;   // half-space, slab, box: the region as planes in clip space (1, 2, 6)
    uint pad0;
    vec4 planes[6];     // this frame's clip-space planes, inside: dot(plane, clip) >= 0
};

struct InteractParams {
    mat4 clip_to_box;       // inverse of the frame's box -> clip matrix (pixel tests)
    vec4 viewport;          // width, height
    uint cut_count;
    uint states_on;         // 1: the per-fiber hidden bits apply
    uvec2 states_address;   // device address of one uint per fiber
    uvec2 sdf_address;      // device address of the meshes' signed distances (box units)
    uvec2 pad_;
    Cut cuts[MAX_CUTS];
};

layout(std430, binding = INTERACT_BINDING) readonly buffer Interact { InteractParams IP; };

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer FiberStates { uint s[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer SdfValues { float v[]; };

float sdf_node(uint ci, uvec3 q) {
    SdfValues values = SdfValues(packUint2x32(IP.sdf_address));
    uvec4 g = IP.cuts[ci].grid;
    return values.v[g.w + (q.z * g.y + q.y) * g.x + q.x];
}

// Trilinear signed distance (negative inside); outside the grid (which holds the mesh with a
// margin of two nodes) a point is outside the mesh.
bool mesh_inside(uint ci, vec3 p) {
    uvec3 n = IP.cuts[ci].grid.xyz;
    vec3 g = (p - IP.cuts[ci].a.xyz) * IP.cuts[ci].a.w;
    vec3 top = vec3(n) - 1.0;
    if (any(lessThan(g, vec3(0.0))) || any(greaterThan(g, top))) return false;
    uvec3 q = min(uvec3(g), n - 2u);
    vec3 f = g - vec3(q);
    float v000 = sdf_node(ci, q);
    float v100 = sdf_node(ci, q + uvec3(1, 0, 0));
    float v010 = sdf_node(ci, q + uvec3(0, 1, 0));
    float v110 = sdf_node(ci, q + uvec3(1, 1, 0));
    float v001 = sdf_node(ci, q + uvec3(0, 0, 1));
    float v101 = sdf_node(ci, q + uvec3(1, 0, 1));
    float v011 = sdf_node(ci, q + uvec3(0, 1, 1));
    float v111 = sdf_node(ci, q + uvec3(1, 1, 1));
    float x00 = v000 + (v100 - v000) * f.x;
    float x10 = v010 + (v110 - v010) * f.x;
    float x01 = v001 + (v101 - v001) * f.x;
    float x11 = v011 + (v111 - v011) * f.x;
    float y0 = x00 + (x10 - x00) * f.y;
    float y1 = x01 + (x11 - x01) * f.y;
    return y0 + (y1 - y0) * f.z < 0.0;
}

bool cut_inside(uint ci, vec3 p) {
    uint kind = IP.cuts[ci].kind;
    vec4 a = IP.cuts[ci].a;
    if (kind == CUT_HALFSPACE) return dot(a.xyz, p) + a.w >= 0.0;
    if (kind == CUT_SLAB) return abs(dot(a.xyz, p) + a.w) <= IP.cuts[ci].b.x;
    if (kind == CUT_BOX) {
        vec3 q = p - a.xyz;
        return abs(dot(IP.cuts[ci].b.xyz, q)) <= 1.0 && abs(dot(IP.cuts[ci].c.xyz, q)) <= 1.0
            && abs(dot(IP.cuts[ci].d.xyz, q)) <= 1.0;
    }
    return mesh_inside(ci, p);
}

bool point_removed(vec3 p) {
    for (uint i = 0u; i < IP.cut_count; i++) {
        if (cut_inside(i, p) == (IP.cuts[i].remove_inside != 0u)) return true;
    }
    return false;
}

// Only the mesh cuts (the compute rasterizer clips segments against the others).
bool point_removed_by_mesh(vec3 p) {
    for (uint i = 0u; i < IP.cut_count; i++) {
        if (IP.cuts[i].kind != CUT_MESH) continue;
        if (mesh_inside(i, p) == (IP.cuts[i].remove_inside != 0u)) return true;
    }
    return false;
}

// The part [lo, hi] of the clip-space segment a + t (b - a), t in [0, 1], inside convex cut
// ci's region (Liang-Barsky against its planes); lo > hi when none.
void convex_interval(uint ci, vec4 a, vec4 b, out float lo, out float hi) {
    lo = 0.0;
    hi = 1.0;
    uint n = IP.cuts[ci].plane_count;
    for (uint j = 0u; j < n; j++) {
        vec4 plane = IP.cuts[ci].planes[j];
        float da = dot(plane, a);
        float db = dot(plane, b);
        if (da < 0.0 && db < 0.0) {
            lo = 1.0;
            hi = 0.0;
            return;
        }
        if (da < 0.0) {
            lo = max(lo, da / (da - db));
        } else if (db < 0.0) {
            hi = min(hi, da / (da - db));
        }
    }
}

// Where the box centre +- extent lies against cut ci's region: 1 wholly inside, -1 wholly
// outside, 0 unknown. Margins of 1e-5 box units (about 0.01 grid steps of the anchors) keep
// float rounding on the safe side.
int cut_box_class(uint ci, vec3 centre, vec3 extent) {
    const float M = 1e-5;
    uint kind = IP.cuts[ci].kind;
    vec4 a = IP.cuts[ci].a;
    if (kind == CUT_HALFSPACE) {
        float s = dot(a.xyz, centre) + a.w;
        float r = dot(abs(a.xyz), extent) + M;
        return s - r >= 0.0 ? 1 : (s + r < 0.0 ? -1 : 0);
    }
    if (kind == CUT_SLAB) {
        float s = abs(dot(a.xyz, centre) + a.w);
        float r = dot(abs(a.xyz), extent) + M;
        float h = IP.cuts[ci].b.x;
        return s + r <= h ? 1 : (s - r > h ? -1 : 0);
    }
    if (kind == CUT_BOX) {
        vec3 q = centre - a.xyz;
        vec3 r0 = IP.cuts[ci].b.xyz;
        vec3 r1 = IP.cuts[ci].c.xyz;
        vec3 r2 = IP.cuts[ci].d.xyz;
        vec3 s = abs(vec3(dot(r0, q), dot(r1, q), dot(r2, q)));
        vec3 r = vec3(dot(abs(r0), extent), dot(abs(r1), extent), dot(abs(r2), extent)) + M;
        if (all(lessThanEqual(s + r, vec3(1.0)))) return 1;
        if (any(greaterThan(s - r, vec3(1.0)))) return -1;
        return 0;
    }
    // Mesh: the distance is 1-Lipschitz and exact at the nodes, so the nearest node bounds it
    // over the whole box.
    vec3 g = clamp((centre - a.xyz) * a.w, vec3(0.0), vec3(IP.cuts[ci].grid.xyz) - 1.0);
    uvec3 q = uvec3(round(g));
    float v = sdf_node(ci, q);
    float reach = length(centre - (a.xyz + vec3(q) * IP.cuts[ci].b.x)) + length(extent) + M;
    return v + reach < 0.0 ? 1 : (v - reach > 0.0 ? -1 : 0);
}

// No cut removes any point of the box: its fragments need no pixel test.
bool box_kept(vec3 centre, vec3 extent) {
    for (uint i = 0u; i < IP.cut_count; i++) {
        int k = cut_box_class(i, centre, extent);
        if (k != (IP.cuts[i].remove_inside != 0u ? -1 : 1)) return false;
    }
    return true;
}

// The whole box is removed by one cut (so is every fiblet point inside it).
bool box_removed(vec3 centre, vec3 extent) {
    for (uint i = 0u; i < IP.cut_count; i++) {
        int k = cut_box_class(i, centre, extent);
        if (k == (IP.cuts[i].remove_inside != 0u ? 1 : -1)) return true;
    }
    return false;
}

uint fiber_state(uint fiber) {
    if (IP.states_on == 0u) return 0u;
    FiberStates states = FiberStates(packUint2x32(IP.states_address));
    return states.s[fiber];
}

// The box point under a pixel centre at window depth z.
vec3 pixel_point(vec2 pixel_centre, float z) {
    vec2 ndc = pixel_centre / IP.viewport.xy * 2.0 - 1.0;
    vec4 h = IP.clip_to_box * vec4(ndc, z, 1.0);
    return h.xyz / h.w;
}

#endif
