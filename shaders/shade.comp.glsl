#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_buffer_reference : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
// Deferred shading of the G-buffer into an RGBA8 image (METHOD §5): a base colour (solid,
// orientation of the segment, a colour per fiber id, or the fiber's own colour from its state
// word: end-to-end direction, a colour map of a property), then illuminated lines (a per-pixel
// normal from the tangent and the view direction, Phong with a headlight and one key light),
// screen-space ambient occlusion tuned for dense lines, depth cueing and the selection's
// highlight and halo. Every term is a fixed function of the G-buffer: the same G-buffer gives
// the same bytes. Host mirror: crates/fiblet-gpu/src/shade.rs.
#include "common.glsl"

layout(local_size_x = SCREEN_WORKGROUP, local_size_y = SCREEN_WORKGROUP) in;

layout(binding = 0, r32ui) uniform readonly uimage2D fiber_ids;
layout(binding = 1, r32ui) uniform readonly uimage2D tangents;
layout(binding = 2, rgba8) uniform writeonly image2D colour;
layout(std430, binding = 3) readonly buffer Depth { float depth[]; };
// One word per fiber (interact.glsl): bit 1 selected, bits 8..31 its colour.
layout(std430, binding = 4) readonly buffer States { uint states[]; };
// Index within its fiber of the pixel's segment's first point (per-point colour maps).
layout(binding = 6, r32ui) uniform readonly uimage2D point_ids;
// Fiber ids of a frame of the selection alone (highlight.w == 2: shown through occluders).
layout(binding = 7, r32ui) uniform readonly uimage2D selection_ids;
// Per-point values quantised to one byte (0: none), each fiber's first point, and the colour
// of each byte (interact.rs PointColours).
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer PointBytes { uint w[]; };
layout(buffer_reference, std430, buffer_reference_align = 8) readonly buffer FiberOffsets { uvec2 o[]; };
layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer ByteColours { uint c[]; };

#define COLOUR_SOLID 0u
#define COLOUR_ORIENTATION 1u
#define COLOUR_FIBER 2u
#define COLOUR_STATE 3u
#define COLOUR_POINT 4u
#define FIBER_SELECTED 2u

layout(std430, binding = 5) readonly buffer Params {
    mat4 clip_to_eye;   // inverse projection
    mat4 view;          // world -> eye (tangents are in world space)
    vec4 solid;
    vec4 background;
    vec4 highlight;     // rgb, w: 1 when selected fibers are highlighted
    vec4 key_light;     // eye-space direction towards the light, w: its strength
    vec4 viewport;      // width, height
    vec4 ao;            // radius (pixels), strength, floor, range (mm)
    vec4 cue;           // near, far (mm from the eye), strength
    uint colour_mode;
    uint lighting;
    uint ssao;
    uint depth_cue;
    uint fiber_count;
    uint points_on;           // 1: the three addresses below are valid
    uvec2 point_bytes;
    uvec2 fiber_offsets;
    uvec2 byte_colours;
} S;

vec3 rgb_of(uint c) {
    return vec3(float(c & 0xFFu), float((c >> 8) & 0xFFu), float((c >> 16) & 0xFFu)) / 255.0;
}

// A well-spread colour per fiber id (integer hash → hue).
vec3 fiber_colour(uint id) {
    uint h = id * 0x9E3779B9u;
    h ^= h >> 16;
    h *= 0x85EBCA6Bu;
    h ^= h >> 13;
    float hue = float(h & 0xFFFFu) / 65535.0;
    vec3 k = clamp(abs(fract(hue + vec3(0.0, 2.0 / 3.0, 1.0 / 3.0)) * 6.0 - 3.0) - 1.0, 0.0, 1.0);
    return mix(vec3(0.35), k, 0.8);
}

uint state_of(uint id) {
    return id - 1u < S.fiber_count ? states[id - 1u] : 0u;
}

vec3 eye_point(ivec2 p, float z) {
    vec2 ndc = (vec2(p) + 0.5) / S.viewport.xy * 2.0 - 1.0;
    vec4 h = S.clip_to_eye * vec4(ndc, z, 1.0);
    return h.xyz / h.w;
}

float eye_distance(ivec2 p) {
    return -eye_point(p, depth[p.y * int(S.viewport.x) + p.x]).z;
}

