#version 450
// One invocation per parameter float of one group (one dispatch per group;
// groups are disjoint, so dispatches need no barriers between them). Adam
// with bias correction folded into the push constants; floats
// [0, first_count) of every item (item = `per_item` consecutive floats, e.g.
// one surfel's SH) use lr_first, the rest lr_rest. With use_mask, items whose
// mask[item] is 0 are left untouched (moments too). Consumed gradients are
// zeroed.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;

// One group's flat arrays, count = pc.count floats (count / per_item items, e.g. surfels).
layout(set = 0, binding = 0) buffer Params { float params[]; };   // [count] updated in place
layout(set = 0, binding = 1) buffer Grads { float grads[]; };     // [count] read, then zeroed
layout(set = 0, binding = 2) buffer Moment1 { float m1[]; };      // [count] Adam first moment
layout(set = 0, binding = 3) buffer Moment2 { float m2[]; };      // [count] second moment
// [items] 0: skip the item; read only when use_mask = 1 (else a 1-element dummy)
layout(set = 0, binding = 4) readonly buffer Mask { uint mask[]; };
WORK_COUNTERS(5)
layout(push_constant) uniform Push {
    uint count;
    uint per_item;
    uint first_count;
    uint use_mask;
    float lr_first;
    float lr_rest;
    float beta1;
    float beta2;
    float epsilon;
    float bias1;  // 1 / (1 - beta1^t)
    float bias2;  // 1 / (1 - beta2^t)
} pc;

void main() {
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    // Work (work.glsl), masked floats counted too: the moments, the bias
    // corrections, sqrt and the step (15); parameter, gradient and both
    // moments read and written.
    uint first = i - gl_LocalInvocationID.x;
    count_group_work(min(gl_WorkGroupSize.x, pc.count - min(first, pc.count)), 15u, 32u);
    if (i >= pc.count) return;
    uint item = i / pc.per_item;
    if (pc.use_mask != 0u && mask[item] == 0u) return;
    float g = grads[i];
    float m = pc.beta1 * m1[i] + (1.0 - pc.beta1) * g;
    float v = pc.beta2 * m2[i] + (1.0 - pc.beta2) * g * g;
    m1[i] = m;
    m2[i] = v;
    float lr = (i - item * pc.per_item) < pc.first_count ? pc.lr_first : pc.lr_rest;
    params[i] -= lr * (m * pc.bias1) / (sqrt(v * pc.bias2) + pc.epsilon);
    grads[i] = 0.0;
}
