#version 450
// One invocation per depth-sorted position i: writes one (tile, surfel) pair
// per tile of the surfel's cover (from the preprocess) at offsets[i].., so a
// stable sort by tile keeps each tile's list front to back. Pairs past
// `capacity` are dropped; the last invocation writes counts[0] = pairs wanted
// and counts[1] = pairs written (the host fills both with 0 first and grows
// the buffers when counts[0] > capacity). Should a row evaluate differently
// from the preprocess's count (`precise` rules it out), the slots are kept
// to the count and unfilled ones get the sentinel tile, which sorts last.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "surfel.glsl"
layout(local_size_x_id = 0) in;

// N = surfels, indexed by depth-sorted position i unless said; capacity = the pair capacity.
layout(set = 0, binding = 0) readonly buffer SurfelIds { uint surfel_ids[]; };          // [N] surfel id
layout(set = 0, binding = 1) readonly buffer TouchedSorted { uint touched_sorted[]; };  // [N] its tiles
layout(set = 0, binding = 2) readonly buffer Offsets { uint offsets[]; };     // [N] scan of touched_sorted
layout(set = 0, binding = 3) readonly buffer Covers { TileCover covers[]; };  // [N] by surfel id
// [capacity] tile y * tiles_x + x of each pair (tiles_x * tiles_y: the sentinel), the tile sort's keys
layout(set = 0, binding = 4) writeonly buffer TileKeys { uint tile_keys[]; };
// [capacity] surfel id of each pair, the tile sort's values
layout(set = 0, binding = 5) writeonly buffer EntrySurfels { uint surfel_from_entry[]; };
layout(set = 0, binding = 6) buffer Counts { uint counts[]; };  // [3] COUNT_* (surfel.glsl); writes [0], [1]
WORK_COUNTERS(7)
layout(push_constant) uniform Push {
    uint count;
    uint capacity;  // pairs the key buffers hold
    uint tiles_x;
    uint tiles_y;
} pc;

void main() {
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (i >= pc.count) return;
    uint touched = touched_sorted[i];
    uint offset = offsets[i];
    if (i == pc.count - 1u) {
        counts[COUNT_PAIRS_WANTED] = offset + touched;
        counts[COUNT_PAIRS_WRITTEN] = min(offset + touched, pc.capacity);
    }
    if (touched == 0u) return;
    uint id = surfel_ids[i];
    TileCover cover = covers[id];
    uint at = offset, end = min(offset + touched, pc.capacity);
    for (uint y = cover.rect.y; y < cover.rect.w; ++y) {
        uvec2 row = cover_row(cover, y);
        for (uint x = row.x; x < row.y && at < end; ++x) {
            tile_keys[at] = y * pc.tiles_x + x;
            surfel_from_entry[at] = id;
            ++at;
        }
    }
    for (; at < end; ++at) {
        tile_keys[at] = pc.tiles_x * pc.tiles_y;
        surfel_from_entry[at] = id;
    }
    // Work (work.glsl): the footprint's span per tile row (~30); count,
    // offset, id and cover read (76 bytes), a key and an id per pair written.
    count_work(30u * (cover.rect.w - cover.rect.y), 76u + 8u * (max(end, offset) - offset));
}
