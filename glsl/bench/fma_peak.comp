#version 450
// One invocation runs `iterations` rounds of 16 independent vec4 FMAs (128
// floating-point operations per round) and writes one float so the work is
// kept: the device's arithmetic peak for `cargo bench --bench deform`.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) writeonly buffer Out { float result[]; };  // [invocations] one sum each
layout(push_constant) uniform Push { uint iterations; float seed; } pc;

void main() {
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    vec4 a[16];
    for (int k = 0; k < 16; ++k) a[k] = vec4(pc.seed * float(i + uint(k)));
    vec4 m = vec4(0.999), c = vec4(1e-3);
    for (uint it = 0u; it < pc.iterations; ++it) {
        a[0] = fma(a[0], m, c); a[1] = fma(a[1], m, c); a[2] = fma(a[2], m, c); a[3] = fma(a[3], m, c);
        a[4] = fma(a[4], m, c); a[5] = fma(a[5], m, c); a[6] = fma(a[6], m, c); a[7] = fma(a[7], m, c);
        a[8] = fma(a[8], m, c); a[9] = fma(a[9], m, c); a[10] = fma(a[10], m, c); a[11] = fma(a[11], m, c);
        a[12] = fma(a[12], m, c); a[13] = fma(a[13], m, c); a[14] = fma(a[14], m, c); a[15] = fma(a[15], m, c);
    }
    vec4 s = vec4(0.0);
    for (int k = 0; k < 16; ++k) s += a[k];
    result[i] = s.x + s.y + s.z + s.w;
}
