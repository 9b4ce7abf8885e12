// Reading blocks of the fiblet bitstream (docs/bitstream.md): anchors, metadata, codes.
#ifndef FIBLET_BLOCK_GLSL
#define FIBLET_BLOCK_GLSL

#define ANCHOR_SCALE (1.0 / 65535.0)

// Bytes of a block, little-endian within its words.
uint block_byte(uint base, uint i) {
    return (blocks[base + (i >> 2)] >> (8u * (i & 3u))) & 0xFFu;
}

// First anchor in box units (the f32 product q · (1/65535), as the CPU decoder computes it).
vec3 anchor0(uint base) {
    uint w0 = blocks[base];
    uint w1 = blocks[base + 1u];
    return vec3(float(w0 & 0xFFFFu), float(w0 >> 16), float(w1 & 0xFFFFu)) * ANCHOR_SCALE;
}

vec3 anchor1(uint base) {
    uint w1 = blocks[base + 1u];
    uint w2 = blocks[base + 2u];
    return vec3(float(w1 >> 16), float(w2 & 0xFFFFu), float(w2 >> 16)) * ANCHOR_SCALE;
}

vec3 box_to_mm(vec3 p) {
    precise vec3 mm = frame.box.xyz + frame.box.w * p;
    return mm;
}

#endif
