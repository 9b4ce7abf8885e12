#version 460
#extension GL_GOOGLE_include_directive : require
// FXAA (Lottes, "FXAA 3.11", the console variant): luma edges of the shaded image found from the
// four diagonal neighbours, then a blend of two or four bilinear taps along the edge. Reads one
// RGBA8 image, writes another; host: crates/fiblet-gpu/src/shade.rs.
#include "limits.glsl"

layout(local_size_x = SCREEN_WORKGROUP, local_size_y = SCREEN_WORKGROUP) in;

layout(binding = 0, rgba8) uniform readonly image2D src;
layout(binding = 1, rgba8) uniform writeonly image2D dst;

layout(push_constant) uniform Push {
    uint width;
    uint height;
} pc;

vec3 texel(ivec2 q) {
    return imageLoad(src, clamp(q, ivec2(0), ivec2(pc.width, pc.height) - 1)).rgb;
}

// Bilinear read at a position in pixels (texel centres at +0.5).
vec3 sample_at(vec2 pos) {
    vec2 f = pos - 0.5;
    ivec2 i = ivec2(floor(f));
    vec2 t = f - vec2(i);
    vec3 a = mix(texel(i), texel(i + ivec2(1, 0)), t.x);
    vec3 b = mix(texel(i + ivec2(0, 1)), texel(i + ivec2(1, 1)), t.x);
    return mix(a, b, t.y);
}

float luma(vec3 c) {
    return dot(c, vec3(0.299, 0.587, 0.114));
}

void main() {
    ivec2 p = ivec2(gl_GlobalInvocationID.xy);
    if (p.x >= int(pc.width) || p.y >= int(pc.height)) return;
    const float REDUCE_MUL = 1.0 / 8.0;
    const float REDUCE_MIN = 1.0 / 128.0;
    const float SPAN_MAX = 8.0;
    vec3 m = texel(p);
    float lm = luma(m);
    float nw = luma(texel(p + ivec2(-1, -1)));
    float ne = luma(texel(p + ivec2(1, -1)));
    float sw = luma(texel(p + ivec2(-1, 1)));
    float se = luma(texel(p + ivec2(1, 1)));
    float lo = min(lm, min(min(nw, ne), min(sw, se)));
    float hi = max(lm, max(max(nw, ne), max(sw, se)));
    vec2 dir = vec2(-((nw + ne) - (sw + se)), (nw + sw) - (ne + se));
    float reduce = max((nw + ne + sw + se) * 0.25 * REDUCE_MUL, REDUCE_MIN);
    float rcp_min = 1.0 / (min(abs(dir.x), abs(dir.y)) + reduce);
    dir = clamp(dir * rcp_min, vec2(-SPAN_MAX), vec2(SPAN_MAX));
    vec2 centre = vec2(p) + 0.5;
    vec3 a = 0.5 * (sample_at(centre + dir * (1.0 / 3.0 - 0.5))
                    + sample_at(centre + dir * (2.0 / 3.0 - 0.5)));
    vec3 b = a * 0.5 + 0.25 * (sample_at(centre + dir * -0.5) + sample_at(centre + dir * 0.5));
    float lb = luma(b);
    vec3 c = (lb < lo || lb > hi) ? a : b;
    imageStore(dst, p, vec4(c, 1.0));
}