// LineAO-like occlusion (Eichelbaum et al. 2012): nearer fibers in rings around the pixel
// darken it by how much nearer they are, up to `range` mm; background and farther fibers do
// not. A floor keeps deep fibers visible (darkened, not erased).
float ambient_occlusion(ivec2 p, float d) {
    const uint SAMPLES = 16u;
    ivec2 size = ivec2(S.viewport.xy);
    float occluded = 0.0;
    for (uint k = 0u; k < SAMPLES; k++) {
        float r = S.ao.x * (float(k) + 1.0) / float(SAMPLES);
        float a = float(k) * 2.399963; // golden angle
        ivec2 q = p + ivec2(round(vec2(cos(a), sin(a)) * r));
        if (any(lessThan(q, ivec2(0))) || any(greaterThanEqual(q, size))) continue;
        if (imageLoad(fiber_ids, q).x == 0u) continue;
        float dq = eye_distance(q);
        float nearer = d - dq;
        if (nearer > 0.05 * S.ao.w) {
            occluded += 1.0 - smoothstep(0.0, S.ao.w, nearer - 0.05 * S.ao.w) * 0.5;
        }
    }
    return max(1.0 - S.ao.y * occluded / float(SAMPLES), S.ao.z);
}

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    ivec2 size = ivec2(S.viewport.xy);
    if (p.x >= size.x || p.y >= size.y) {
        return;
    }
    uint id = imageLoad(fiber_ids, p).x;
    float z = depth[p.y * size.x + p.x];
    vec3 c = S.background.rgb;
    bool selected = false;
    if (id != 0u) {
        uint st = state_of(id);
        selected = S.highlight.w != 0.0 && (st & FIBER_SELECTED) != 0u;
        vec3 t = unpack_direction(imageLoad(tangents, p).x);
        if (S.colour_mode == COLOUR_ORIENTATION) {
            c = abs(t);
        } else if (S.colour_mode == COLOUR_FIBER) {
            c = fiber_colour(id - 1u);
        } else if (S.colour_mode == COLOUR_POINT && S.points_on != 0u && id - 1u < S.fiber_count) {
            FiberOffsets offsets = FiberOffsets(packUint2x32(S.fiber_offsets));
            uint64_t g = packUint2x32(offsets.o[id - 1u]) + uint64_t(imageLoad(point_ids, p).x);
            PointBytes bytes = PointBytes(packUint2x32(S.point_bytes));
            uint code = (bytes.w[uint(g >> 2)] >> (8u * uint(g & 3ul))) & 0xFFu;
            c = rgb_of(ByteColours(packUint2x32(S.byte_colours)).c[code]);
        } else if (S.colour_mode == COLOUR_STATE) {
            c = vec3(float((st >> 8) & 0xFFu), float((st >> 16) & 0xFFu), float(st >> 24)) / 255.0;
        } else {
            c = S.solid.rgb;
        }
        vec3 pe = eye_point(p, z);
        float d = -pe.z;
        if (S.lighting != 0u) {
            vec3 v = normalize(-pe);
            vec3 te = normalize(mat3(S.view) * t);
            vec3 n = v - dot(v, te) * te;
            n = dot(n, n) > 1e-12 ? normalize(n) : v;
            vec3 l = normalize(S.key_light.xyz);
            float head = max(dot(n, v), 0.0);
            float key = max(dot(n, l), 0.0) * S.key_light.w;
            float spec_head = pow(head, 24.0);
            float spec_key = pow(max(dot(n, normalize(l + v)), 0.0), 24.0) * S.key_light.w;
            c = c * (0.18 + 0.55 * head + 0.45 * key) + vec3(0.22 * spec_head + 0.25 * spec_key);
        }
        if (S.ssao != 0u) {
            c *= ambient_occlusion(p, d);
        }
        if (S.depth_cue != 0u) {
            float f = clamp((d - S.cue.x) / max(S.cue.y - S.cue.x, 1e-6), 0.0, 1.0);
            c = mix(c, S.background.rgb, f * S.cue.z);
        }
        if (selected) {
            c = mix(c, S.highlight.rgb, 0.5) + 0.15;
        }
    }
    if (S.highlight.w == 2.0 && !selected) {
        // X-ray: a selected fiber hidden behind others shows through them, half blended.
        uint sid = imageLoad(selection_ids, p).x;
        if (sid != 0u && sid != id) {
            c = mix(c, S.highlight.rgb, 0.6);
            selected = true;
        }
    }
    if (S.highlight.w != 0.0 && !selected) {
        // Halo: a ring of two pixels around selected fibers, over whatever lies behind them.
        bool halo = false;
        for (int dy = -2; dy <= 2 && !halo; dy++) {
            for (int dx = -2; dx <= 2; dx++) {
                ivec2 q = p + ivec2(dx, dy);
                if (any(lessThan(q, ivec2(0))) || any(greaterThanEqual(q, size))) continue;
                uint qid = imageLoad(fiber_ids, q).x;
                if (qid != 0u && (state_of(qid) & FIBER_SELECTED) != 0u
                    && (id == 0u || depth[q.y * size.x + q.x] <= z)) {
                    halo = true;
                    break;
                }
            }
        }
        if (halo) c = S.highlight.rgb * 0.35;
    }
    imageStore(colour, p, vec4(clamp(c, 0.0, 1.0), 1.0));
}
