#version 450
// One invocation per old surfel: writes, for each surfel it becomes, the
// old index (source) and the kind (0 kept copy, 1 clone, 2 and 3 split
// children) at its slots offsets[i].. of the new arrays. The last
// invocation writes the new surfel count to new_count[0] (host-filled 0 first).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) readonly buffer Actions { uint actions[]; };
layout(set = 0, binding = 1) readonly buffer OutCounts { uint out_counts[]; };
layout(set = 0, binding = 2) readonly buffer Offsets { uint offsets[]; };
layout(set = 0, binding = 3) writeonly buffer Sources { uint sources[]; };
layout(set = 0, binding = 4) writeonly buffer Kinds { uint kinds[]; };
layout(set = 0, binding = 5) writeonly buffer NewCount { uint new_count[]; };
layout(push_constant) uniform Push { uint count; } pc;

void main() {
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (i >= pc.count) return;
    uint at = offsets[i];
    uint a = actions[i];
    if (i == pc.count - 1u) new_count[0] = at + out_counts[i];
    if ((a & 1u) != 0u) { sources[at] = i; kinds[at] = 0u; ++at; }
    if ((a & 2u) != 0u) { sources[at] = i; kinds[at] = 1u; ++at; }
    if ((a & 4u) != 0u) {
        sources[at] = i; kinds[at] = 2u;
        sources[at + 1u] = i; kinds[at + 1u] = 3u;
    }
}
