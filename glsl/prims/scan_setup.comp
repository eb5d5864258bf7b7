#version 450
// One invocation. Reads the element count from the caller's buffer and writes,
// for every level of the multi-level scan, its element count and the indirect
// dispatch arguments of that level, so no count ever travels to the host.
// Layout of `meta` (mirrored by prims::scan): [0..8) counts per level,
// [8 + 4k .. 8 + 4k + 3) dispatch args of level k.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x = 1) in;

layout(set = 0, binding = 0) readonly buffer Count { uint count[]; };  // any u32 array, count at count_index
layout(set = 0, binding = 1) writeonly buffer Meta { uint meta[]; };    // [META_ARGS + 4 * 7], as above
layout(push_constant) uniform Push {
    uint count_index;  // where the element count sits in `count`
    uint max_count;    // the scan's capacity: larger counts are clamped
    uint levels;       // number of levels, at most 7
    uint block;        // elements per workgroup
} pc;

// Where level k's dispatch args start: META_ARGS + 4 k (prims::scan META_ARGS).
const uint META_ARGS = 8u;

void main() {
    uint n = min(count[pc.count_index], pc.max_count);
    for (uint k = 0u; k < pc.levels; ++k) {
        meta[k] = n;
        uint groups = ceil_div(n, pc.block);
        uvec3 grid = split_groups(groups);
        meta[META_ARGS + 4u * k] = grid.x;
        meta[META_ARGS + 4u * k + 1u] = grid.y;
        meta[META_ARGS + 4u * k + 2u] = grid.z;
        n = groups;
    }
}
