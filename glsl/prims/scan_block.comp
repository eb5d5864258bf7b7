#version 450
// Exclusive scan of one block of WG_SIZE * ITEMS u32 per workgroup, plus the
// block's offset from the scanned level above (when use_offsets = 1).
// Invocation i owns elements [block_start + i*ITEMS, +ITEMS); it reads each
// element before writing it, so `data_out` may alias `data_in` (in-place scan).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "subgroup_scan.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint ITEMS = 4u;

// n = meta[level] (scan meta, scan_setup.comp) elements of this level.
layout(set = 0, binding = 0) readonly buffer Input { uint data_in[]; };     // [n]
layout(set = 0, binding = 1) writeonly buffer Output { uint data_out[]; };  // [n] exclusive prefix sums
// [blocks] the level above's scanned block sums, added when use_offsets = 1 (else any buffer)
layout(set = 0, binding = 2) readonly buffer Offsets { uint block_offsets[]; };
layout(set = 0, binding = 3) readonly buffer Meta { uint meta[]; };  // scan meta: n at [level]
WORK_COUNTERS(4)
layout(push_constant) uniform Push { uint level; uint use_offsets; } pc;

void main() {
    uint n = meta[pc.level];
    uint block_size = gl_WorkGroupSize.x * ITEMS;
    uint block = linear_workgroup();
    if (block >= ceil_div(n, block_size)) return;
    uint first = block * block_size + gl_LocalInvocationID.x * ITEMS;
    uint sum = 0u;
    for (uint i = 0u; i < ITEMS; ++i) {
        if (first + i < n) sum += data_in[first + i];
    }
    uint total;
    uint prefix = workgroup_exclusive_add(sum, total);
    if (pc.use_offsets != 0u) prefix += block_offsets[block];
    for (uint i = 0u; i < ITEMS; ++i) {
        if (first + i < n) {
            uint x = data_in[first + i];
            data_out[first + i] = prefix;
            prefix += x;
        }
    }
    // Work (work.glsl): integer only; the block's elements read twice
    // (cached: once counted) and written.
    count_group_work(min(block_size, n - block * block_size), 0u, 8u);
}
