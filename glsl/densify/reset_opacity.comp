#version 450
// One invocation per surfel: opacity logits above logit(max_opacity) are set
// to it (2DGS's opacity reset to min(o, 0.01)) and the opacity group's Adam
// moments are zeroed, as replacing the tensor does in 2DGS.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;

// N = surfels (pc.count); the opacity group's parameters and Adam moments, updated in place.
layout(set = 0, binding = 0) buffer OpacityLogits { float opacity_logits[]; };  // [N] clamped to max_logit
layout(set = 0, binding = 1) buffer Moment1 { float m1[]; };                    // [N] zeroed
layout(set = 0, binding = 2) buffer Moment2 { float m2[]; };                    // [N] zeroed
WORK_COUNTERS(3)
layout(push_constant) uniform Push { uint count; float max_logit; } pc;

void main() {
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    // Work (work.glsl): one min; the logit read and written, both moments written.
    uint first = i - gl_LocalInvocationID.x;
    count_group_work(min(gl_WorkGroupSize.x, pc.count - min(first, pc.count)), 1u, 16u);
    if (i >= pc.count) return;
    opacity_logits[i] = min(opacity_logits[i], pc.max_logit);
    m1[i] = 0.0;
    m2[i] = 0.0;
}
