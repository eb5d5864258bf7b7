#version 450
// One invocation per pixel: dL/d(render colour) = the L1 term plus the
// filtered SSIM partials (blur(a) + 2x·blur(b) + y·blur(c)) into
// v_maps[0..3); also adds the L1 part of the loss to loss[0].
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_EXT_shader_atomic_float : require
#include "common.glsl"
#include "work.glsl"
#include "loss_layout.glsl"
layout(local_size_x_id = 0) in;

// n = H*W pixels, every image buffer planar.
layout(set = 0, binding = 0) readonly buffer Maps { float maps[]; };     // [14, H, W] raster planes, RGB read
layout(set = 0, binding = 1) readonly buffer Target { float target[]; }; // [4, H, W] RGB, mask; reads RGB
// [3 * SSIM_PARTIALS, H, W] the SSIM partials after the blur (SSIM_D_*)
layout(set = 0, binding = 2) readonly buffer Blurred { float blurred[]; };
// [10, H, W] dL/d(raster plane): overwrites planes 0..2 (RGB); geometry.comp writes the rest
layout(set = 0, binding = 3) writeonly buffer VMaps { float v_maps[]; };
layout(set = 0, binding = 4) buffer Loss { float loss[]; };  // [slot::COUNT], += loss[LOSS_PHOTOMETRIC]
WORK_COUNTERS(5)
#include "loss_push.glsl"

void main() {
    uint p = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint n = pixel_count();
    float mine = 0.0;
    if (p < n) {
        float count = 3.0 * float(n);
        float l1 = 1.0 - pc.ssim_weight;
        for (uint c = 0u; c < 3u; ++c) {
            float x = maps[c * n + p], y = target[c * n + p];
            uint at = SSIM_PARTIALS * c * n + p;  // plane SSIM_D_MU_X; SSIM_D_XX is the next
            mine += l1 * abs(x - y) / count;
            v_maps[c * n + p] = l1 * sign(x - y) / count + blurred[at] + 2.0 * x * blurred[at + n]
                              + y * blurred[at + SSIM_D_XY * n];
        }
    }
    // Work (work.glsl): per channel the L1 term and its gradient plus the
    // SSIM chain (14); the colour, target and 3 blurred partials read, the
    // cotangent written.
    if (p < n) count_work(42u, 72u);
    float sum = subgroupAdd(mine);
    if (subgroupElect() && sum != 0.0) atomicAdd(loss[LOSS_PHOTOMETRIC], sum);
}
