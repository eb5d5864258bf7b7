#version 450
// One invocation per pixel: writes, per channel c, the five planes SSIM
// filters (x, y, x², y², x·y) at stats[(5 c + k) · HW + pixel], x the
// render and y the target.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) readonly buffer Maps { float maps[]; };
layout(set = 0, binding = 1) readonly buffer Target { float target[]; };
layout(set = 0, binding = 2) writeonly buffer Stats { float stats[]; };
#include "loss_push.glsl"

void main() {
    uint p = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint n = pixel_count();
    if (p >= n) return;
    for (uint c = 0u; c < 3u; ++c) {
        float x = maps[c * n + p], y = target[c * n + p];
        uint base = 5u * c * n + p;
        stats[base] = x;
        stats[base + n] = y;
        stats[base + 2u * n] = x * x;
        stats[base + 3u * n] = y * y;
        stats[base + 4u * n] = x * y;
    }
}
