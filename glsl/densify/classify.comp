#version 450
// One invocation per surfel: decides what densification makes of it (2DGS,
// docs/method.md §2) and writes how many surfels it becomes (out_counts, the scan's
// input) and how (actions: 1 = keep a copy, 2 = add a clone, 4 = replace it
// by two split children). Opacity below min_opacity prunes everything it
// would become; a kept copy is also pruned when too large in the world or
// (max_screen > 0) on screen; new surfels (clone, split children) are
// pruned when too large in the world (they have no screen radius yet).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "densify.glsl"
layout(local_size_x_id = 0) in;

// N = surfels (pc.count).
layout(set = 0, binding = 0) readonly buffer LogScales { vec2 log_scales[]; };          // [N] world units
layout(set = 0, binding = 1) readonly buffer OpacityLogits { float opacity_logits[]; };  // [N]
layout(set = 0, binding = 2) readonly buffer Stats { float stats[]; };  // [N, STATS_FLOATS] (STATS_*)
layout(set = 0, binding = 3) writeonly buffer OutCounts { uint out_counts[]; };  // [N] 0..2, the scan's input
layout(set = 0, binding = 4) writeonly buffer Actions { uint actions[]; };       // [N] ACTION_* bits
WORK_COUNTERS(5)
layout(push_constant) uniform Push {
    uint count;
    float grad_threshold;
    float clone_max_scale;  // clone when the larger scale is at most this, else split
    float max_world_scale;  // prune when the larger scale exceeds this
    float max_screen;       // prune kept copies with a screen radius above this (0: off)
    float min_opacity;
    float split_shrink;     // children's scale = scale / split_shrink
} pc;

void main() {
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    // Work (work.glsl): the mean gradient, scales, sigmoid and tests (~20);
    // statistics, scales and logit read (20 bytes), action and count written.
    uint first = i - gl_LocalInvocationID.x;
    count_group_work(min(gl_WorkGroupSize.x, pc.count - min(first, pc.count)), 20u, 28u);
    if (i >= pc.count) return;
    float seen = stats[STATS_FLOATS * i + STATS_SEEN];
    float grad = seen > 0.0 ? stats[STATS_FLOATS * i] / seen : 0.0;  // STATS_GRAD (offset 0)
    bool candidate = grad >= pc.grad_threshold;
    vec2 s = exp(log_scales[i]);
    float largest = max(s.x, s.y);
    bool clone = candidate && largest <= pc.clone_max_scale;
    bool split = candidate && !clone;
    float opacity = 1.0 / (1.0 + exp(-opacity_logits[i]));
    bool too_big = largest > pc.max_world_scale;
    bool screen_big = pc.max_screen > 0.0 && stats[STATS_FLOATS * i + STATS_MAX_RADIUS] > pc.max_screen;
    uint a = 0u;
    if (opacity >= pc.min_opacity) {
        if (split) {
            if (!(largest / pc.split_shrink > pc.max_world_scale)) a = ACTION_SPLIT;
        } else {
            if (!too_big && !screen_big) a |= ACTION_KEEP;
            if (clone && !too_big) a |= ACTION_CLONE;
        }
    }
    actions[i] = a;
    // One per kept copy and clone, two for a split (the bits of ACTION_*).
    out_counts[i] = (a & 1u) + ((a >> 1u) & 1u) + 2u * ((a >> 2u) & 1u);
}
