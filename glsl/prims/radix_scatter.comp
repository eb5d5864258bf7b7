#version 450
// One workgroup moves one block of WG_SIZE * ITEMS key/value pairs to their
// sorted positions for one digit, stably. Per digit, the histogram pass's
// per-invocation counts become output positions in invocation order, from
// the (digit, block) offset of the scanned histogram; then each invocation
// walks its consecutive run (radix.glsl) in order, taking the next position
// of each element's digit. One barrier per block, no atomics.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "work.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint ITEMS = 4u;
#include "radix.glsl"  // after the workgroup size, which it reads

// [n] each read four at a time (buffers are padded to 16 bytes: gpu::Buffer)
layout(set = 0, binding = 0) readonly buffer KeysIn { uvec4 keys_in4[]; };
layout(set = 0, binding = 1) readonly buffer ValuesIn { uvec4 values_in4[]; };
layout(set = 0, binding = 2) writeonly buffer KeysOut { uint keys_out[]; };     // [n] ping-pong partner
layout(set = 0, binding = 3) writeonly buffer ValuesOut { uint values_out[]; }; // [n]
// [RADIX, blocks] digit-major scanned histogram: each (digit, block)'s first output slot
layout(set = 0, binding = 4) readonly buffer Offsets { uint digit_offsets[]; };
// [blocks, RADIX, WG] each invocation's digit counts (radix_histogram.comp)
layout(set = 0, binding = 5) readonly buffer InvocationCounts { uint invocation_counts[]; };
layout(set = 0, binding = 6) readonly buffer Meta { uint meta[]; };  // dispatch args, n at META_COUNT
WORK_COUNTERS(7)
layout(push_constant) uniform Push { uint shift; uint digit_mask; } pc;

void main() {
    uint n = meta[META_COUNT];
    uint block_size = gl_WorkGroupSize.x * ITEMS;
    uint blocks = ceil_div(n, block_size);
    uint block = linear_workgroup();
    if (block >= blocks) return;
    uint own = gl_LocalInvocationID.x;
    for (uint d = own; d < RADIX; d += gl_WorkGroupSize.x) {
        uint next = digit_offsets[d * blocks + block];
        for (uint i = 0u; i < gl_WorkGroupSize.x; ++i) {
            digit_counts[counter_at(d, i)] = next;
            next += invocation_counts[invocation_count_at(block, d, i)];
        }
    }
    barrier();
    uint first = block * block_size + own * ITEMS;
    uint last = min(first + ITEMS, n);
    for (uint i = first; i < last; i += 4u) {
        uvec4 key4 = keys_in4[i >> 2u];
        uvec4 value4 = values_in4[i >> 2u];
        for (uint j = 0u; j < 4u && i + j < last; ++j) {
            uint at = counter_at((key4[j] >> pc.shift) & pc.digit_mask, own);
            uint dst = digit_counts[at];
            digit_counts[at] = dst + 1u;
            keys_out[dst] = key4[j];
            values_out[dst] = value4[j];
        }
    }
    // Work (work.glsl): integer only; the run's pairs read and written, the
    // block's counts and offsets read.
    count_work(0u, 16u * (max(last, first) - first) + 4u * RADIX + 4u * RADIX / gl_WorkGroupSize.x);
}
