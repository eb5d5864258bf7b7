#version 450
// One invocation per (plane, pixel): one 11-tap pass of the SSIM Gaussian
// (sigma 1.5, normalised) along x or y with zero padding, from `src` to `dst`.
// Two passes make the 11x11 window; the filter is its own adjoint.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) readonly buffer Src { float src[]; };
layout(set = 0, binding = 1) writeonly buffer Dst { float dst[]; };
#include "loss_push.glsl"

const float TAPS[11] = float[11](
    1.028380084e-03, 7.598758135e-03, 3.600077213e-02, 1.093606895e-01, 2.130055377e-01, 2.660117249e-01, 2.130055377e-01, 1.093606895e-01, 3.600077213e-02, 7.598758135e-03, 1.028380084e-03);

void main() {
    uint e = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint n = pixel_count();
    if (e >= n * pc.planes) return;
    uint plane = e / n, p = e - plane * n;
    int x = int(p % pc.width), y = int(p / pc.width);
    float s = 0.0;
    for (int k = -5; k <= 5; ++k) {
        int sx = x + (pc.direction == 0u ? k : 0), sy = y + (pc.direction == 1u ? k : 0);
        if (sx < 0 || sy < 0 || sx >= int(pc.width) || sy >= int(pc.height)) continue;
        s += TAPS[k + 5] * src[plane * n + uint(sy) * pc.width + uint(sx)];
    }
    dst[e] = s;
}
