#version 450
// One workgroup moves one block of WG_SIZE * ITEMS key/value pairs to their
// sorted positions for one 4-bit digit, stably. The block is walked in ITEMS
// chunks of WG_SIZE elements in index order; within a chunk, lanes with the
// same digit find each other with four ballots (one per digit bit), so rank =
// same-digit lanes below this one; per-subgroup digit counts go through shared
// memory and are scanned across subgroups. Double-buffered counts let each
// chunk get by with two barriers.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
#include "common.glsl"
#include "radix.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint ITEMS = 4u;

layout(set = 0, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(set = 0, binding = 1) readonly buffer ValuesIn { uint values_in[]; };
layout(set = 0, binding = 2) writeonly buffer KeysOut { uint keys_out[]; };
layout(set = 0, binding = 3) writeonly buffer ValuesOut { uint values_out[]; };
layout(set = 0, binding = 4) readonly buffer Offsets { uint digit_offsets[]; };
layout(set = 0, binding = 5) readonly buffer Meta { uint meta[]; };
layout(push_constant) uniform Push { uint shift; uint digit_mask; } pc;

// [parity][subgroup][digit]: at most RADIX_MAX_WORKGROUP / 4 subgroups.
shared uint subgroup_digit_pos[2u * (RADIX_MAX_WORKGROUP / 4u) * RADIX];
shared uint digit_next[RADIX];

uint popcount(uvec4 m) { return bitCount(m.x) + bitCount(m.y) + bitCount(m.z) + bitCount(m.w); }

uvec4 lanes_with_digit(uint d, uvec4 valid, uvec4 bit0, uvec4 bit1, uvec4 bit2, uvec4 bit3) {
    return valid & ((d & 1u) != 0u ? bit0 : ~bit0) & ((d & 2u) != 0u ? bit1 : ~bit1)
                 & ((d & 4u) != 0u ? bit2 : ~bit2) & ((d & 8u) != 0u ? bit3 : ~bit3);
}

void main() {
    uint n = meta[META_COUNT];
    uint block_size = gl_WorkGroupSize.x * ITEMS;
    uint blocks = ceil_div(n, block_size);
    uint block = linear_workgroup();
    if (block >= blocks) return;
    uint t = gl_LocalInvocationID.x;
    if (t < RADIX) digit_next[t] = digit_offsets[t * blocks + block];
    uint subgroup_stride = (RADIX_MAX_WORKGROUP / 4u) * RADIX;

    for (uint chunk = 0u; chunk < ITEMS; ++chunk) {
        uint base = (chunk & 1u) * subgroup_stride;
        uint idx = block * block_size + chunk * gl_WorkGroupSize.x + t;
        bool valid = idx < n;
        uint key = valid ? keys_in[idx] : 0u;
        uint digit = (key >> pc.shift) & pc.digit_mask;
        uvec4 valid_lanes = subgroupBallot(valid);
        // One ballot per digit bit; kept in four variables, not an array, so
        // that no driver spills them to scratch memory.
        uvec4 bit0 = subgroupBallot((digit & 1u) != 0u);
        uvec4 bit1 = subgroupBallot((digit & 2u) != 0u);
        uvec4 bit2 = subgroupBallot((digit & 4u) != 0u);
        uvec4 bit3 = subgroupBallot((digit & 8u) != 0u);

        // Lanes j, j + subgroup size, ... publish the count of digit j in this subgroup.
        for (uint d = gl_SubgroupInvocationID; d < RADIX; d += gl_SubgroupSize) {
            uvec4 m = lanes_with_digit(d, valid_lanes, bit0, bit1, bit2, bit3);
            subgroup_digit_pos[base + gl_SubgroupID * RADIX + d] = popcount(m);
        }
        uvec4 same = lanes_with_digit(digit, valid_lanes, bit0, bit1, bit2, bit3);
        uint rank = popcount(same & gl_SubgroupLtMask);
        barrier();

        // Per digit, turn subgroup counts into output positions, in subgroup order.
        if (t < RADIX) {
            uint next = digit_next[t];
            for (uint s = 0u; s < gl_NumSubgroups; ++s) {
                uint c = subgroup_digit_pos[base + s * RADIX + t];
                subgroup_digit_pos[base + s * RADIX + t] = next;
                next += c;
            }
            digit_next[t] = next;
        }
        barrier();

        if (valid) {
            uint dst = subgroup_digit_pos[base + gl_SubgroupID * RADIX + digit] + rank;
            keys_out[dst] = key;
            values_out[dst] = values_in[idx];
        }
    }
}
