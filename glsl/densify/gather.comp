#version 450
// One invocation per float of the new array: new[j·per + k] =
// old[sources[j]·per + k], or 0 for surfels that did not exist before
// (kinds[j] != 0) when zero_new is set (optimiser moments of new surfels).
// The new count is new_count[0]; the host, which read it back, dispatches
// one invocation per new float.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "densify.glsl"
layout(local_size_x_id = 0) in;

// N = old surfels, M = new_count[0]; per = floats per surfel of the array (3, 4, 2, 1, color stride).
layout(set = 0, binding = 0) readonly buffer Old { float old_values[]; };   // [N, per]
layout(set = 0, binding = 1) writeonly buffer New { float new_values[]; };  // [M, per]
layout(set = 0, binding = 2) readonly buffer Sources { uint sources[]; };   // [M] old index (expand.comp)
layout(set = 0, binding = 3) readonly buffer Kinds { uint kinds[]; };       // [M] KIND_*
layout(set = 0, binding = 4) readonly buffer NewCount { uint new_count[]; };  // [1] M
WORK_COUNTERS(5)
layout(push_constant) uniform Push { uint per; uint zero_new; } pc;

void main() {
    uint e = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint j = e / pc.per;
    if (j >= new_count[0]) return;
    bool fresh = kinds[j] != KIND_KEPT && pc.zero_new != 0u;
    new_values[e] = fresh ? 0.0 : old_values[sources[j] * pc.per + (e - j * pc.per)];
    // Work (work.glsl): integer only; kind, source and value read, value written.
    count_work(0u, 16u);
}
