// Sizes and limits shared by the host (crates/fiblet-gpu/src/limits.rs reads this file at
// compile time) and every shader. Declared here once; one line per value, `#define NAME VALUE`.
#ifndef FIBLET_LIMITS_GLSL
#define FIBLET_LIMITS_GLSL

// Fiblets tested per task workgroup, one per thread (NVIDIA's preferred task size is 32).
#define TASK_WORKGROUP 32
// Threads of a mesh workgroup (one fiblet); also the widest prefix scan the decoder runs.
#define MESH_WORKGROUP 32
// Most points per fiblet the mesh shader decodes (N + 1 vertices must fit MESH_MAX_VERTICES).
#define MAX_POINTS_PER_FIBLET 60
// N points plus the next fiblet's first point; 64 keeps NVIDIA's preferred output size.
#define MESH_MAX_VERTICES 64
// N segments: N − 1 inside the fiblet plus the join to the next fiblet.
#define MESH_MAX_PRIMITIVES 64
// Rotations kept by the prefix scan: N − 2 codes padded to a multiple of the scan width.
#define PREFIX_MAX_SLOTS 96
// Fiblets per task draw call: keeps workgroup counts under every device's limit.
#define FIBLETS_PER_DRAW 1048576
// Workgroup of screen passes (shading, resolves): 8 × 8 pixels.
#define SCREEN_WORKGROUP 8
// Counters written by the task shaders: COUNTER_WORDS words, repeated COUNTER_COPIES times
// (workgroup w adds to copy w mod COUNTER_COPIES) so that the atomics do not all hit one address.
#define COUNTER_WORDS 10
#define COUNTER_COPIES 32
// Levels of the depth pyramid the task shader can address (a 32768-pixel-wide image).
#define PYRAMID_MAX_LEVELS 16

#endif
