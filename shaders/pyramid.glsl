// What the two max depth pyramids share (depth_pyramid.comp.glsl for the mesh pipeline,
// compute_pyramid.comp.glsl for the compute rasterizer): the push constants of one level and
// the 2×2 reduction. Include it after declaring the `pyramid` buffer.

layout(push_constant) uniform Push {
    uint src_offset;
    uint src_width;
    uint src_height;
    uint dst_offset;
    uint dst_width;
    uint dst_height;
    uint from_base; // 1: level 0, from the depth (or visibility) buffer
    uint pad;
} pc;

// The farthest of the up to 2×2 texels of the source level that texel p of the next covers.
float max_of_children(uvec2 p) {
    float m = 0.0;
    for (uint dy = 0u; dy < 2u; dy++) {
        for (uint dx = 0u; dx < 2u; dx++) {
            uvec2 s = 2u * p + uvec2(dx, dy);
            if (s.x < pc.src_width && s.y < pc.src_height) {
                m = max(m, pyramid[pc.src_offset + s.y * pc.src_width + s.x]);
            }
        }
    }
    return m;
}
