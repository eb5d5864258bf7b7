#version 450
// One invocation per depth-sorted position i: touched_sorted[i] =
// tiles_touched[surfel_ids[i]], the input of the scan that places each
// surfel's tile keys.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

// N = surfels.
layout(set = 0, binding = 0) readonly buffer SurfelIds { uint surfel_ids[]; };          // [N] id by depth
layout(set = 0, binding = 1) readonly buffer TilesTouched { uint tiles_touched[]; };    // [N] by surfel id
layout(set = 0, binding = 2) writeonly buffer TouchedSorted { uint touched_sorted[]; }; // [N] by depth
layout(push_constant) uniform Push { uint count; } pc;

void main() {
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (i >= pc.count) return;
    touched_sorted[i] = tiles_touched[surfel_ids[i]];
}
