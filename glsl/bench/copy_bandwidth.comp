#version 450
// One invocation copies one vec4 (16 bytes read, 16 written): the device's
// streaming bandwidth that `st2dgs-vk profile` sets counted bytes against.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
layout(local_size_x_id = 0) in;

layout(set = 0, binding = 0) readonly buffer Src { vec4 src[]; };   // [n]
layout(set = 0, binding = 1) writeonly buffer Dst { vec4 dst[]; };  // [n]

void main() {
    uint i = linear_workgroup() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (i < uint(src.length())) dst[i] = src[i];
}
