#version 450
// One workgroup counts the digits of one block of WG_SIZE * ITEMS keys. Each
// invocation counts its own consecutive run (radix.glsl) and stores its
// counts for the scatter; the block's totals go digit-major into
// hist[digit * blocks + block], so that one exclusive scan of `hist` yields
// every (digit, block)'s first output position. No atomics.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint ITEMS = 4u;
#include "radix.glsl"  // after the workgroup size, which it reads

// [n] keys of this pass, read four at a time (buffers are padded to 16 bytes: gpu::Buffer)
layout(set = 0, binding = 0) readonly buffer Keys { uvec4 keys4[]; };
layout(set = 0, binding = 1) writeonly buffer Hist { uint hist[]; };   // [RADIX, blocks] digit-major counts
// [blocks, RADIX, WG] each invocation's digit counts (invocation_count_at)
layout(set = 0, binding = 2) writeonly buffer InvocationCounts { uint invocation_counts[]; };
layout(set = 0, binding = 3) readonly buffer Meta { uint meta[]; };    // dispatch args, n at META_COUNT
WORK_COUNTERS(4)
layout(push_constant) uniform Push { uint shift; uint digit_mask; } pc;

void main() {
    uint n = meta[META_COUNT];
    uint block_size = gl_WorkGroupSize.x * ITEMS;
    uint blocks = ceil_div(n, block_size);
    uint block = linear_workgroup();
    if (block >= blocks) return;
    uint own = gl_LocalInvocationID.x;
    for (uint d = 0u; d < RADIX; ++d) digit_counts[counter_at(d, own)] = 0u;
    uint first = block * block_size + own * ITEMS;
    uint last = min(first + ITEMS, n);
    for (uint i = first; i < last; i += 4u) {
        uvec4 digits = (keys4[i >> 2u] >> pc.shift) & pc.digit_mask;
        for (uint j = 0u; j < 4u && i + j < last; ++j) ++digit_counts[counter_at(digits[j], own)];
    }
    barrier();
    for (uint d = own; d < RADIX; d += gl_WorkGroupSize.x) {
        uint sum = 0u;
        for (uint i = 0u; i < gl_WorkGroupSize.x; ++i) {
            uint c = digit_counts[counter_at(d, i)];
            invocation_counts[invocation_count_at(block, d, i)] = c;
            sum += c;
        }
        hist[d * blocks + block] = sum;
    }
    // Work (work.glsl): integer only; the run's keys read, its counts and
    // the block's totals written.
    count_work(0u, 4u * (max(last, first) - first) + 4u * RADIX + 4u * RADIX / gl_WorkGroupSize.x);
}
