#version 450
// One invocation per pixel: writes, per channel c, the five planes SSIM
// filters (x, y, x², y², x·y) at stats[(5 c + k) · HW + pixel], x the
// render and y the target.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
#include "loss_layout.glsl"
layout(local_size_x_id = 0) in;

// n = H*W pixels, every buffer planar.
layout(set = 0, binding = 0) readonly buffer Maps { float maps[]; };     // [14, H, W] raster planes, RGB read
layout(set = 0, binding = 1) readonly buffer Target { float target[]; }; // [4, H, W] RGB, mask; reads RGB
layout(set = 0, binding = 2) writeonly buffer Stats { float stats[]; };  // [3 * SSIM_STATS, H, W] SSIM_*
WORK_COUNTERS(3)
#include "loss_push.glsl"

void main() {
    uint p = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint n = pixel_count();
    if (p >= n) return;
    // Work (work.glsl): per channel three products; colour and target read,
    // five statistics written.
    count_work(9u, 84u);
    for (uint c = 0u; c < 3u; ++c) {
        float x = maps[c * n + p], y = target[c * n + p];
        uint base = SSIM_STATS * c * n + p;  // plane SSIM_X; SSIM_Y is the next
        stats[base] = x;
        stats[base + n] = y;
        stats[base + SSIM_XX * n] = x * x;
        stats[base + SSIM_YY * n] = y * y;
        stats[base + SSIM_XY * n] = x * y;
    }
}
