// Reading blocks of the fiblet bitstream (docs/bitstream.md): anchors, metadata, codes.
// Blocks are reached through their device address (the includer enables GL_EXT_buffer_reference
// and GL_EXT_shader_explicit_arithmetic_types_int64), so the array may be any size.
#ifndef FIBLET_BLOCK_GLSL
#define FIBLET_BLOCK_GLSL

#define ANCHOR_SCALE (1.0 / 65535.0)

layout(buffer_reference, std430, buffer_reference_align = 4) readonly buffer Block { uint w[]; };

// Block f of the array.
Block block_at(uint f) {
    return Block(packUint2x32(frame.blocks_address) + uint64_t(f) * uint64_t(frame.block_words * 4u));
}

// Bytes of a block, little-endian within its words.
uint block_byte(Block base, uint i) {
    return (base.w[i >> 2] >> (8u * (i & 3u))) & 0xFFu;
}

// First anchor in box units (the f32 product q · (1/65535), as the CPU decoder computes it).
vec3 anchor0(Block base) {
    uint w0 = base.w[0];
    uint w1 = base.w[1];
    return vec3(float(w0 & 0xFFFFu), float(w0 >> 16), float(w1 & 0xFFFFu)) * ANCHOR_SCALE;
}

vec3 anchor1(Block base) {
    uint w1 = base.w[1];
    uint w2 = base.w[2];
    return vec3(float(w1 >> 16), float(w2 & 0xFFFFu), float(w2 >> 16)) * ANCHOR_SCALE;
}

vec3 box_to_mm(vec3 p) {
    precise vec3 mm = frame.box.xyz + frame.box.w * p;
    return mm;
}

#endif
