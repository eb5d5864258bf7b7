#version 450
// One invocation per sorted (tile, surfel) pair: where the tile key changes,
// writes the start and end of each tile's run into ranges[2 tile ..]. Tiles
// without pairs keep the (0, 0) the host filled in.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;

// [pairs] tile index of each (tile, surfel) pair, sorted by tile; tiles_x * tiles_y is the sentinel
layout(set = 0, binding = 0) readonly buffer TileKeys { uint tile_keys[]; };
// [tiles + 1, 2] (start, end) of each tile's run of pairs; host-zeroed, set where a tile has pairs
layout(set = 0, binding = 1) writeonly buffer Ranges { uint ranges[]; };
// the dispatch-args record (common.glsl) of the pair count, counts[COUNT_PAIRS_WRITTEN]
layout(set = 0, binding = 2) readonly buffer Meta { uint meta[]; };
WORK_COUNTERS(3)

void main() {
    uint n = meta[ARGS_COUNT];
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (i >= n) return;
    uint tile = tile_keys[i];
    if (i == 0u || tile_keys[i - 1u] != tile) ranges[2u * tile] = i;
    if (i == n - 1u || tile_keys[i + 1u] != tile) ranges[2u * tile + 1u] = i + 1u;
    // Work (work.glsl): no float operations; three keys read (cached: one
    // counted) and a range end written at a boundary.
    count_work(0u, 8u);
}
