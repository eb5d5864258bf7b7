#version 450
// One workgroup sums one block of WG_SIZE * ITEMS consecutive u32 of level
// `level` into `block_sums[block]`; the next level scans those sums.
// Invocation i owns elements [block_start + i*ITEMS, +ITEMS).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "subgroup_scan.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint ITEMS = 4u;

// n = meta[level] (scan meta, scan_setup.comp) elements of this level.
layout(set = 0, binding = 0) readonly buffer Input { uint data_in[]; };     // [n]
layout(set = 0, binding = 1) writeonly buffer Sums { uint block_sums[]; };  // [blocks] each block's total
layout(set = 0, binding = 2) readonly buffer Meta { uint meta[]; };  // scan meta: n at [level]
WORK_COUNTERS(3)
layout(push_constant) uniform Push { uint level; } pc;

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
    workgroup_exclusive_add(sum, total);
    if (gl_LocalInvocationID.x == 0u) block_sums[block] = total;
    // Work (work.glsl): integer only; the block's elements read.
    count_group_work(min(block_size, n - block * block_size), 0u, 4u);
}
