#version 450
// One invocation per element: where flags[i] != 0 it writes i to
// packed[positions[i]], positions being the exclusive scan of the flags.
// The last invocation writes the number of kept elements to out_count[0]
// (the host fills it with 0 first, for the empty case).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

// n = meta[ARGS_COUNT] elements.
layout(set = 0, binding = 0) readonly buffer Flags { uint flags[]; };                // [n] 0 or 1
layout(set = 0, binding = 1) readonly buffer Positions { uint positions[]; };        // [n] scan of flags
layout(set = 0, binding = 2) writeonly buffer Packed { uint index_from_packed[]; };  // [kept] indices
layout(set = 0, binding = 3) writeonly buffer OutCount { uint out_count[]; };        // [1] kept
layout(set = 0, binding = 4) readonly buffer Meta { uint meta[]; };  // dispatch-args record (common.glsl)

void main() {
    uint n = meta[ARGS_COUNT];
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (i >= n) return;
    bool keep = flags[i] != 0u;
    if (keep) index_from_packed[positions[i]] = i;
    if (i == n - 1u) out_count[0] = positions[i] + (keep ? 1u : 0u);
}
