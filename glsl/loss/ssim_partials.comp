#version 450
// One invocation per pixel: from the filtered statistics, the SSIM map and
// its partials per channel (dS/dμx, dS/dE[x²], dS/dE[xy], each times
// dL/dS = -λ / 3HW) into partials[(3 c + k) · HW + pixel], and the
// photometric loss (1 - λ)·|x - y| + λ·(1 - S), averaged, added to loss[0]
// (subgroup sums, one atomic per subgroup).
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_EXT_shader_atomic_float : require
#include "common.glsl"
#include "work.glsl"
#include "loss_layout.glsl"
layout(local_size_x_id = 0) in;

// n = H*W pixels, every image buffer planar.
layout(set = 0, binding = 0) readonly buffer Stats { float stats[]; };  // [3 * SSIM_STATS, H, W] window means
layout(set = 0, binding = 1) writeonly buffer Partials { float partials[]; };  // [3 * SSIM_PARTIALS, H, W]
layout(set = 0, binding = 2) buffer Loss { float loss[]; };  // [slot::COUNT], += loss[LOSS_PHOTOMETRIC]
WORK_COUNTERS(3)
#include "loss_push.glsl"

const float C1 = 0.0001;
const float C2 = 0.0009;

void main() {
    uint p = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint n = pixel_count();
    float mine = 0.0;
    if (p < n) {
        float count = 3.0 * float(n);
        float v = -pc.ssim_weight / count;
        for (uint c = 0u; c < 3u; ++c) {
            uint base = SSIM_STATS * c * n + p;  // plane SSIM_X; SSIM_Y is the next
            float mx = stats[base], my = stats[base + n];
            float sxx = stats[base + SSIM_XX * n] - mx * mx;
            float syy = stats[base + SSIM_YY * n] - my * my;
            float sxy = stats[base + SSIM_XY * n] - mx * my;
            float a1 = 2.0 * mx * my + C1, a2 = 2.0 * sxy + C2;
            float b1 = mx * mx + my * my + C1, b2 = sxx + syy + C2;
            float s = a1 * a2 / (b1 * b2);
            mine += pc.ssim_weight * (1.0 - s) / count;
            uint at = SSIM_PARTIALS * c * n + p;  // plane SSIM_D_MU_X; SSIM_D_XX is the next
            partials[at] = v * (2.0 * my * (a2 - a1) / (b1 * b2) - 2.0 * mx * s / b1 + 2.0 * mx * s / b2);
            partials[at + n] = v * (-s / b2);
            partials[at + SSIM_D_XY * n] = v * (2.0 * a1 / (b1 * b2));
        }
    }
    // Work (work.glsl): per channel the SSIM and its three partials (40);
    // 5 statistics read, 3 partials written.
    if (p < n) count_work(120u, 96u);
    float sum = subgroupAdd(mine);
    if (subgroupElect() && sum != 0.0) atomicAdd(loss[LOSS_PHOTOMETRIC], sum);
}
