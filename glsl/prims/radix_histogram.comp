#version 450
// One workgroup counts the digits of one block of WG_SIZE * ITEMS keys and
// writes them digit-major: hist[digit * blocks + block], so that one exclusive
// scan of `hist` yields every (digit, block)'s first output position.
// Reads keys with a stride of WG_SIZE (coalesced); shared-memory atomics.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "radix.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint ITEMS = 4u;

layout(set = 0, binding = 0) readonly buffer Keys { uint keys[]; };    // [n] keys of this pass
layout(set = 0, binding = 1) writeonly buffer Hist { uint hist[]; };   // [RADIX, blocks] digit-major counts
layout(set = 0, binding = 2) readonly buffer Meta { uint meta[]; };    // dispatch args, n at META_COUNT
layout(push_constant) uniform Push { uint shift; uint digit_mask; } pc;

shared uint digit_counts[RADIX];

void main() {
    uint n = meta[META_COUNT];
    uint block_size = gl_WorkGroupSize.x * ITEMS;
    uint blocks = ceil_div(n, block_size);
    uint block = linear_workgroup();
    if (block >= blocks) return;
    if (gl_LocalInvocationID.x < RADIX) digit_counts[gl_LocalInvocationID.x] = 0u;
    barrier();
    uint first = block * block_size + gl_LocalInvocationID.x;
    for (uint i = 0u; i < ITEMS; ++i) {
        uint idx = first + i * gl_WorkGroupSize.x;
        if (idx < n) atomicAdd(digit_counts[(keys[idx] >> pc.shift) & pc.digit_mask], 1u);
    }
    barrier();
    if (gl_LocalInvocationID.x < RADIX) {
        hist[gl_LocalInvocationID.x * blocks + block] = digit_counts[gl_LocalInvocationID.x];
    }
}
