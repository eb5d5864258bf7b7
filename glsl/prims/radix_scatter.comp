#version 450
// One workgroup moves one block of WG_SIZE * ITEMS key/value pairs to their
// sorted positions for one 4-bit digit, stably. Invocation i owns the ITEMS
// consecutive elements [block_start + i*ITEMS, +ITEMS), so index order is
// (invocation, item) order. Per-invocation digit counts are packed as sixteen
// 16-bit fields in two uvec4 (digits 0-7, 8-15); one subgroup exclusive add of
// those packed vectors ranks every lane against the lanes below it, and the
// per-subgroup totals are scanned across subgroups in shared memory. Two
// barriers per block, whatever ITEMS is (barriers are costly on lavapipe).
// Fields cannot overflow: a subgroup holds at most 64 * ITEMS < 65536 elements.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "common.glsl"
#include "radix.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint ITEMS = 4u;

layout(set = 0, binding = 0) readonly buffer KeysIn { uint keys_in[]; };        // [n]
layout(set = 0, binding = 1) readonly buffer ValuesIn { uint values_in[]; };    // [n]
layout(set = 0, binding = 2) writeonly buffer KeysOut { uint keys_out[]; };     // [n] ping-pong partner
layout(set = 0, binding = 3) writeonly buffer ValuesOut { uint values_out[]; }; // [n]
// [RADIX, blocks] digit-major scanned histogram: each (digit, block)'s first output slot
layout(set = 0, binding = 4) readonly buffer Offsets { uint digit_offsets[]; };
layout(set = 0, binding = 5) readonly buffer Meta { uint meta[]; };  // dispatch args, n at META_COUNT
layout(push_constant) uniform Push { uint shift; uint digit_mask; } pc;

// [subgroup][digit]: at most RADIX_MAX_WORKGROUP / 4 subgroups.
shared uint subgroup_digit_pos[(RADIX_MAX_WORKGROUP / 4u) * RADIX];

// Adds 1 to field `d` of the packed counters (constant component indices only,
// so no driver needs scratch memory for a dynamically indexed vector).
void count_digit(uint d, inout uvec4 low, inout uvec4 high) {
    uint one = 1u << (16u * (d & 1u));
    uint component = (d >> 1u) & 3u;
    uvec4 add = uvec4(component == 0u ? one : 0u, component == 1u ? one : 0u,
                      component == 2u ? one : 0u, component == 3u ? one : 0u);
    if (d < 8u) low += add; else high += add;
}

uint digit_field(uint d, uvec4 low, uvec4 high) {
    uvec4 v = d < 8u ? low : high;
    uint component = (d >> 1u) & 3u;
    uint word = component == 0u ? v.x : component == 1u ? v.y : component == 2u ? v.z : v.w;
    return (word >> (16u * (d & 1u))) & 0xffffu;
}

void main() {
    uint n = meta[META_COUNT];
    uint block_size = gl_WorkGroupSize.x * ITEMS;
    uint blocks = ceil_div(n, block_size);
    uint block = linear_workgroup();
    if (block >= blocks) return;
    uint t = gl_LocalInvocationID.x;
    uint first = block * block_size + t * ITEMS;
    uint last = min(first + ITEMS, n);

    uvec4 own_low = uvec4(0u), own_high = uvec4(0u);
    for (uint i = first; i < last; ++i) count_digit((keys_in[i] >> pc.shift) & pc.digit_mask, own_low, own_high);
    uvec4 below_low = subgroupExclusiveAdd(own_low);
    uvec4 below_high = subgroupExclusiveAdd(own_high);
    uvec4 total_low = subgroupAdd(own_low);
    uvec4 total_high = subgroupAdd(own_high);
    for (uint d = gl_SubgroupInvocationID; d < RADIX; d += gl_SubgroupSize) {
        subgroup_digit_pos[gl_SubgroupID * RADIX + d] = digit_field(d, total_low, total_high);
    }
    barrier();

    // Per digit, turn subgroup counts into output positions, in subgroup order.
    if (t < RADIX) {
        uint next = digit_offsets[t * blocks + block];
        for (uint s = 0u; s < gl_NumSubgroups; ++s) {
            uint c = subgroup_digit_pos[s * RADIX + t];
            subgroup_digit_pos[s * RADIX + t] = next;
            next += c;
        }
    }
    barrier();

    uvec4 seen_low = uvec4(0u), seen_high = uvec4(0u);
    for (uint i = first; i < last; ++i) {
        uint key = keys_in[i];
        uint d = (key >> pc.shift) & pc.digit_mask;
        uint dst = subgroup_digit_pos[gl_SubgroupID * RADIX + d] + digit_field(d, below_low, below_high)
                 + digit_field(d, seen_low, seen_high);
        keys_out[dst] = key;
        values_out[dst] = values_in[i];
        count_digit(d, seen_low, seen_high);
    }
}
