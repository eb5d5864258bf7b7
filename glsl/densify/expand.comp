#version 450
// One invocation per old surfel: writes, for each surfel it becomes, the
// old index (source) and the kind (0 kept copy, 1 clone, 2 and 3 split
// children) at its slots offsets[i].. of the new arrays. The last
// invocation writes the new surfel count to new_count[0] (host-filled 0 first).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "densify.glsl"
layout(local_size_x_id = 0) in;

// N = old surfels (pc.count), M = new ones (the host allocates 2 N slots).
layout(set = 0, binding = 0) readonly buffer Actions { uint actions[]; };       // [N] ACTION_* bits
layout(set = 0, binding = 1) readonly buffer OutCounts { uint out_counts[]; };  // [N] surfels each becomes
layout(set = 0, binding = 2) readonly buffer Offsets { uint offsets[]; };       // [N] scan of out_counts
layout(set = 0, binding = 3) writeonly buffer Sources { uint sources[]; };      // [M] old index per new slot
layout(set = 0, binding = 4) writeonly buffer Kinds { uint kinds[]; };          // [M] KIND_*
layout(set = 0, binding = 5) writeonly buffer NewCount { uint new_count[]; };   // [1] M
WORK_COUNTERS(6)
layout(push_constant) uniform Push { uint count; } pc;

void main() {
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    // Work (work.glsl): integer only; offset and action read, about one
    // (source, kind) written.
    uint first = i - gl_LocalInvocationID.x;
    count_group_work(min(gl_WorkGroupSize.x, pc.count - min(first, pc.count)), 0u, 16u);
    if (i >= pc.count) return;
    uint at = offsets[i];
    uint a = actions[i];
    if (i == pc.count - 1u) new_count[0] = at + out_counts[i];
    if ((a & ACTION_KEEP) != 0u) { sources[at] = i; kinds[at] = KIND_KEPT; ++at; }
    if ((a & ACTION_CLONE) != 0u) { sources[at] = i; kinds[at] = KIND_CLONE; ++at; }
    if ((a & ACTION_SPLIT) != 0u) {
        sources[at] = i; kinds[at] = KIND_SPLIT_0;
        sources[at + 1u] = i; kinds[at + 1u] = KIND_SPLIT_1;
    }
}
