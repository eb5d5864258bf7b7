#version 450
// One invocation. Turns an element count produced on the GPU into indirect
// dispatch arguments for a kernel that handles `per_group` elements per
// workgroup. Writes out[at..at+3) = grid, out[at+3] = groups * multiplier
// (a derived count, e.g. histogram length), out[at+4] = the element count.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x = 1) in;

layout(set = 0, binding = 0) readonly buffer Count { uint count[]; };  // any u32 array, count at count_index
layout(set = 0, binding = 1) writeonly buffer Out { uint args[]; };    // [at, at + 5): ARGS_* (common.glsl)
layout(push_constant) uniform Push {
    uint count_index;
    uint max_count;  // the consumer's capacity: larger counts are clamped
    uint per_group;
    uint multiplier;
    uint at;
} pc;

void main() {
    uint n = min(count[pc.count_index], pc.max_count);
    uint groups = ceil_div(n, pc.per_group);
    uvec3 grid = split_groups(groups);
    args[pc.at] = grid.x;
    args[pc.at + 1u] = grid.y;
    args[pc.at + 2u] = grid.z;
    args[pc.at + ARGS_DERIVED] = groups * pc.multiplier;
    args[pc.at + ARGS_COUNT] = n;
}
