#version 450
// One 11-tap pass of the SSIM Gaussian (sigma 1.5, normalised) along x or y
// with zero padding, from `src` to `dst` (planes of width x height floats).
// Two passes make the 11x11 window; the filter is its own adjoint.
//
// One invocation per (plane, strip of STRIP pixels along the pass): it loads
// the STRIP + 10 inputs its outputs share once into registers (the loops
// unroll, so the window has constant indices), so each output costs about
// 1.6 loads instead of 11. llvmpipe runs every storage load as a loop over
// the lanes, so the load count is the pass's cost there. Along y,
// neighbouring invocations take neighbouring columns (coalesced); along x,
// neighbouring strips of a row.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) readonly buffer Src { float src[]; };    // [planes, H, W] planar
layout(set = 0, binding = 1) writeonly buffer Dst { float dst[]; };   // [planes, H, W] planar, overwritten
WORK_COUNTERS(2)
#include "loss_push.glsl"

const float TAPS[11] = float[11](
    1.028380084e-03, 7.598758135e-03, 3.600077213e-02, 1.093606895e-01, 2.130055377e-01, 2.660117249e-01, 2.130055377e-01, 1.093606895e-01, 3.600077213e-02, 7.598758135e-03, 1.028380084e-03);
// Mirrored by loss::BLUR_STRIP.
const uint STRIP = 16u;

void main() {
    uint e = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    bool along_x = pc.direction == 0u;
    uint len = along_x ? pc.width : pc.height;     // pixels along the pass
    uint lines = along_x ? pc.height : pc.width;   // rows (x pass) or columns (y pass)
    uint strips = (len + STRIP - 1u) / STRIP;
    uint per_plane = strips * lines;
    if (e >= per_plane * pc.planes) return;
    uint plane = e / per_plane, r = e - plane * per_plane;
    uint line = along_x ? r / strips : r % lines;
    uint strip = along_x ? r % strips : r / lines;
    uint stride = along_x ? 1u : pc.width;
    uint base = plane * pixel_count() + (along_x ? line * pc.width : line);
    int first = int(strip * STRIP);

    float window[STRIP + 10u];
    [[unroll]] for (uint k = 0u; k < STRIP + 10u; ++k) {
        int at = first + int(k) - 5;
        window[k] = 0.0;
        if (at >= 0 && at < int(len)) window[k] = src[base + uint(at) * stride];
    }
    [[unroll]] for (uint i = 0u; i < STRIP; ++i) {
        if (first + int(i) < int(len)) {
            float s = 0.0;
            [[unroll]] for (uint k = 0u; k < 11u; ++k) s += TAPS[k] * window[i + k];
            dst[base + uint(first + int(i)) * stride] = s;
        }
    }
    // Work (work.glsl), edges counted as inner strips: 11 multiply-adds per
    // output; the strip and its 10-pixel apron read, the strip written.
    count_work(22u * STRIP, 4u * (2u * STRIP + 10u));
}
