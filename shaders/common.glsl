// Data layouts and helpers shared by the passes. Rust mirrors: crates/fiblet-gpu/src/layout.rs
// (`FrameParams`, counter indices), with size and offset asserts there.
#ifndef FIBLET_COMMON_GLSL
#define FIBLET_COMMON_GLSL

#include "limits.glsl"

// Bits of FrameParams.flags.
#define FLAG_FRUSTUM_CULL 1u
#define FLAG_CAPTURE 2u
#define FLAG_LOD 4u
// Payload entries: fiblet index, top bit set when the fiblet is drawn as one far-LOD segment.
#define PAYLOAD_LOD 0x80000000u
// A fiblet whose bounding sphere projects under this many pixels is drawn as one segment.
#define LOD_PIXELS 4.0

// Indices into the counters buffer.
#define COUNTER_TESTED 0
#define COUNTER_CULLED_FRUSTUM 1
#define COUNTER_CULLED_OCCLUSION 2
#define COUNTER_CULLED_LOD 3
#define COUNTER_DECODED 4
#define COUNTER_SEGMENTS 5
// Fiblets removed before decode by a cut or a per-fiber criterion (interact.glsl).
#define COUNTER_CULLED_CUT 8

// One per frame, std430, 224 bytes.
struct FrameParams {
    mat4 view_proj;      // RAS+ mm → Vulkan clip
    mat4 view;           // RAS+ mm → eye (looking down −z)
    vec4 box;            // xyz: origin (mm) of the codec's unit box, w: mm per box unit
    vec4 viewport;       // width, height, 1/width, 1/height
    vec4 cull;           // 1/sin(hfov_x), 1/sin(hfov_y), z_near, z_far (eye-space distances)
    uint fiblet_count;
    uint points_per_fiblet;
    uint flags;
    uint prefix_width;   // lanes of the parallel prefix (0: gl_SubgroupSize)
    uint fiber_count;
    uint block_words;
    float sphere_radius_mm; // N·δ_max (plus margins): every fiblet lies in this sphere
    float max_step_mm;      // largest fiber step δ (two-pass culling boxes)
    // Device addresses (buffer_reference) of the block array and of the float32 points: those
    // exceed the 4 GiB a storage-buffer descriptor may span on some GPUs, and 2³¹ words.
    uvec2 blocks_address;
    uvec2 points_address;
};

// Octahedral unit vector → two snorm16, packed in one uint (tangent G-buffer channel).
uint pack_direction(vec3 d) {
    d /= (abs(d.x) + abs(d.y) + abs(d.z));
    vec2 e = d.z >= 0.0 ? d.xy : (1.0 - abs(d.yx)) * vec2(d.x >= 0.0 ? 1.0 : -1.0, d.y >= 0.0 ? 1.0 : -1.0);
    return packSnorm2x16(e);
}

vec3 unpack_direction(uint p) {
    vec2 e = unpackSnorm2x16(p);
    vec3 d = vec3(e, 1.0 - abs(e.x) - abs(e.y));
    if (d.z < 0.0) {
        d.xy = (1.0 - abs(d.yx)) * vec2(d.x >= 0.0 ? 1.0 : -1.0, d.y >= 0.0 ? 1.0 : -1.0);
    }
    return normalize(d);
}

// The axis-aligned box (centre c, half extents e) of a fiblet and its join, for culling; one
// unit throughout (box units in the compute backend, mm in the task shader). Every point x of
// the path from P0 to the next fiblet's first point Pn satisfies |x - P0| + |x - Pn| <= L (the
// path's length), so the fiblet lies in the spheroid with foci P0, Pn and major axis L, whose
// box is much smaller than the sphere of radius N*delta around P0 when the fiber is smooth.
// L = (count + 1) * delta_max plus four grid steps: delta per step, one more for the first
// segment's anchor rounding and the join's encoder error. The last fiblet of a fiber (`last`)
// lies within count * delta_max of P0. `cushion` absorbs the arithmetic's rounding.
void spheroid_box(vec3 p0, vec3 pn, bool last, uint count, float max_step, float grid_step,
                  float cushion, out vec3 c, out vec3 e) {
    float grid = 4.0 * grid_step;
    if (last) {
        c = p0;
        e = vec3(float(count) * max_step + grid);
        return;
    }
    float len = (float(count) + 1.0) * max_step + grid;
    vec3 chord = pn - p0;
    float cl = length(chord);
    float a = 0.5 * max(len, cl);
    float foc = 0.5 * cl;
    float bm = sqrt(max(a * a - foc * foc, 0.0));
    vec3 u = cl > 0.0 ? chord / cl : vec3(1.0, 0.0, 0.0);
    c = 0.5 * (p0 + pn);
    // Support of the spheroid along each axis.
    e = sqrt(a * a * u * u + bm * bm * (vec3(1.0) - u * u)) * 1.0001 + vec3(cushion);
}

#endif
