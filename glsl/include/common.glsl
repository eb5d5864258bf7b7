// Shared helpers for every kernel.
#ifndef COMMON_GLSL
#define COMMON_GLSL

uint ceil_div(uint a, uint b) { return (a + b - 1u) / b; }

// Workgroup index of a 1D problem dispatched as a 2D grid (the host splits
// group counts over x and y to stay under maxComputeWorkGroupCount).
uint linear_workgroup() {
    return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
}

// x/y split of a group count, mirrored by gpu::dispatch::split_groups on the host.
uvec3 split_groups(uint groups) {
    uint y = ceil_div(groups, 65535u);
    if (groups == 0u) y = 1u;
    return uvec3(groups == 0u ? 0u : ceil_div(groups, y), y, 1u);
}

// The record prims/dispatch_args.comp writes at `at` (5 u32; host:
// prims::GridFromCount::meta, at 0): an indirect dispatch's arguments, then
// what the dispatched kernels read back as their element count.
const uint ARGS_GRID = 0u;     // [0..3) workgroups x, y, z (split_groups)
const uint ARGS_DERIVED = 3u;  // groups * multiplier (the radix sort's histogram length)
const uint ARGS_COUNT = 4u;    // the element count, clamped to the capacity

#endif
